"""Cost of one ``pipe-cosim sweep`` point on the Python FMUs and on the native FMUs, side by side in one run.

A point is the uncontrolled twin and the case (``harness.sweep.execute.run_point``, as a Dask worker runs it), here
of the first seed case with a Monte Carlo sample of EI and m_tip, so the native point runs on a plant variant
built for the sample's values (the Python point on the Python plant with the same values). Rounds alternate
Python and native; medians are printed: the wall and CPU time of a point, the share of it spent in the
master's stepping loop (``MasterAlgorithm.run``, the simulation; the rest is opening the FMUs, initialising,
recording, metrics), the ratio Python / native, and the time to build one native plant variant in a worker
(``variants.ensure_variant``: linux64 only, as a sweep builds it, and with the win64 cross-build as
``pipe-cosim run`` builds it, if mingw-w64 is installed), the first with an empty object cache and the next one
reusing its objects.

    python benchmarks/bench_sweep_point.py [--stop 20] [--rounds 3] [--fmu-dir DIR]

The machine may be shared: the CPU share (CPU / wall) says whether the process had its core.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness.cli import build_parser
from harness.cosim import master
from harness.sweep.execute import run_point
from harness.sweep.plan import plan_sweep

SAMPLE = ("--samples", "1", "--uncertain", "EI=10%", "--uncertain", "m_tip=50%", "--seed", "3")


def task(fmu_dir: str, mode: str, stop: float, out: str):
    args = build_parser().parse_args(["sweep", *SAMPLE, "--stop", f"{stop:g}", "--fmu-dir", fmu_dir, "--fmus", mode,
                                      "--out", out])
    plan = plan_sweep(args)
    return plan.task(plan.points[0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=20.0, help="simulated time of a run in s (default 20)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--fmu-dir", default=None, help="FMU folder (default: a fresh build in a temporary folder)")
    args = parser.parse_args()
    tmp = tempfile.mkdtemp(prefix="bench-sweep-point-")
    fmu_dir = args.fmu_dir or tmp
    if args.fmu_dir is None:
        from harness.packaging.build import build_fmus

        build_fmus(fmu_dir, 3)
    loop = []
    run = master.MasterAlgorithm.run

    def timed(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return run(self, *a, **k)
        finally:
            loop.append(time.perf_counter() - t0)

    master.MasterAlgorithm.run = timed
    try:
        tasks = {mode: task(fmu_dir, mode, args.stop, tmp) for mode in ("python", "native")}
        plant = dict(tasks["native"].fmus)["plant"]
        native_dir, compiled = plant.native_dir, dict(plant.compiled)
        for mode, t in tasks.items():  # warm-up: imports, the first FMU load, the variant built
            out = run_point(t)
            assert not out["error"], out["error"]
            assert out["fmus"] == mode, out["fmus"]
        results = {mode: [] for mode in tasks}
        for _ in range(args.rounds):
            for mode, t in tasks.items():
                loop.clear()
                out = run_point(t)
                assert not out["error"] and out["build_time"] == 0.0, out
                results[mode].append((out["wall_time"], out["cpu_time"], sum(loop)))
    finally:
        master.MasterAlgorithm.run = run
    from harness.packaging.native_fmu import variant_builder
    from harness.packaging.variants import ensure_variant

    os.environ["PIPE_COSIM_CACHE"] = str(Path(tmp) / "cache")  # an empty object cache: the first build fills it
    builds = {}
    for label, win64 in (("linux64", False), ("linux64 + win64", True)):
        if win64 and not shutil.which("x86_64-w64-mingw32-gcc"):
            continue
        d = Path(tmp) / f"variant-{label.replace(' + ', '-')}"
        times = []
        for factor in (1.01, 1.02):  # the second one reuses the first one's objects (the FMI layer, the kernel)
            times.append(ensure_variant(d, "RotatingPipe", {k: v * factor for k, v in compiled.items()},
                                        variant_builder("RotatingPipe"), win64=win64)[1])
        builds[label] = times
    print(f"one sweep point (twin + case, {args.stop:g} s at 1 ms, appendix-w1-u0.5-ar with an EI, m_tip sample); "
          f"medians of {args.rounds} alternating rounds; load average {os.getloadavg()[0]:.2f}")
    med = {}
    for mode, rows in results.items():
        wall, cpu, step = (statistics.median(r[i] for r in rows) for i in range(3))
        med[mode] = wall
        print(f"  {mode:6s}: {wall:6.3f} s wall, {cpu:6.3f} s CPU (CPU share {cpu / wall:.2f}), stepping loop "
              f"{step:6.3f} s = {step / wall:.0%} of the point, {1e6 * step / (2 * round(args.stop / 1e-3)):.1f} us "
              f"per macro step")
    print(f"  Python / native per point: {med['python'] / med['native']:.1f}")
    for label, (cold, warm) in builds.items():
        print(f"  building one native plant variant ({label}): {warm:.2f} s ({cold:.2f} s the first, which compiles "
              "the objects every variant shares)")
    print(f"  (the native point's plant: {native_dir}/variants/..., compiled in: "
          + ", ".join(f"{k} = {v:.6g}" for k, v in compiled.items()) + ")")
    if args.fmu_dir is None:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
