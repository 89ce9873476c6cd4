"""Cost of one co-simulation macro step of the FMI 3.0 pair against the native FMI 2.0 pair, side by side in one run.

Both pairs (RotatingPipe + AdaptiveRobustController, built here from the same C model code: dist/native and
dist/fmi3) are stepped by the harness's own engine (``harness.cosim`` instances, ``System``, ``MasterAlgorithm``,
Jacobi at 1 ms, no recorder) for the first seed case, in turns in one process (the order alternates every
round). Prints the median wall time per macro step of each pair and their ratio, and a second pair of numbers
with bare ctypes calls (the FMI calls alone, no harness), to show what the FMI 3.0 calls cost by themselves.

    python benchmarks/bench_fmi3_pair.py [--rounds 5] [--steps 2000]
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from harness.cosim.fmi3 import open_fmu
from harness.cosim.master import MasterAlgorithm
from harness.cosim.system import System
from harness.packaging.fmi3_fmu import build_fmi3_fmus
from harness.packaging.native_fmu import build_native_fmus
from harness.studies.scenarios import load

CASE = "appendix-w1-u0.5-ar"


def harness_step(plant_fmu: Path, controller_fmu: Path, steps: int) -> float:
    """Seconds per macro step through the harness's master (Jacobi, 1 ms)."""
    scenario = load()[CASE]
    plant, ctl = open_fmu(plant_fmu, "plant"), open_fmu(controller_fmu, "controller")
    try:
        system = System([plant, ctl])
        master = MasterAlgorithm(system, 1e-3, "jacobi")
        master.initialize(system.resolve_settings(scenario.settings()), steps * 1e-3)
        t0 = time.perf_counter()
        master.run(steps * 1e-3)
        return (time.perf_counter() - t0) / steps
    finally:
        plant.close()
        ctl.close()


def bare_step(plant_fmu: Path, controller_fmu: Path, steps: int) -> float:
    """Seconds per macro step with the FMI calls alone (ctypes functions bound once, buffers preallocated)."""
    plant, ctl = open_fmu(plant_fmu, "plant"), open_fmu(controller_fmu, "controller")
    try:
        for inst in (plant, ctl):
            inst.setup_experiment(0.0)
            inst.enter_initialization_mode()
            inst.exit_initialization_mode()
        names = [f"{a}[{k}]" for a in ("q1", "q2", "q1_dot", "q2_dot") for k in (1, 2, 3)]
        q_src, q_vals = plant.buffer(names)
        q_dst, _ = ctl.buffer(names)
        v_src, v_vals = ctl.buffer(["v_a[1]", "v_a[2]"])
        v_dst, _ = plant.buffer(["v_a[1]", "v_a[2]"])
        calls = [plant.getter(q_src, q_vals), ctl.setter(q_dst, q_vals), ctl.getter(v_src, v_vals),
                 plant.setter(v_dst, v_vals)]
        t, h = 0.0, 1e-3
        t0 = time.perf_counter()
        for k in range(steps):
            for f in calls:
                f()
            plant.do_step(t, h)
            ctl.do_step(t, h)
            t = (k + 1) * h
        return (time.perf_counter() - t0) / steps
    finally:
        plant.close()
        ctl.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench-fmi3-"))
    models = ["RotatingPipe", "AdaptiveRobustController"]
    two = {p.stem: p for p in build_native_fmus(out / "native", 3, models)}
    three = {p.stem: p for p in build_fmi3_fmus(out / "fmi3", 3, models, win64=False)}
    times = {(kind, how): [] for kind in ("2.0", "3.0") for how in ("harness", "bare")}
    for r in range(args.rounds):
        order = [("2.0", two), ("3.0", three)][:: 1 if r % 2 == 0 else -1]
        for kind, fmus in order:
            for how, fn in (("harness", harness_step), ("bare", bare_step)):
                times[(kind, how)].append(fn(fmus["RotatingPipe"], fmus["AdaptiveRobustController"], args.steps))
    med = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    for how in ("harness", "bare"):
        print(f"{how:8s} native 2.0 pair {med[('2.0', how)]:7.2f} us   FMI 3.0 pair {med[('3.0', how)]:7.2f} us   "
              f"ratio 3.0 / 2.0 = {med[('3.0', how)] / med[('2.0', how)]:.2f}")
    print(f"medians of {args.rounds} rounds of {args.steps} macro steps, first seed case")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
