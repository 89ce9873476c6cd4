"""FMI overhead of the co-simulation: one seed case (20 s at a 1 ms step) co-simulated through the FMPy harness
and run monolithically (harness/studies/monolithic.py, same integrator, same step, same coupling), in turns in one
process; prints the wall times and their ratio (target: co-simulation / monolithic <= 1.25). Then times the
whole default ``pipe-cosim run`` (all scenarios, figures and report) in a subprocess.

    python benchmarks/bench_cosim_overhead.py [--rounds 5] [--stop 20] [--case appendix-w1-u0.5-ar]
                                               [--fmus python|native] [--skip-default-run] [--law-backends c,numpy]

``--law-backends c,numpy`` measures each round once per backend of the controller's law (the compiled C of
fmu_controller/kernel, the numpy reference; ``PIPE_COSIM_LAW_BACKEND`` set while the FMUs initialise and the
monolithic law is made), both sides alike, and prints one summary per backend: before/after in one run.

The monolithic side runs the controller FMU's own law (its Python slave class with the scenario's parameter
values, e.g. the default law or law = seed), so both sides agree to round-off.

Both sides record every 10 ms, as ``pipe-cosim run`` does. "total" includes loading and initialising the FMUs
(co-simulation) or building the model (monolithic); "loop" is the stepping alone. The order within a round
alternates (monolithic first in odd rounds, co-simulation first in even ones), so that a machine that gets
slower or faster during the benchmark does not favour one side; the load average is printed before and after,
since other processes on the machine change both wall times (the CPU-time ratio is less sensitive to them).
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fmu_plant import PipeModel, PlantParameters
from harness.cosim.fmi import FMUInstance
from harness.cosim.master import MasterAlgorithm
from harness.cosim.recorder import Recorder
from harness.cosim.system import System
from harness.packaging.build import build_fmus
from harness.packaging.native_fmu import python_slave
from harness.studies.monolithic import run_monolithic
from harness.studies.scenarios import DRIVEN_INPUTS, load

TARGET = 1.25
ROOT = Path(__file__).resolve().parent.parent


def cosim(fmu_dir: Path, scenario, stop: float):
    t0 = time.perf_counter()
    plant = FMUInstance(fmu_dir / f"{scenario.plant}.fmu", "plant")
    ctrl = FMUInstance(fmu_dir / f"{scenario.controller}.fmu", "controller")
    system = System([plant, ctrl], unconnected={"plant": [n for n in DRIVEN_INPUTS if n in plant.variables]})
    system.check()
    master = MasterAlgorithm(system, scenario.step, scenario.master)
    rec = Recorder([(plant, plant.names("output") + plant.names("input"))], capacity=int(stop / 0.01) + 2)
    master.initialize(system.resolve_settings(scenario.settings()), stop)
    t1, c1 = time.perf_counter(), time.process_time()
    master.run(stop, rec, scenario.output_interval)
    t2, c2 = time.perf_counter(), time.process_time()
    plant.close()
    ctrl.close()
    return t2 - t0, t2 - t1, rec.series()["tip_lateral"], c2 - c1


def monolithic(scenario, stop: float):
    t0 = time.perf_counter()
    params = PlantParameters().replace(**scenario.parameters)
    slave = python_slave(scenario.controller, 3)  # the controller FMU's own law, from its own parameter values
    settings = {**scenario.parameters, **scenario.controller_parameters}
    ports = {port.name: port for port in slave.ports}
    for name, value in settings.items():
        if name in ports:
            port = ports[name]
            if isinstance(value, str) and port.enumeration is not None:  # an enumeration item by name
                value = port.enumeration.items.index(value) + 1
            slave._values[name] = slave.check_value(port, value)
    model = PipeModel(params, 3, slave.basis)
    law = slave.make_law()
    t1, c1 = time.perf_counter(), time.process_time()
    out = run_monolithic(None, law, stop_time=stop, step=scenario.step, output_interval=scenario.output_interval,
                         model=model)
    t2, c2 = time.perf_counter(), time.process_time()
    return t2 - t0, t2 - t1, out["tip_lateral"], c2 - c1


class law_backend:
    """``PIPE_COSIM_LAW_BACKEND`` set to ``name`` inside the block (None: left as it is)."""

    def __init__(self, name: str | None):
        self.name, self.saved = name, None

    def __enter__(self):
        if self.name is not None:
            self.saved = os.environ.get("PIPE_COSIM_LAW_BACKEND")
            os.environ["PIPE_COSIM_LAW_BACKEND"] = self.name

    def __exit__(self, *exc):
        if self.name is not None:
            if self.saved is None:
                os.environ.pop("PIPE_COSIM_LAW_BACKEND", None)
            else:
                os.environ["PIPE_COSIM_LAW_BACKEND"] = self.saved


def summary(label: str, co: list, mono: list, stop: float, step: float, load0: float) -> None:
    diff = np.abs(co[-1][2] - mono[-1][2]).max() / np.abs(mono[-1][2]).max()
    ct, ml = statistics.median(c[0] for c in co), statistics.median(m[0] for m in mono)
    cl, mll = statistics.median(c[1] for c in co), statistics.median(m[1] for m in mono)
    print(f"{label}: {stop:g} s at {step * 1e3:g} ms, {len(co)} rounds (medians)")
    print(f"  co-simulation  total {ct:.2f} s  loop {cl:.2f} s")
    print(f"  monolithic     total {ml:.2f} s  loop {mll:.2f} s")
    print(f"  ratio co-simulation / monolithic: total {ct / ml:.3f}, loop {cl / mll:.3f} "
          f"(target <= {TARGET}: {'met' if ct / ml <= TARGET else 'missed'})")
    pairs = sorted(c[0] / m[0] for c, m in zip(co, mono))
    cpu = statistics.median(c[3] for c in co) / statistics.median(m[3] for m in mono)
    print(f"  per-round ratios {', '.join(f'{r:.2f}' for r in pairs)} (median {statistics.median(pairs):.3f}); "
          f"CPU-time ratio of the loops {cpu:.3f}")
    print(f"  load average (1 min) before {load0:.2f}, after {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"  max |tip_lateral difference| / peak: {diff:.2e} (same coupling: round-off)")
    steps = stop / step
    print(f"  per macro step: co-simulation {cl / steps * 1e6:.1f} us, monolithic {mll / steps * 1e6:.1f} us, "
          f"overhead {(cl - mll) / steps * 1e6:.1f} us")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--case", default="appendix-w1-u0.5-ar")
    ap.add_argument("--fmus", choices=("python", "native"), default="python",
                    help="co-simulate the Python FMUs (default) or the native ones (plain C; the native controller "
                         "implements law = seed only: use --case appendix-w1-u0.5-seed)")
    ap.add_argument("--skip-default-run", action="store_true")
    ap.add_argument("--law-backends", default=None,
                    help="comma-separated backends of the controller's law to measure in turns (c, numpy, auto); "
                         "default: as $PIPE_COSIM_LAW_BACKEND says")
    args = ap.parse_args(argv)
    backends = [b.strip() for b in args.law_backends.split(",")] if args.law_backends else [None]

    scenario = load()[args.case]
    with tempfile.TemporaryDirectory(prefix="bench-cosim-") as tmp:
        fmu_dir = Path(tmp) / "fmus"
        if args.fmus == "native":
            from harness.packaging.native_fmu import build_native_fmus

            build_native_fmus(fmu_dir, 3, [scenario.plant, scenario.controller])
        else:
            build_fmus(fmu_dir, 3, [scenario.plant, scenario.controller])
        co = {b: [] for b in backends}
        mono = {b: [] for b in backends}
        load0 = os.getloadavg()[0]
        for k in range(args.rounds):  # in turns, so drifts of the machine hit both alike
            for b in (backends if k % 2 == 0 else backends[::-1]):
                with law_backend(b):
                    if k % 2 == 0:
                        mono[b].append(monolithic(scenario, args.stop))
                        co[b].append(cosim(fmu_dir, scenario, args.stop))
                    else:
                        co[b].append(cosim(fmu_dir, scenario, args.stop))
                        mono[b].append(monolithic(scenario, args.stop))
                print(f"round {k + 1}{f' (law backend {b})' if b else ''}: co-simulation {co[b][-1][0]:.2f} s "
                      f"(loop {co[b][-1][1]:.2f} s), monolithic {mono[b][-1][0]:.2f} s (loop {mono[b][-1][1]:.2f} s)",
                      flush=True)
        for b in backends:
            label = f"case {args.case} on the {args.fmus} FMUs" + (f", law backend {b}" if b else "")
            summary(label, co[b], mono[b], args.stop, scenario.step, load0)
    if not args.skip_default_run:
        with tempfile.TemporaryDirectory(prefix="bench-run-") as tmp:
            cmd = [sys.executable, "-m", "harness", "run", "--no-progress", "--out", str(Path(tmp) / "results"),
                   "--fmu-dir", str(Path(tmp) / "dist")]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            print(f"default `pipe-cosim run` (FMUs built first, all scenarios, figures, report): {wall:.1f} s wall, "
                  f"exit status {proc.returncode}")
            if proc.returncode:
                print(proc.stderr[-2000:])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
