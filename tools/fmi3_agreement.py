"""FMI 3.0 FMUs against the native FMI 2.0 FMUs over the seed cases, full 20 s scenarios: prints the deviations.

    python tools/fmi3_agreement.py [--stop 20] [--out DIR]

Builds the native FMI 2.0 FMUs and the FMI 3.0 FMUs, then for each of the eight seed cases (adaptive-robust
controller, both configurations) co-simulates with harness.studies.run.run_scenario the 2.0 pair (the
reference), the 3.0 pair, the 3.0 plant with the 2.0 controller and the 2.0 plant with the 3.0 controller (the
harness connects the arrays q1, ..., v_a of a 3.0 FMU to the scalars q1[k], v_a[k] of a 2.0 FMU element by
element), and prints max |tip_lateral - reference| / max |reference tip_lateral| per pair, the largest voltage
deviation in V, and the wall times. tests/test_fmi3_fmus.py checks two of the cases on the first 2 s.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.packaging.fmi3_fmu import build_fmi3_fmus
from harness.packaging.native_fmu import build_native_fmus
from harness.studies.run import run_scenario
from harness.studies.scenarios import load

CASES = [f"{config}-w{w}-u{u}-ar" for config in ("appendix", "full") for w in (1, 2) for u in ("0.5", "1")]
TOLERANCE = 1e-12


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="fmi3-agreement-"))
    two = {p.stem: p for p in build_native_fmus(out / "native", 3)}
    three = {p.stem: p for p in build_fmi3_fmus(out / "fmi3", 3, win64=False)}
    scenarios = load()
    pairs = (("2.0 pair", two, two), ("3.0 pair", three, three), ("3.0 plant", three, two),
             ("3.0 controller", two, three))
    print(f"{'case':24s} {'peak mm':>8s} " + " ".join(f"{label + ' tip':>18s}" for label, *_ in pairs[1:])
          + f" {'max dv_a V':>10s}  wall per pair (s)")
    worst = 0.0
    for case in CASES:
        s = scenarios[case].with_(stop_time=args.stop)
        runs, walls = [], []
        for _, plant, ctrl in pairs:
            t0 = time.perf_counter()
            r = run_scenario(s, plant["RotatingPipe"], ctrl[s.controller], None, progress=False)
            walls.append(time.perf_counter() - t0)
            if r.error is not None:
                raise SystemExit(f"{case}: {r.error}")
            runs.append(r.series)
        ref = runs[0]
        peak = np.max(np.abs(ref["tip_lateral"]))
        tips = [np.max(np.abs(series["tip_lateral"] - ref["tip_lateral"])) / peak for series in runs[1:]]
        volts = max(np.max(np.abs(series[v] - ref[v])) for series in runs[1:] for v in ("v_a[1]", "v_a[2]"))
        worst = max(worst, *tips)
        print(f"{case:24s} {1e3 * peak:8.3f} " + " ".join(f"{t:18.2e}" for t in tips) + f" {volts:10.2e}  "
              + " / ".join(f"{w:.2f}" for w in walls))
    print(f"worst tip deviation {worst:.2e} of the peak (accepted: <= {TOLERANCE:g}), {args.stop:g} s runs")
    return 0 if worst <= TOLERANCE else 1


if __name__ == "__main__":
    raise SystemExit(main())
