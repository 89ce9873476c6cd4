"""Native FMUs against the Python FMUs over the seed cases, full 20 s scenarios: prints the deviations.

    python tools/native_agreement.py [--stop 20] [--out DIR]

Builds the Python FMUs (dist layout under DIR) and the native FMUs (with the layers-1m variant), then for each of
the eight seed cases (adaptive-robust controller in the default law and in law = seed, both configurations), the
sensor-based scenarios and one layers-1m case co-simulates Python plant + Python controller, native plant +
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
from harness.packaging.variants import VARIANTS, pick_variant
from harness.studies.run import run_scenario
from harness.studies.scenarios import load

SEED = [f"{config}-w{w}-u{u}" for config in ("appendix", "full") for w in (1, 2) for u in ("0.5", "1")]
CASES = [f"{c}-{law}" for law in ("ar", "seed") for c in SEED]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="native-agreement-"))
    py = {p.stem: p for p in build_fmus(out, 3)}
    nat = {p.stem: p for p in build_native_fmus(out / "native", 3)}
    for name, values in VARIANTS.items():
        build_native_fmus(out / "native" / name, 3, None, values)
    scenarios = load()
    cases = CASES + [n for n in scenarios if n.endswith("-sensor")] + ["layers-1m-w1-u0.5-ar"]
    print(f"{'case':26s} {'plant tip':>10s} {'plant v_a':>10s} {'loop tip':>10s} {'loop v_a':>10s}  "
          f"wall python / native plant / native loop (s)")
    worst = 0.0
    for case in cases:
        s = scenarios[case].with_(stop_time=args.stop)
        runs, walls = [], []
        nat_plant = pick_variant(nat["RotatingPipe"], {**s.parameters, **s.plant_parameters})
        nat_ctrl = pick_variant(nat[s.controller], {**s.parameters, **s.controller_parameters})
        for plant, ctrl in ((py["RotatingPipe"], py[s.controller]), (nat_plant, py[s.controller]),
                            (nat_plant, nat_ctrl)):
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
        print(f"{case:26s} " + " ".join(f"{c:10.2e}" for c in cols) + "  " + " / ".join(f"{w:.2f}" for w in walls))
    print(f"worst deviation {worst:.2e} (accepted: <= 1e-9); peak tip deflections from {args.stop:g} s runs",
          flush=True)
    return 0 if worst <= 1e-9 else 1


if __name__ == "__main__":
    raise SystemExit(main())
