"""Time one Newmark step of the plant (n = 3, default parameters, mid spin-up).

Target (issue 2): at most 100 us per step on the project's 2-core machine, so 20 s of simulated time
at a 1 ms step cost at most 2 s. Prints the median and the spread over batches, the ratio to the
target, and the cost of one residual evaluation measured in the same run (the step needs about two).

    python benchmarks/bench_newmark_step.py [--batches 60] [--steps 200]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters

TARGET_US = 100.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, default=60)
    ap.add_argument("--steps", type=int, default=200, help="steps per timed batch")
    ap.add_argument("--h", type=float, default=1e-3, help="step size (s)")
    args = ap.parse_args(argv)

    model = PipeModel(PlantParameters(), 3)
    integ = NewmarkIntegrator(model)
    integ.advance(4.0, args.h)  # mid spin-up: Omega and Omega_dot both non-zero
    start = integ.get_state()
    per_step, per_residual = [], []
    v = np.array([20.0, -20.0])
    hub = model.hub(4.0)
    for _ in range(args.batches):
        integ.set_state(start)
        t0 = time.perf_counter()
        for _ in range(args.steps):
            integ.step(args.h, v)
        per_step.append((time.perf_counter() - t0) / args.steps * 1e6)
        q, qd, qdd = integ.q, integ.qd, integ.qdd
        t0 = time.perf_counter()
        for _ in range(args.steps):
            model.residual(q, qd, qdd, hub.Omega, hub.Omega_dot, v)
        per_residual.append((time.perf_counter() - t0) / args.steps * 1e6)
    med = statistics.median(per_step)
    q1, q3 = np.percentile(per_step, [25, 75])
    iters = integ.newton_iterations / max(1, args.batches * args.steps + int(round(4.0 / args.h)))
    print(f"Newmark step, n = 3, default parameters, t = 4 s (mid spin-up), h = {args.h:g} s")
    print(f"  median {med:.1f} us   IQR [{q1:.1f}, {q3:.1f}] us   min {min(per_step):.1f}   max {max(per_step):.1f}"
          f"   ({args.batches} batches x {args.steps} steps)")
    print(f"  residual evaluation: median {statistics.median(per_residual):.1f} us; "
          f"Newton iterations per step: {iters:.2f}")
    print(f"  ratio median / target ({TARGET_US:.0f} us): {med / TARGET_US:.2f}  "
          f"-> 20 s at 1 ms costs {med * 20000 / 1e6:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
