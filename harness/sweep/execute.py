"""Running a plan on Dask distributed: one point per task (``run_point``, in a worker process with its own
FMU instances), rows written by the client as results arrive.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from harness.studies import metrics as metrics_mod
from harness.studies.run import run_scenario, scenario_metrics
from harness.sweep.plan import MANIFEST, TABLE, PointTask, SweepError, SweepPlan
from harness.sweep.table import ResultTable, write_series


# -- one point, in a worker process -------------------------------------------------------------------------
def _point_fmus(task: PointTask) -> tuple[dict, dict, list[str], float]:
    """{role: path}, {role: kind}, notes and build seconds of a point's FMUs (native variants built here)."""
    from harness.sweep.fmus import resolve

    if not task.fmus:  # a task made without a choice (the Python FMUs of the plan's paths)
        paths = {"plant": task.plant, "controller": task.controller, "twin_plant": task.plant,
                 "twin_controller": task.twin_controller}
        return paths, {}, [], 0.0
    paths, kinds, notes, seconds = {}, {}, [], 0.0
    for role, ref in task.fmus:
        paths[role], kinds[role], note, built = resolve(role, ref)
        seconds += built
        if note and note not in notes:
            notes.append(note)
    return paths, kinds, notes, seconds


def _refused(error, kinds: dict, prefix: str) -> str | None:
    """The role whose native FMU refused a value at initialisation (fmi2Set* -> fmi2Error before the first
    step, "not accepted" in its log), or None: that point reruns with the Python FMU of the role."""
    from harness.errors import FMUCallError

    if not isinstance(error, FMUCallError) or error.time is not None or not error.call.startswith("fmi2Set"):
        return None
    role = prefix + error.instance
    if kinds.get(role) != "native" or not any("not accepted" in m for m in error.messages):
        return None
    return role


def run_point(task: PointTask) -> dict:
    """Run the twin (if any) and the case of one point; never raises (a failure is in 'error')."""
    out = {"id": task.point_id, "metrics": {}, "error": "", "pid": os.getpid(), "series": None, "twin_series": None,
           "fmus": "", "plant_fmu": "", "fmu_notes": [], "build_time": 0.0}
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        from harness.sweep.fmus import label

        paths, kinds, notes, out["build_time"] = _point_fmus(task)
        fallbacks = dict(task.fmus)
        for _attempt in range(len(paths) + 1):
            out.update(fmus=label(kinds.values()), plant_fmu=paths["plant"], fmu_notes=notes)
            result, twin, error, prefix = _run_pair(task, paths)
            role = _refused(error, kinds, prefix)
            if role is None or not fallbacks[role].fallback:
                break
            refusal = next(m for m in error.messages if "not accepted" in m).split("]", 1)[-1].strip()
            notes = notes + [f"{role} {Path(paths[role]).stem}: Python FMU (the native FMU refused: {refusal})"]
            paths[role], kinds[role] = fallbacks[role].fallback, "python"
        if task.keep_timeseries:
            out["twin_series"] = twin.series if twin is not None else None
            out["series"] = result.series if result is not None else None
        if twin is not None and twin.error is not None:
            out["error"] = f"uncontrolled twin {task.twin.name}: {twin.error}"
        elif result.error is not None:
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


def _run_pair(task: PointTask, paths: dict):
    """(case result, twin result, the first error, "twin_" or "" for whose it is) of one point."""
    twin = None
    if task.twin is not None:
        twin = run_scenario(task.twin, Path(paths["twin_plant"]), Path(paths["twin_controller"]), None,
                            task.settings, progress=False, strict=False)
        if twin.error is not None:
            return None, twin, twin.error, "twin_"
    result = run_scenario(task.scenario, Path(paths["plant"]), Path(paths["controller"]), None, task.settings,
                          progress=False, strict=True)
    return result, twin, result.error, ""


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
    fmus: dict = field(default_factory=dict)  # native / python / native + python -> points
    notes: dict = field(default_factory=dict)  # why an FMU of a point is the Python one -> points
    builds: list = field(default_factory=list)  # seconds of each point's variant builds (points that built)

    def fmu_text(self) -> str:
        """One line: the points per FMU set, the variants built in the workers, the Python fallbacks."""
        parts = [f"{n} on {k} FMUs" for k, n in sorted(self.fmus.items()) if k]
        if self.builds:
            b = sorted(self.builds)
            parts.append(f"{len(b)} point(s) built their native variant in the workers ({b[len(b) // 2]:.1f} s "
                         f"median, {max(b):.1f} s max)")
        text = "; ".join(parts)
        for note, n in self.notes.items():
            text += f"\n  {n} point(s): {note}"
        return text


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
                summary.fmus[row["fmus"]] = summary.fmus.get(row["fmus"], 0) + 1
                if result.get("build_time"):
                    summary.builds.append(result["build_time"])
                for note in result.get("fmu_notes") or ():
                    if note not in summary.notes:  # a fallback is said on the terminal when it first happens
                        tqdm.write(f"pipe-cosim sweep: point {p.id}: {note}", file=sys.stderr)
                    summary.notes[note] = summary.notes.get(note, 0) + 1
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
    if plan.fmus is not None:
        doc["fmu_choice"] = {**plan.fmus.describe(), "notes": plan.fmus.notes}
    path.write_text(json.dumps(doc, indent=2, default=str) + "\n")


