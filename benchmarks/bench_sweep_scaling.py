"""Scaling of ``pipe-cosim sweep`` with the number of Dask workers: the same 8-point grid (U = 0.2 .. 0.9 m/s of
the first seed case, each point the case and its uncontrolled twin) on an embedded LocalCluster with 1 and with
2 single-threaded worker processes, measured in one run; prints points per second and their ratio (target:
2 workers / 1 worker >= 1.7 on a 2-core machine).

    python benchmarks/bench_sweep_scaling.py [--stop 3] [--rounds 1] [--fmu-dir DIR] [--fmus python|native]

The clock runs from the first submission to the last row written (harness.sweep.execute.execute); starting the cluster
is timed separately and not counted. Each worker runs one point before the clock starts (imports, first FMU
load). With --rounds > 1 the two configurations alternate and the medians are compared.

Diagnostics, since the machine may be shared: "a point takes" is the wall time of run_point inside its worker
(if it grows from 1 to 2 workers, the workers share cores with other processes); "CPU" is the share of that
wall time the worker process was on a core (below 1: it waited for one); "busy share" is the fraction of the
wall time the workers spent running points (1 = no overhead of the engine). The load average is printed before
and after.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness.cli import build_parser
from harness.packaging.build import build_fmus
from harness.sweep.execute import execute, open_client, run_point
from harness.sweep.plan import plan_sweep

TARGET = 1.7
POINTS = 8


FMUS = "python"  # --fmus of the sweeps (docs/sweep.md section 6 measured the Python FMUs)


def plan(fmu_dir: str, out: str, stop: float, grid: str = f"U=0.2:0.9:{POINTS}"):
    args = build_parser().parse_args(["sweep", "--grid", grid, "--stop", f"{stop:g}", "--fmu-dir", fmu_dir,
                                      "--out", out, "--fmus", FMUS])
    return plan_sweep(args)


def measure(workers: int, fmu_dir: str, stop: float) -> tuple[float, float, float, float]:
    """(points/s, cluster start-up s, mean wall time of a point inside its worker, CPU time / wall time of the
    points inside the workers) of the 8-point sweep on ``workers`` worker processes."""
    t0 = time.perf_counter()
    client, cluster = open_client(workers)
    startup = time.perf_counter() - t0
    try:
        with tempfile.TemporaryDirectory() as out:
            warm = plan(fmu_dir, out, stop, grid=f"U=0.05:{0.05 * workers:g}:{workers}")
            client.gather([client.submit(run_point, warm.task(p), pure=False, workers=[w])
                           for p, w in zip(warm.points, client.scheduler_info()["workers"])])
            p = plan(fmu_dir, out, stop)
            times = []
            summary = execute(p, client, Path(out) / "run", progress=False,
                              on_result=lambda row, result: times.append((result["wall_time"], result["cpu_time"])))
            assert summary.ok == POINTS, f"{summary.failed} point(s) failed"
            wall = sum(w for w, _ in times)
            return POINTS / summary.wall_time, startup, wall / len(times), sum(c for _, c in times) / wall
    finally:
        client.close()
        cluster.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop", type=float, default=3.0, help="simulated time per run in s (default 3)")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--fmu-dir", default=None, help="folder with the project's FMUs (default: build them)")
    ap.add_argument("--fmus", choices=("python", "native"), default="python",
                    help="the FMUs of the sweeps (default python, as docs/sweep.md section 6 measured; per-point cost "
                         "of both: benchmarks/bench_sweep_point.py)")
    a = ap.parse_args()
    global FMUS
    FMUS = a.fmus
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = a.fmu_dir or tmp
        if a.fmu_dir is None:
            build_fmus(Path(fmu_dir), 3)
        print(f"cores: {os.cpu_count()}, load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        rates: dict[int, list[float]] = {1: [], 2: []}
        for r in range(a.rounds):
            for workers in (1, 2):
                rate, startup, per_point, cpu_share = measure(workers, fmu_dir, a.stop)
                rates[workers].append(rate)
                print(f"round {r + 1}, {workers} worker(s): {rate:.3f} points/s, a point takes {per_point:.2f} s "
                      f"in its worker (CPU {cpu_share:.2f} of it), busy share {rate * per_point / workers:.2f} "
                      f"({POINTS} points of {a.stop:g} s + twin; cluster start-up {startup:.1f} s, not counted)",
                      flush=True)
            print(f"round {r + 1}: ratio {rates[2][-1] / rates[1][-1]:.2f}", flush=True)
        print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    one, two = statistics.median(rates[1]), statistics.median(rates[2])
    ratio = two / one
    print(f"points/s: 1 worker {one:.3f}, 2 workers {two:.3f}; ratio {ratio:.2f} (target >= {TARGET})")
    return 0 if ratio >= TARGET else 1


if __name__ == "__main__":
    sys.exit(main())
