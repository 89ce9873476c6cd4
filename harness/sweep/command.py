"""The ``pipe-cosim sweep`` command line.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from harness.errors import HarnessError
from harness.studies.fmu_choice import CHOICES
from harness.sweep.execute import execute, open_client, write_manifest
from harness.sweep.figures import summary_text, write_figures
from harness.sweep.plan import TABLE, SweepError, Targets, plan_sweep
from harness.sweep.stability import stability_map
from harness.sweep.table import ResultTable, read_table


# -- command line -------------------------------------------------------------------------------------------
def run_sweep_command(args) -> int:
    argv = list(getattr(args, "argv", []) or ["sweep"])
    try:
        if args.workers is not None and args.workers < 1:
            raise SweepError(f"--workers {args.workers} is not accepted; accepted: an integer >= 1")
        if args.workers is not None and args.scheduler:
            raise SweepError("--workers and --scheduler exclude each other (an existing cluster is used unchanged)")
        if args.stability_map:
            if args.samples or args.uncertain:
                raise SweepError("--stability-map takes a --grid only (no --samples/--uncertain)")
            if args.keep_timeseries:
                raise SweepError("--stability-map runs no time simulation: --keep-timeseries does not apply")
        plan = plan_sweep(args)
        if args.stability_map:
            from fmu_plant.parameters import SPECS_BY_NAME

            for a in plan.axes:
                bare = a.name[len("plant."):] if a.name.startswith("plant.") else a.name
                if bare not in SPECS_BY_NAME or a.name.startswith("controller."):
                    raise SweepError(f"--stability-map --grid {a.name}: accepted: a plant parameter of "
                                     "fmu_plant.parameters: " + ", ".join(SPECS_BY_NAME))
            if not Targets(plan.paths[plan.scenario.plant], plan.paths[plan.scenario.controller]).project_plant:
                raise SweepError("--stability-map needs the project's plant (RotatingPipe): it linearises "
                                 "fmu_plant's model")
        out = Path(args.out)
        if plan.fmus is not None:
            for note in plan.fmus.notes:
                print(f"pipe-cosim sweep: {note}", file=sys.stderr)
        if not args.stability_map:
            write_manifest(plan, out, argv)
            ResultTable(out / TABLE, plan.columns).close()  # a table of other columns: error before any work
    except HarnessError as exc:
        print(f"pipe-cosim sweep: error: {exc}", file=sys.stderr)
        return 2
    if args.stability_map:
        wall0 = time.perf_counter()
        path = stability_map(plan, out, progress=not args.no_progress)
        rows = read_table(path)
        n_unstable = sum(1 for r in rows if r["status"] == "ok" and not r["stable"])
        print(f"{len(rows)} point(s), {n_unstable} unstable, {sum(r['status'] == 'failed' for r in rows)} "
              f"failed, {time.perf_counter() - wall0:.1f} s -> {path}")
        return 0

    client = cluster = None
    try:
        client, cluster = open_client(args.workers, args.scheduler)
        n_workers = len(client.scheduler_info().get("workers", {}))
        print(f"pipe-cosim sweep: {len(plan.points)} point(s) of {plan.scenario.name} on {n_workers} Dask "
              f"worker(s) ({'scheduler ' + args.scheduler if args.scheduler else 'LocalCluster'}); table "
              f"{out / TABLE}", file=sys.stderr)
        summary = execute(plan, client, out, progress=not args.no_progress, retry_failed=args.retry_failed)
    except KeyboardInterrupt:
        print(f"pipe-cosim sweep: interrupted; the finished points are in {out / TABLE} (rerun the same "
              "command to run the rest)", file=sys.stderr)
        return 130
    except HarnessError as exc:
        print(f"pipe-cosim sweep: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    rows = read_table(out / TABLE)
    ids = {p.id for p in plan.points}
    rows = [r for r in rows if r["point_id"] in ids]
    figures = [] if args.no_figures else write_figures(plan, rows, out)
    text = summary_text(plan, rows)
    (out / "summary.md").write_text(f"# {' '.join(['pipe-cosim'] + argv)}\n\n```\n{text}\n```\n"
                                    + "".join(f"\n![{p.stem}]({p.name})\n" for p in figures))
    rate = (summary.ok + summary.failed) / summary.wall_time if summary.wall_time > 0 else math.nan
    print(text)
    print(f"\n{summary.ok + summary.failed} point(s) run ({summary.skipped} already in the table) in "
          f"{summary.wall_time:.1f} s wall ({rate:.3g} points/s) -> {out / TABLE}")
    if summary.fmus:
        print(summary.fmu_text())
    return 0


def add_sweep_arguments(parser) -> None:
    parser.add_argument("--grid", action="append", metavar="NAME=START:STOP:COUNT",
                        help="grid axis: COUNT equally spaced values of a plant or controller parameter (NAME goes "
                             "to every FMU that has it, plant.NAME/controller.NAME to one); repeatable, points "
                             "are the product of the axes")
    parser.add_argument("--samples", type=int, default=None, metavar="N", help="Monte Carlo samples (per grid point)")
    parser.add_argument("--uncertain", action="append", metavar="NAME=P%|NAME=xA..B",
                        help="perturb the plant's parameter NAME uniformly within +-P %% of its nominal value, or "
                             "log-uniformly by a factor from A to B (e.g. damping_beta=x0.5..2); the controller "
                             "keeps its nominal model; repeatable")
    parser.add_argument("--seed", type=int, default=1, metavar="S", help="seed of the Monte Carlo draws (default 1)")
    parser.add_argument("--scenario", default=None, metavar="NAME",
                        help="base scenario (default: the first seed case, appendix-w1-u0.5-ar); see run --list")
    parser.add_argument("--scenarios", default=None, metavar="FILE",
                        help="scenarios file (default: the shipped harness/data/scenarios.json)")
    parser.add_argument("--controller", default=None, metavar="NAME|PATH.fmu",
                        help="controller FMU of the base scenario: a model name in the FMU folder or a .fmu path")
    parser.add_argument("--master", default=None, metavar="ALGORITHM", help="jacobi or gauss-seidel")
    parser.add_argument("--step", type=float, default=None, metavar="H", help="communication step in s (default 0.001)")
    parser.add_argument("--stop", type=float, default=None, metavar="T",
                        help="stop time in s (default: the scenario's)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="as in pipe-cosim run: a parameter for every point (INSTANCE.NAME=VALUE: one FMU)")
    parser.add_argument("--out", default="results/sweep", metavar="DIR",
                        help="output folder: sweep.csv, sweep.json, summary.md, figures (default results/sweep/)")
    parser.add_argument("--fmu-dir", default="dist", metavar="DIR",
                        help="folder of the project's FMUs, built there when missing (default dist/)")
    parser.add_argument("--fmus", choices=CHOICES, default="native",
                        help="the project's FMUs to run on, as for pipe-cosim run: native (dist/native/, plain C; the "
                             "default; a point whose plant values differ in a compiled-in parameter such as EI runs "
                             "on a native variant built for its values in the workers) or python (dist/); an FMU "
                             "the native set cannot give runs on the Python FMUs, with the reason")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the embedded LocalCluster (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="use this existing Dask cluster unchanged (its workers must see the FMU paths)")
    parser.add_argument("--keep-timeseries", action="store_true",
                        help="also write each point's time series to DIR/timeseries/POINT_ID/")
    parser.add_argument("--retry-failed", action="store_true", help="rerun the points recorded as failed")
    parser.add_argument("--stability-map", action="store_true",
                        help="instead of co-simulating: eigenvalues of the linearised plant at every grid point "
                             "(flutter boundary), stability.csv and stability_map.png; no time simulation")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
