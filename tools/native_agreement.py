"""Native FMUs against the Python FMUs over the seed cases, full 20 s scenarios: prints the deviations.

    python tools/native_agreement.py [--stop 20] [--out DIR]

Builds the Python FMUs (dist layout under DIR) and the native FMUs, then for each of the eight seed cases
(adaptive-robust controller, both configurations) co-simulates Python plant + Python controller, native plant +
Python controller and native plant + native controller with harness.studies.run.run_scenario, and prints
max |tip_lateral - reference| / max |reference tip_lateral| and max |v_a - reference| / v_max, with the wall
times. tests/test_native_agreement.py checks the same on the first 2 s.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.packaging.build import build_fmus
from harness.packaging.native_fmu import build_native_fmus
from harness.studies.run import run_scenario
from harness.studies.scenarios import load

CASES = [f"{config}-w{w}-u{u}-ar" for config in ("appendix", "full") for w in (1, 2) for u in ("0.5", "1")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="native-agreement-"))
    py = {p.stem: p for p in build_fmus(out, 3)}
    nat = {p.stem: p for p in build_native_fmus(out / "native", 3)}
    scenarios = load()
    print(f"{'case':24s} {'plant tip':>10s} {'plant v_a':>10s} {'loop tip':>10s} {'loop v_a':>10s}  "
          f"wall python / native plant / native loop (s)")
    worst = 0.0
    for case in CASES:
        s = scenarios[case].with_(stop_time=args.stop)
        runs, walls = [], []
        for plant, ctrl in ((py["RotatingPipe"], py[s.controller]), (nat["RotatingPipe"], py[s.controller]),
                            (nat["RotatingPipe"], nat[s.controller])):
            t0 = time.perf_counter()
            r = run_scenario(s, plant, ctrl, None, progress=False)
            walls.append(time.perf_counter() - t0)
            if r.error is not None:
                raise SystemExit(f"{case}: {r.error}")
            runs.append(r.series)
        ref = runs[0]
        peak = np.max(np.abs(ref["tip_lateral"]))
        cols = []
        for series in runs[1:]:
            cols.append(np.max(np.abs(series["tip_lateral"] - ref["tip_lateral"])) / peak)
            cols.append(max(np.max(np.abs(series[v] - ref[v])) for v in ("v_a[1]", "v_a[2]")) / 200.0)
        worst = max(worst, *cols)
        print(f"{case:24s} " + " ".join(f"{c:10.2e}" for c in cols) + "  " + " / ".join(f"{w:.2f}" for w in walls))
    print(f"worst deviation {worst:.2e} (accepted: <= 1e-9); peak tip deflections from {args.stop:g} s runs")
    return 0 if worst <= 1e-9 else 1


if __name__ == "__main__":
    raise SystemExit(main())
