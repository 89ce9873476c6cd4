"""The FMI 3.0 (and native FMI 2.0) plant in fmusim, the Reference FMUs' simulator, against FMPy: prints the deviations.

    tools/build_fmusim.sh REFERENCE_FMUS_DIR BUILD_DIR          # once (needs the network for the checkout)
    python tools/fmusim_interop.py --fmusim BUILD_DIR/fmusim [--stop 20] [--out DIR]

Builds dist-like FMI 3.0 and native FMI 2.0 FMUs under DIR (or a temporary folder), then runs the plant alone
(actuator voltages at their start value 0: the uncontrolled pipe) for a few seed settings twice: in fmusim
(``--interface-type cs``, output interval = communication step = 1 ms, the settings as ``--start-value``) and in
FMPy (``fmpy.simulate_fmu``, the same step, start values and outputs). Prints per run the largest deviation of
every output (arrays element by element) relative to that output's peak, and fmusim's wall time; then loads
each FMI 3.0 controller in fmusim for 1 s. Exit status 1 if a deviation exceeds 1e-12 or fmusim fails. This
check needs fmusim, which is built from fetched sources, so it is a script and not a test; its numbers are in
docs/interop.md.
"""
from __future__ import annotations

import argparse
import csv
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

CASES = {  # plant settings (seed cases: hub speed omega in rad/s, flow velocity U in m/s, both configurations)
    "default": {},
    "w2-u1-full": {"omega": 2.0, "U": 1.0},
    "w2-u1-appendix": {"omega": 2.0, "U": 1.0, "piezo_stiffness": False},
}
TOLERANCE = 1e-12


def read_fmusim_csv(path: Path) -> dict[str, np.ndarray]:
    """fmusim's CSV (an array output is one column of space-separated elements) as {name: array (points, n)}."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], rows[1:]
    out = {}
    for k, name in enumerate(header):
        out[name] = np.array([[float(x) for x in r[k].split()] for r in data])
    return out


def run_fmusim(fmusim: str, fmu: Path, stop: float, settings: dict, out_csv: Path) -> float:
    cmd = [fmusim, "--interface-type", "cs", "--stop-time", repr(stop), "--output-interval", "0.001",
           "--output-file", str(out_csv)]
    for name, value in settings.items():
        cmd += ["--start-value", name, ("true" if value else "false") if isinstance(value, bool) else repr(value)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd + [str(fmu)], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"fmusim failed on {fmu.name} ({' '.join(cmd)}):\n{proc.stdout}\n{proc.stderr}")
    return wall


def run_fmpy(fmu: Path, stop: float, settings: dict, outputs) -> dict[str, np.ndarray]:
    from fmpy import simulate_fmu

    r = simulate_fmu(str(fmu), stop_time=stop, step_size=1e-3, output_interval=1e-3, start_values=settings,
                     output=list(outputs), fmi_type="CoSimulation")
    return {name: np.asarray(r[name], float).reshape(len(r), -1) for name in r.dtype.names}


def compare(a: dict, b: dict, names) -> tuple[float, str]:
    worst, where = 0.0, ""
    n = min(len(a["time"]), len(b["time"]))
    for name in names:
        x, y = a[name][:n], b[name][:n]
        peak = np.max(np.abs(x)) or 1.0
        d = float(np.max(np.abs(x - y)) / peak)
        if d > worst:
            worst, where = d, name
    return worst, where


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmusim", required=True, help="the fmusim executable (tools/build_fmusim.sh)")
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    from harness.packaging.fmi3_fmu import build_fmi3_fmus
    from harness.packaging.native_fmu import build_native_fmus

    out = Path(args.out or tempfile.mkdtemp(prefix="fmusim-interop-"))
    three = {p.stem: p for p in build_fmi3_fmus(out / "fmi3", 3, win64=False)}
    two = build_native_fmus(out / "native", 3, ["RotatingPipe"])[0]
    version = subprocess.run([args.fmusim, "--version"], capture_output=True, text=True).stdout.strip()
    print(f"{version}; FMPy {__import__('fmpy').__version__}; {args.stop:g} s at 1 ms")
    print(f"{'FMU':22s} {'case':16s} {'points':>6s} {'max dev / peak':>14s} {'(output)':14s} {'fmusim wall s':>13s}")
    worst = 0.0
    for label, fmu in (("RotatingPipe 3.0", three["RotatingPipe"]), ("RotatingPipe 2.0 nat.", two)):
        for case, settings in CASES.items():
            csv_path = out / f"{fmu.parent.name}-{case}.csv"
            wall = run_fmusim(args.fmusim, fmu, args.stop, settings, csv_path)
            sim = read_fmusim_csv(csv_path)
            names = [n for n in sim if n != "time"]
            ref = run_fmpy(fmu, args.stop, settings, names)
            if len(sim["time"]) != len(ref["time"]):
                print(f"{label}: fmusim gave {len(sim['time'])} points, FMPy {len(ref['time'])}")
            dev, where = compare(ref, sim, names)
            worst = max(worst, dev)
            print(f"{label:22s} {case:16s} {len(sim['time']):6d} {dev:14.2e} {where:14s} {wall:13.2f}")
    for model in ("AdaptiveRobustController", "PDController", "PassiveController"):
        wall = run_fmusim(args.fmusim, three[model], 1.0, {}, out / f"{model}.csv")
        print(f"{model} 3.0: 1 s in fmusim, {wall:.2f} s wall, outputs {', '.join(read_fmusim_csv(out / f'{model}.csv'))}")
    print(f"worst deviation fmusim vs FMPy {worst:.2e} of the peak (accepted: <= {TOLERANCE:g})")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    raise SystemExit(main())
