"""Running a plan on Dask distributed: one point per task (``run_point``, in a worker process with its own
FMU instances), rows written by the client as results arrive.
"""
from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

from harness.studies import metrics as metrics_mod
from harness.studies.run import run_scenario, scenario_metrics
from harness.sweep.plan import MANIFEST, TABLE, PointTask, SweepError, SweepPlan
from harness.sweep.table import ResultTable, write_series


# -- one point, in a worker process -------------------------------------------------------------------------
def run_point(task: PointTask) -> dict:
    """Run the twin (if any) and the case of one point; never raises (a failure is in 'error')."""
    out = {"id": task.point_id, "metrics": {}, "error": "", "pid": os.getpid(), "series": None, "twin_series": None}
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        twin = None
        if task.twin is not None:
            twin = run_scenario(task.twin, Path(task.plant), Path(task.twin_controller), None, task.settings,
                                progress=False, strict=False)
            if task.keep_timeseries:
                out["twin_series"] = twin.series
            if twin.error is not None:
                out["error"] = f"uncontrolled twin {task.twin.name}: {twin.error}"
                return out
        result = run_scenario(task.scenario, Path(task.plant), Path(task.controller), None, task.settings,
                              progress=False, strict=True)
        if task.keep_timeseries:
            out["series"] = result.series
        if result.error is not None:
            out["error"] = f"{task.scenario.name}: {result.error}"
        else:
            out["metrics"] = scenario_metrics(result, twin) or {}
            if result.series is not None and len(result.series["time"]) >= 2:
                out["stability"] = metrics_mod.stability(result.series, result.spinup_end,
                                                         task.scenario.quasi_static_cutoff_hz)
    except Exception as exc:  # anything unexpected fails this point only, with its message
        out["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        out["wall_time"] = time.perf_counter() - wall0
        out["cpu_time"] = time.process_time() - cpu0
    return out


# -- the engine ---------------------------------------------------------------------------------------------
def open_client(workers: int | None = None, scheduler: str | None = None):
    """(client, cluster): an existing scheduler, or an embedded LocalCluster of single-threaded worker processes
    (one per core unless ``workers``)."""
    import logging

    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


@dataclass
class SweepSummary:
    total: int
    skipped: int
    ok: int = 0
    failed: int = 0
    wall_time: float = 0.0


def execute(plan: SweepPlan, client, out: Path, progress: bool = True, on_result=None,
            retry_failed: bool = False) -> SweepSummary:
    """Submit the points not yet in ``out/sweep.csv`` and write their rows as they arrive."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    out = Path(out)
    table = ResultTable(out / TABLE, plan.columns)
    try:
        if retry_failed:
            table.drop([i for i, r in table.rows.items() if r["status"] == "failed"])
        todo = [p for p in plan.points if p.id not in table.rows]
        summary = SweepSummary(len(plan.points), len(plan.points) - len(todo))
        wall0 = time.perf_counter()
        by_key = {}
        futures = []
        for p in todo:
            f = client.submit(run_point, plan.task(p), key=f"pipe-cosim-point-{p.id}", pure=False)
            by_key[f.key] = p
            futures.append(f)
        with tqdm(total=len(plan.points), initial=summary.skipped, desc="sweep", unit="point",
                  disable=None if progress else True, dynamic_ncols=True) as bar:
            for f in as_completed(futures):
                p = by_key[f.key]
                try:
                    result = f.result()
                except Exception as exc:  # e.g. KilledWorker: the point took down workers repeatedly
                    result = {"metrics": {}, "error": f"{type(exc).__name__}: {exc}"}
                f.release()
                row = plan.row(p, result)
                if not table.append(row):
                    continue
                if plan.keep_timeseries:
                    for key, fname in (("series", "timeseries.csv"), ("twin_series", "twin_timeseries.csv")):
                        if result.get(key) is not None:
                            write_series(out / "timeseries" / p.id / fname, result[key])
                if row["status"] == "ok":
                    summary.ok += 1
                else:
                    summary.failed += 1
                bar.update(1)
                bar.set_postfix(ok=summary.ok, failed=summary.failed, refresh=False)
                if on_result is not None:
                    on_result(row, result)
        summary.wall_time = time.perf_counter() - wall0
        table.rewrite([p.id for p in plan.points])
    finally:
        table.close()
    return summary


def write_manifest(plan: SweepPlan, out: Path, argv: list[str]) -> None:
    path = out / MANIFEST
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except json.JSONDecodeError:
            old = {}
        if old.get("base_key") not in (None, plan.base_key):
            raise SweepError(f"{out} holds a sweep of another base (scenario, FMUs, --set, --step, --stop or "
                             f"--master differ; see {path}); use another --out, or remove {path} and {TABLE}")
    out.mkdir(parents=True, exist_ok=True)
    doc = {"base_key": plan.base_key, "command": "pipe-cosim " + " ".join(argv), "columns": plan.columns,
           "grid": {a.name: list(a.values) for a in plan.axes},
           "uncertain": {u.name: u.manifest()
                         for u in plan.uncertain},
           "samples": plan.samples, "seed": plan.seed, **plan.description}
    path.write_text(json.dumps(doc, indent=2, default=str) + "\n")


