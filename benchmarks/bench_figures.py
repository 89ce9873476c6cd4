"""Cost of one case's five figures (harness/studies/plots.write_figures), side by side in one run (issue 10,
section 3: the default ``pipe-cosim run`` makes them for every case, and they were the larger part of its time):

- fresh: a new figure per PNG (new axes and ticks each time; ``reuse=False``), as ``pipe-cosim run`` did before
  figure reuse;
- reused: this process's figures of the last case redrawn (``reuse=True``, what ``pipe-cosim run`` does now);
- reused, PNG level 1: the same with zlib level 1 instead of matplotlib's default (what cheaper PNG settings
  would save; not used: 0-7 %).

Cases: the first seed case (omega = 1 rad/s, U = 0.5 m/s, seed-appendix, adaptive-robust controller) with its
uncontrolled twin, and the twin alone, co-simulated once on the native FMUs (dist/native/, built when missing);
the three ways take turns (the order rotates every round), and each times the two cases one after the other (a
reused figure is redrawn with other data, as in a run), after plots.freeze_heap() as in a worker of the run.
Prints the median wall and CPU seconds per case of each way over the rounds, the medians of the per-round ratios,
and whether the three ways wrote the same pixels. The load average is printed too: the machine is shared.

    python benchmarks/bench_figures.py [--rounds 7] [--fmu-dir dist]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from harness.studies import plots
from harness.studies.fmu_choice import FMUChooser
from harness.studies.run import fmu_path, run_scenario
from harness.studies.scenarios import load

CASE = "appendix-w1-u0.5-ar"


def _series(fmu_dir: Path) -> list[tuple]:
    """[(title, series, twin series)] of the case and of its twin alone."""
    scenarios = load(None)
    chooser = FMUChooser(fmu_dir, "native", fmu_path)
    out = {}
    for name in (scenarios[CASE].twin, CASE):
        choice = chooser.choose(scenarios[name], [])
        result = run_scenario(scenarios[name], choice.plant, choice.controller, None, progress=False)
        if result.error is not None:
            raise SystemExit(f"bench_figures: {name}: {result.error}")
        out[name] = result.series
    twin = scenarios[CASE].twin
    return [(CASE, out[CASE], out[twin]), (twin, out[twin], None)]


def _write(cases, out: Path, reuse: bool, png: dict) -> tuple[float, float]:
    """(wall, CPU) seconds per case of writing the figures of ``cases`` into out/<case>/ (``png``: savefig's
    PNG options)."""
    from matplotlib.figure import Figure

    original = Figure.savefig
    if png:
        Figure.savefig = lambda self, *a, **k: original(self, *a, **{**k, **png})
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        for title, series, twin in cases:
            plots.write_figures(out / title, title, series, twin, v_max=200.0, reuse=reuse)
        return (time.perf_counter() - t0) / len(cases), (time.process_time() - c0) / len(cases)
    finally:
        Figure.savefig = original


def _pixels(path: Path):
    from PIL import Image

    return np.asarray(Image.open(path))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--fmu-dir", default="dist")
    args = parser.parse_args()
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    cases = _series(Path(args.fmu_dir))
    ways = {"fresh": (False, {}), "reused": (True, {}),
            "reused, PNG level 1": (True, {"pil_kwargs": {"compress_level": 1}})}
    times = {w: [] for w in ways}
    with tempfile.TemporaryDirectory(prefix="bench-figures-") as tmp:
        root = Path(tmp)
        for way, (reuse, png) in ways.items():  # warm-up: imports, fonts, the reused figures made once
            _write(cases, root / way, reuse, png)
        plots.freeze_heap()  # as pipe-cosim run's workers do after their first case
        names = list(ways)
        for r in range(args.rounds):
            for way in names[r % len(names):] + names[:r % len(names)]:
                reuse, png = ways[way]
                times[way].append(_write(cases, root / way, reuse, png))
        same = all(np.array_equal(_pixels(root / "fresh" / c / f), _pixels(root / way / c / f))
                   for way in names[1:] for c, _, _ in cases for f in plots.FIGURES)
        sizes = {way: sum((root / way / c / f).stat().st_size for c, _, _ in cases for f in plots.FIGURES) / len(cases)
                 for way in names}
    print(f"figures of one case (five PNGs), median of {args.rounds} rounds (CPU: this process's CPU time, which "
          "waits for no other job):")
    for way in names:
        wall, cpu = (statistics.median(t[k] for t in times[way]) * 1e3 for k in (0, 1))
        print(f"  {way:19s} {wall:7.1f} ms wall {cpu:7.1f} ms CPU per case   {sizes[way] / 1e3:6.0f} kB of PNG")
    for way in names[1:]:
        wall, cpu = (statistics.median(a[k] / b[k] for a, b in zip(times["fresh"], times[way])) for k in (0, 1))
        print(f"  fresh / {way}: {wall:.2f} wall, {cpu:.2f} CPU (medians of the per-round ratios)")
    print(f"  the same pixels in all three: {'yes' if same else 'NO'}")
    print(f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
