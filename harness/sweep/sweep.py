"""``pipe-cosim sweep``: parameter studies of full co-simulations on Dask distributed (docs/sweep.md).

A *point* is one scenario run as ``pipe-cosim run`` runs it (plant + controller FMUs, and first its
uncontrolled twin with the same settings, for the dB reductions), with the point's parameter values applied
after the scenario's parameters and ``--set``. Points come from a grid (``--grid NAME=START:STOP:COUNT``,
the product of all axes) and/or Monte Carlo samples (``--samples N --uncertain NAME=P%``: the *plant's*
parameter NAME drawn uniformly from [x0 (1 - P/100), x0 (1 + P/100)] around its nominal x0, so the
controller keeps its nominal model; the draws of sample k depend only on --seed, k and NAME).

Everything is checked before the first point starts (names against the FMUs, values against
``fmu_plant.parameters.PARAMETER_SPECS`` and the variables' min/max). The points run as Dask tasks, in
worker processes with their own FMU instances (each unzipped into its own temporary folder); the client
writes one row per point to ``sweep.csv`` as results arrive (flushed), keyed by a deterministic point id, so
an interrupted sweep keeps its finished points, a rerun of the same command skips them, and a point rerun
after a worker died is written once.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import sys
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from harness.studies import metrics as metrics_mod
from harness.errors import HarnessError, ScenarioError
from harness.studies.run import check_run_options, fmu_path, run_scenario, scenario_metrics, with_run_options
from harness.studies.scenarios import Scenario, load
from harness.cosim.timing import whole_steps

TABLE = "sweep.csv"
MANIFEST = "sweep.json"
STABILITY_TABLE = "stability.csv"
STATUS_COLUMNS = ("status", "error")
STABILITY_KEYS = ("max_real_part", "stable", "critical_frequency_hz", "critical_kind", "unstable_modes",
                  "equilibrium_tip_lateral", "tip_over_length")
#: |equilibrium tip deflection| / L above which a map cell is hatched: the model keeps the foreshortening to
#: second order in w' (moderate rotations), so far beyond this the linearisation describes the model, not a pipe
LARGE_DEFLECTION = 0.1


class SweepError(ScenarioError):
    """A grid, uncertainty or sweep option that is not accepted (exit status 2, before any work)."""


# -- specifications ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Axis:
    """One grid axis: ``name`` as given (NAME or INSTANCE.NAME, also the column name) and its values."""

    name: str
    values: tuple


@dataclass(frozen=True)
class Uncertain:
    """A plant parameter perturbed uniformly by +-percent % around its nominal value."""

    name: str  # plant variable name (column name)
    percent: float
    nominal: float = math.nan


def _number(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise SweepError(f"{spec}: {what} {text!r} is not a number") from None
    if not math.isfinite(x):
        raise SweepError(f"{spec}: {what} {text!r} is not accepted; accepted: a finite number")
    return x


def parse_grid(text: str) -> Axis:
    """``NAME=START:STOP:COUNT`` -> Axis with COUNT equally spaced values from START to STOP (both included)."""
    spec = f"--grid {text!r}"
    name, sep, rng = text.partition("=")
    parts = rng.split(":")
    if not sep or not name.strip() or len(parts) != 3:
        raise SweepError(f"{spec} is not accepted; accepted: NAME=START:STOP:COUNT, e.g. omega=0.5:2.5:5")
    start, stop = (_number(p.strip(), w, spec) for p, w in zip(parts[:2], ("START", "STOP")))
    try:
        count = int(parts[2])
    except ValueError:
        count = 0
    if count < 1:
        raise SweepError(f"{spec}: COUNT {parts[2]!r} is not accepted; accepted: an integer >= 1")
    if count > 1 and start == stop:
        raise SweepError(f"{spec}: START = STOP with COUNT {count} repeats one value; accepted: START != STOP, "
                         "or COUNT 1")
    if count == 1 and start != stop:
        raise SweepError(f"{spec}: COUNT 1 with START != STOP; accepted: COUNT >= 2, or START = STOP")
    return Axis(name.strip(), tuple(float(v) for v in np.linspace(start, stop, count)))


def parse_uncertain(text: str) -> Uncertain:
    """``NAME=P%`` (or ``plant.NAME=P%``) with 0 < P < 100."""
    spec = f"--uncertain {text!r}"
    name, sep, pct = text.partition("=")
    name, pct = name.strip(), pct.strip()
    if not sep or not name or not pct.endswith("%"):
        raise SweepError(f"{spec} is not accepted; accepted: NAME=P% (a plant parameter, e.g. EI=5%)")
    head, dot, rest = name.partition(".")
    if dot:
        if head != "plant" or not rest:
            raise SweepError(f"{spec}: only the plant's parameters are perturbed (the controller keeps its "
                             f"nominal model); accepted: NAME=P% or plant.NAME=P%")
        name = rest
    p = _number(pct[:-1].strip(), "P", spec)
    if not 0 < p < 100:
        raise SweepError(f"{spec}: P = {p:g} is not accepted; accepted: 0 < P < 100 (percent of the nominal value)")
    return Uncertain(name, p)


def draw(seed: int, sample: int, u: Uncertain) -> float:
    """Sample ``sample``'s value of ``u``: uniform on [x0 (1 - p), x0 (1 + p)], reproducible from the seed."""
    rng = np.random.default_rng([seed, sample, zlib.crc32(u.name.encode())])
    return float(u.nominal * (1.0 + u.percent / 100.0 * rng.uniform(-1.0, 1.0)))


# -- the plan -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    id: str
    values: tuple  # ((column, value), ...) in column order
    sample: int | None
    settings: tuple  # ((NAME or INSTANCE.NAME, value), ...) applied after the scenario's and --set


@dataclass(frozen=True)
class PointTask:
    """What a worker needs for one point (picklable)."""

    point_id: str
    scenario: Scenario
    twin: Scenario | None
    plant: str
    controller: str
    twin_controller: str | None
    settings: tuple
    keep_timeseries: bool = False


@dataclass
class SweepPlan:
    scenario: Scenario
    twin: Scenario | None
    paths: dict  # FMU reference -> path (str)
    settings: list  # --set pairs
    axes: list
    uncertain: list
    samples: int
    seed: int
    points: list
    metric_keys: tuple
    base_key: str
    keep_timeseries: bool = False
    description: dict = field(default_factory=dict)

    @property
    def parameter_columns(self) -> list[str]:
        return (["sample"] if self.samples else []) + [a.name for a in self.axes] + [u.name for u in self.uncertain]

    @property
    def columns(self) -> list[str]:
        return (["point_id"] + self.parameter_columns + list(self.metric_keys) + list(metrics_mod.STABILITY_KEYS)
                + list(STATUS_COLUMNS))

    def task(self, p: Point) -> PointTask:
        s, t = self.scenario, self.twin
        return PointTask(p.id, s, t, self.paths[s.plant], self.paths[s.controller],
                         self.paths[t.controller] if t is not None else None,
                         tuple(self.settings) + p.settings, self.keep_timeseries)

    def row(self, p: Point, result: dict) -> dict:
        row = {"point_id": p.id, **({"sample": p.sample} if self.samples else {}), **dict(p.values)}
        metrics = result.get("metrics") or {}
        for k in self.metric_keys:
            row[k] = metrics.get(k)
        stability = result.get("stability") or {}
        for k in metrics_mod.STABILITY_KEYS:
            row[k] = stability.get(k)
        row["status"] = "failed" if result.get("error") else "ok"
        row["error"] = result.get("error") or ""
        return row


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def default_scenario(scenarios: dict[str, Scenario]) -> str:
    """The first seed case of the file (the first scenario if none is marked 'seed')."""
    return next((n for n, s in scenarios.items() if s.group == "seed"), next(iter(scenarios)))


class _Targets:
    """Model descriptions of the plant and controller FMUs, to check names and values before any work."""

    def __init__(self, plant_path: str, controller_path: str):
        from fmpy import read_model_description

        from harness.cosim.fmi import read_variables

        self.md = {}
        self.vars = {}
        self.model_names = {}
        for inst, path in (("plant", plant_path), ("controller", controller_path)):
            try:
                md = read_model_description(str(path))
            except Exception as exc:
                raise SweepError(f"FMU '{inst}': {path} is not a readable FMU ({exc})") from None
            self.md[inst] = {v.name: v for v in md.modelVariables}
            self.vars[inst] = read_variables(md)
            self.model_names[inst] = md.modelName
        self.project_plant = self.model_names["plant"] == "RotatingPipe"

    def hits(self, key: str, flag: str) -> tuple[list[str], str]:
        """The instances a setting NAME / INSTANCE.NAME goes to (as System.resolve_settings) and the name."""
        head, _, rest = key.partition(".")
        targets, name = ([head], rest) if rest and head in self.vars else (list(self.vars), key)
        hits = [t for t in targets if name in self.vars[t]]
        if not hits:
            where = f"FMU '{head}'" if len(targets) == 1 else "the plant or the controller FMU"
            known = sorted({n for t in targets for n, v in self.vars[t].items() if v.causality == "parameter"})
            raise SweepError(f"{flag} {key}: no parameter {name!r} in {where}; accepted: " + ", ".join(known))
        for t in hits:
            v = self.vars[t][name]
            if v.causality not in ("parameter", "input") or v.variability == "constant":
                raise SweepError(f"{flag} {key}: {t}.{name} has causality {v.causality!r}; only parameters "
                                 "and inputs can be swept")
            if v.type not in ("Real", "Integer"):
                raise SweepError(f"{flag} {key}: {t}.{name} is of type {v.type}; accepted: a Real or Integer "
                                 "parameter")
        return hits, name

    def check_value(self, inst: str, name: str, value: float, flag: str) -> None:
        """Range of the parameter (PARAMETER_SPECS for the project's plant, else the FMU's min/max)."""
        v = self.vars[inst][name]
        if v.type == "Integer" and not float(value).is_integer():
            raise SweepError(f"{flag}: {inst}.{name} = {value!r} is not accepted; accepted: an integer")
        if inst == "plant" and self.project_plant:
            from fmu_plant.errors import ParameterError
            from fmu_plant.parameters import SPECS_BY_NAME

            spec = SPECS_BY_NAME.get(name)
            if spec is not None:
                try:
                    spec.check(value)
                except ParameterError as exc:
                    raise SweepError(f"{flag}: {exc}") from None
                return
        mv = self.md[inst][name]
        lo = None if mv.min in (None, "") else float(mv.min)
        hi = None if mv.max in (None, "") else float(mv.max)
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            rng = f"[{'-inf' if lo is None else f'{lo:g}'}, {'inf' if hi is None else f'{hi:g}'}]"
            raise SweepError(f"{flag}: {inst}.{name} = {value!r} is not accepted; accepted: {rng}"
                             + (f" {v.unit}" if v.unit else ""))

    def plant_value(self, settings: list[tuple[str, object]], name: str):
        """The plant's value of ``name`` after the settings (last one wins), else the FMU's start value."""
        value = self.vars["plant"][name].start
        for key, x in settings:
            head, _, rest = key.partition(".")
            if (head == "plant" and rest == name) if rest and head in self.vars else key == name:
                value = x
        return value

    def plant_parameters(self, settings):
        """PlantParameters of the project's plant after the settings (cross-checks such as r_in < r_out)."""
        from fmu_plant.parameters import SPECS_BY_NAME, PlantParameters

        values = {}
        for name in SPECS_BY_NAME:
            if name not in self.vars["plant"]:
                continue
            v = self.vars["plant"][name]
            x = self.plant_value(settings, name)
            if v.type == "Enumeration":
                x = x if isinstance(x, str) and x in v.items else v.items[int(x) - 1]
            elif v.type == "Boolean":
                x = x if isinstance(x, bool) else str(x).strip().lower() in ("true", "1", "yes", "on")
            else:
                x = float(x)
            values[name] = x
        return PlantParameters.from_mapping(values)


def plan_sweep(args) -> SweepPlan:
    """Every check and every point, before any work (SweepError/ScenarioError: exit 2)."""
    scenarios = load(args.scenarios)
    name = args.scenario or default_scenario(scenarios)
    if name not in scenarios:
        raise SweepError(f"--scenario {name!r}: unknown scenario; pipe-cosim run --list shows the names")
    settings = check_run_options(args)
    base = with_run_options(scenarios[name], args, controller=True)
    twin = with_run_options(scenarios[base.twin], args, controller=False) if base.twin else None
    for s in (base, twin) if twin else (base,):
        whole_steps(f"{s.name}: stop time", s.stop_time, s.step, SweepError)
        whole_steps(f"{s.name}: output interval", s.output_interval, s.step, SweepError)
    axes = [parse_grid(g) for g in args.grid or []]
    uncertain = [parse_uncertain(u) for u in args.uncertain or []]
    samples = args.samples or 0
    if samples < 0 or (args.samples is not None and samples < 1):
        raise SweepError(f"--samples {args.samples} is not accepted; accepted: an integer >= 1")
    if samples and not uncertain:
        raise SweepError("--samples needs at least one --uncertain NAME=P%")
    if uncertain and not samples:
        raise SweepError("--uncertain needs --samples N (the number of Monte Carlo samples)")
    if not axes and not samples:
        raise SweepError("nothing to sweep: give --grid NAME=START:STOP:COUNT and/or --samples N with "
                         "--uncertain NAME=P%")
    if args.seed < 0:
        raise SweepError(f"--seed {args.seed} is not accepted; accepted: an integer >= 0")
    columns = [a.name for a in axes] + [u.name for u in uncertain]
    if len(set(columns)) < len(columns) or "sample" in columns:
        c = "sample" if "sample" in columns else next(c for c in columns if columns.count(c) > 1)
        raise SweepError(f"parameter {c!r} is given more than once in --grid/--uncertain" if c != "sample" else
                         "a parameter named 'sample' cannot be swept (the column holds the sample index)")

    paths = {}
    for ref in (base.plant, base.controller) + ((twin.plant, twin.controller) if twin else ()):
        if ref not in paths:
            paths[ref] = str(fmu_path(ref, Path(args.fmu_dir)))
    if twin is not None and twin.plant != base.plant:
        raise SweepError(f"scenario {base.name!r} and its twin {twin.name!r} use different plants")
    targets = _Targets(paths[base.plant], paths[base.controller])
    base_settings = base.settings() + list(settings)
    for key, _ in settings:
        targets.hits(key, "--set")
    owner: dict[tuple[str, str], str] = {}  # (instance, variable) -> the option that sets it

    def claim(hits, var, flag):
        for t in hits:
            if (t, var) in owner:
                raise SweepError(f"{flag} and {owner[t, var]} both set {t}.{var}; accepted: one of them")
            owner[t, var] = flag

    for a in axes:
        hits, var = targets.hits(a.name, "--grid")
        claim(hits, var, f"--grid {a.name}")
        for t in hits:
            for x in a.values:
                targets.check_value(t, var, x, f"--grid {a.name}")
    for k, u in enumerate(uncertain):
        claim(*targets.hits(f"plant.{u.name}", "--uncertain"), f"--uncertain {u.name}")
        if targets.vars["plant"][u.name].type != "Real":
            raise SweepError(f"--uncertain {u.name}: plant.{u.name} is not a Real parameter")
        x0 = float(targets.plant_value(base_settings, u.name))
        if x0 == 0.0:
            raise SweepError(f"--uncertain {u.name}={u.percent:g}%: the nominal value of plant.{u.name} is 0; a "
                             "relative uncertainty needs a nonzero nominal value (set one with --set)")
        uncertain[k] = u = Uncertain(u.name, u.percent, x0)
        for x in (x0 * (1 - u.percent / 100), x0 * (1 + u.percent / 100)):
            flag = f"--uncertain {u.name}={u.percent:g}% (nominal {x0:g})"
            targets.check_value("plant", u.name, x, flag)
            if targets.project_plant:  # cross-checks at the ends of the range (e.g. r_in < r_out)
                from fmu_plant.errors import ParameterError

                try:
                    targets.plant_parameters(base_settings + [(f"plant.{u.name}", x)])
                except ParameterError as exc:
                    raise SweepError(f"{flag}: {exc}") from None

    plant_changes = bool(targets.project_plant)
    description = {"scenario": asdict(base), "twin": asdict(twin) if twin else None,
                   "fmus": {k: str(v) for k, v in sorted(paths.items())}, "settings": [list(s) for s in settings]}
    base_key = _digest(description)
    grid = [()]
    for a in axes:
        grid = [g + ((a.name, x),) for g in grid for x in a.values]
    points = []
    for g in grid:
        for k in range(samples) if samples else [None]:
            mc = tuple((u.name, draw(args.seed, k, u)) for u in uncertain) if k is not None else ()
            values = g + mc
            point_settings = g + tuple((f"plant.{n}", x) for n, x in mc)
            pid = _digest({"base": base_key, "point": [[c, repr(float(x))] for c, x in values],
                           "sample": k})[:16]
            points.append(Point(pid, values, k, point_settings))
    if plant_changes:
        from fmu_plant.errors import ParameterError

        for p in points:
            try:
                targets.plant_parameters(base_settings + list(p.settings))
            except ParameterError as exc:
                raise SweepError(f"point {', '.join(f'{c} = {x:g}' for c, x in p.values)}: {exc}") from None
    keys = metrics_mod.KEYS if twin is not None else tuple(k for k in metrics_mod.KEYS
                                                           if k not in metrics_mod.TWIN_KEYS)
    return SweepPlan(base, twin, paths, list(settings), axes, uncertain, samples, args.seed, points, keys,
                     base_key, bool(getattr(args, "keep_timeseries", False)), description)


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


# -- the results table --------------------------------------------------------------------------------------
def _cell(x) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    return str(x)


class ResultTable:
    """``sweep.csv``: one row per point id, appended and flushed as results arrive."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            self._load()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists()
        self._file = self.path.open("a", newline="")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(self.columns)
            self._file.flush()

    def _load(self) -> None:
        with self.path.open(newline="") as f:
            text = f.read()
        reader = csv.reader(text.splitlines(keepends=True))
        try:
            header = next(reader)
        except (StopIteration, csv.Error):
            header = []
        if header != self.columns:
            raise SweepError(f"{self.path} holds a table with other columns ({', '.join(header) or 'none'}); "
                             f"expected {', '.join(self.columns)}: use another --out, or remove the file")
        clean = True
        try:
            for cells in reader:
                row = dict(zip(self.columns, cells))
                if len(cells) != len(self.columns) or row["status"] not in ("ok", "failed"):
                    clean = False  # a row cut short by an interruption: that point runs again
                    continue
                if row["point_id"] in self.rows:
                    clean = False
                self.rows[row["point_id"]] = row
        except csv.Error:
            clean = False
        if not text.endswith("\n"):
            clean = False
        if not clean:
            self.rewrite()

    def append(self, row: dict) -> bool:
        """Write the row unless its point is already in the table; True if written."""
        if row["point_id"] in self.rows:
            return False
        cells = {k: _cell(row.get(k)) for k in self.columns}
        self._writer.writerow([cells[k] for k in self.columns])
        self._file.flush()
        self.rows[row["point_id"]] = cells
        return True

    def drop(self, ids) -> None:
        for i in ids:
            self.rows.pop(i, None)
        self.rewrite()

    def rewrite(self, order: list[str] | None = None) -> None:
        """Rewrite the file from the rows (in ``order``, then the others), atomically."""
        ids = [i for i in (order or []) if i in self.rows]
        ids += [i for i in self.rows if i not in set(ids)]
        tmp = self.path.with_suffix(".csv.part")
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            for i in ids:
                w.writerow([self.rows[i].get(k, "") for k in self.columns])
        if getattr(self, "_file", None) is not None:
            self._file.close()
        tmp.replace(self.path)
        self._file = self.path.open("a", newline="")
        self._writer = csv.writer(self._file)

    def close(self) -> None:
        self._file.close()


def read_table(path: Path) -> list[dict]:
    """A sweep.csv (or stability.csv) back as dicts: numbers as float ('' -> nan), point_id/status/error/kind
    as text."""
    text_cols = {"point_id", "status", "error", "critical_kind"}
    out = []
    with Path(path).open(newline="") as f:
        for row in csv.DictReader(f):
            out.append({k: v if k in text_cols else (float(v) if v not in ("", "true", "false")
                                                    else {"": math.nan, "true": 1.0, "false": 0.0}[v])
                        for k, v in row.items()})
    return out


def _write_series(path: Path, series: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(series)
    np.savetxt(path, np.column_stack([series[c] for c in cols]), delimiter=",", header=",".join(cols),
               comments="", fmt="%.10g")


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
                            _write_series(out / "timeseries" / p.id / fname, result[key])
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


def _write_manifest(plan: SweepPlan, out: Path, argv: list[str]) -> None:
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
           "uncertain": {u.name: {"percent": u.percent, "nominal": u.nominal, "distribution": "uniform"}
                         for u in plan.uncertain},
           "samples": plan.samples, "seed": plan.seed, **plan.description}
    path.write_text(json.dumps(doc, indent=2, default=str) + "\n")


# -- figures and summary ------------------------------------------------------------------------------------
def _main_metric(rows: list[dict], keys) -> str:
    return "lateral_deflection_reduction_db" if "lateral_deflection_reduction_db" in keys else "lateral_deflection_rms"


def write_figures(plan: SweepPlan, rows: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metric = _main_metric(rows, plan.metric_keys)
    paths = []
    ok = [r for r in rows if r["status"] == "ok"]
    label = {"lateral_deflection_reduction_db": "reduction of the lateral tip RMS (dB)",
             "lateral_deflection_rms": "lateral tip RMS (m)"}[metric]
    title = f"{plan.scenario.name} ({Path(plan.scenario.controller).stem})"
    if len(plan.axes) == 2:
        ax_x, ax_y = plan.axes
        grid = np.full((len(ax_y.values), len(ax_x.values)), np.nan)
        for j, y in enumerate(ax_y.values):
            for i, x in enumerate(ax_x.values):
                vals = [r[metric] for r in ok if r[ax_x.name] == x and r[ax_y.name] == y]
                if vals:
                    grid[j, i] = float(np.nanmean(vals))
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        im = ax.pcolormesh(_edges(ax_x.values), _edges(ax_y.values), grid, cmap="viridis", shading="flat")
        fig.colorbar(im, ax=ax, label=label + (" (mean over samples)" if plan.samples else ""))
        if grid.size <= 100:
            for j, y in enumerate(ax_y.values):
                for i, x in enumerate(ax_x.values):
                    ax.text(x, y, "failed" if np.isnan(grid[j, i]) else f"{grid[j, i]:.3g}", ha="center",
                            va="center", fontsize=7, color="w")
        ax.set_xlabel(ax_x.name)
        ax.set_ylabel(ax_y.name)
        ax.set_title(title, fontsize=9)
        paths.append(_save(fig, out / "sweep_heatmap.png"))
    elif len(plan.axes) == 1:
        a = plan.axes[0]
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        xs = [r[a.name] for r in ok]
        ax.plot(xs, [r[metric] for r in ok], "o", ms=4)
        ax.set_xlabel(a.name)
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        paths.append(_save(fig, out / "sweep_line.png"))
    if plan.samples:
        vals = np.array([r[metric] for r in ok], float)
        vals = vals[np.isfinite(vals)]
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        ax.hist(vals, bins=max(5, min(40, int(np.sqrt(max(len(vals), 1))) * 2)), color="C0")
        ax.set_xlabel(label)
        ax.set_ylabel("points")
        failed = sum(r["status"] == "failed" for r in rows)
        ax.set_title(f"{title}: {len(vals)} points" + (f", {failed} failed" if failed else ""), fontsize=9)
        paths.append(_save(fig, out / "sweep_histogram.png"))
    return paths


def _edges(values) -> np.ndarray:
    v = np.asarray(values, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def summary_text(plan: SweepPlan, rows: list[dict], worst: int = 5) -> str:
    metric = _main_metric(rows, plan.metric_keys)
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    lines = [f"{len(rows)} point(s): {len(ok)} ok, {len(failed)} failed"]
    vals = np.array([r[metric] for r in ok], float)
    vals = vals[np.isfinite(vals)]
    if vals.size:
        lines.append(f"{metric}: mean {vals.mean():.4g}, std {vals.std():.3g}, min {vals.min():.4g}, "
                     f"5th percentile {np.percentile(vals, 5):.4g}, max {vals.max():.4g}")
    if plan.samples and ok:
        pcols = plan.parameter_columns
        # worst: the smallest reduction (or the largest residual RMS)
        sign = 1.0 if metric.endswith("_db") else -1.0
        ranked = sorted(ok, key=lambda r: sign * (r[metric] if math.isfinite(r[metric]) else math.inf))[:worst]
        lines.append(f"worst {len(ranked)} point(s) by {metric}:")
        lines.append("  " + "  ".join(f"{c:>{16 if c == 'point_id' else 12}}" for c in ["point_id"] + pcols)
                     + f"  {metric}")
        for r in ranked:
            lines.append("  " + "  ".join(f"{r[c]:>12.6g}" if c != "point_id" else f"{r[c]:>16}"
                                          for c in ["point_id"] + pcols + [metric]))
    for r in failed[:worst]:
        first = r["error"].splitlines()[0] if r["error"] else ""
        lines.append(f"failed {r['point_id']}: " + ", ".join(f"{c} = {r[c]:g}" for c in plan.parameter_columns)
                     + f": {first}")
    return "\n".join(lines)


# -- stability map (linearisation, no time simulation) ------------------------------------------------------
def stability_map(plan: SweepPlan, out: Path, progress: bool = True) -> Path:
    """Eigenvalues of the plant linearised about its spinning equilibrium at every grid point (as
    ``pipe-cosim modes``); writes stability.csv and, for two axes, stability_map.png."""
    from tqdm import tqdm

    from fmu_plant.analysis import modal_analysis
    from fmu_plant.errors import PlantError
    from fmu_plant.model import PipeModel

    targets = _Targets(plan.paths[plan.scenario.plant], plan.paths[plan.scenario.controller])
    n_var = targets.vars["plant"].get("n_modes")
    n = int(float(n_var.start)) if n_var is not None else 3
    base = plan.scenario.settings() + list(plan.settings)
    cols = [a.name for a in plan.axes]
    columns = ["point_id"] + cols + list(STABILITY_KEYS) + list(STATUS_COLUMNS)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for p in tqdm(plan.points, desc="stability map", unit="point", disable=None if progress else True):
        row = {"point_id": p.id, **dict(p.values), "status": "ok", "error": ""}
        try:
            params = targets.plant_parameters(base + list(p.settings))
            r = modal_analysis(PipeModel(params, n))
            k = int(np.argmax(r.eigenvalues.real))
            scale = max(1.0, float(np.max(np.abs(r.eigenvalues))))
            row.update(max_real_part=float(r.eigenvalues.real[k]), stable=r.stable,
                       critical_frequency_hz=float(r.frequencies_hz[k]), critical_kind=r.kinds[k],
                       unstable_modes=int(np.sum(r.eigenvalues.real > 1e-9 * scale)),
                       equilibrium_tip_lateral=float(r.tip_lateral), tip_over_length=abs(r.tip_lateral) / params.L)
        except PlantError as exc:
            row.update(status="failed", error=str(exc))
        rows.append(row)
    path = out / STABILITY_TABLE
    tmp = path.with_suffix(".csv.part")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            w.writerow([_cell(row.get(c)) for c in columns])
    tmp.replace(path)
    if len(plan.axes) == 2:
        _plot_stability(plan, rows, out / "stability_map.png", n)
    return path


def _plot_stability(plan: SweepPlan, rows, path: Path, n: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax_x, ax_y = plan.axes
    growth = np.full((len(ax_y.values), len(ax_x.values)), np.nan)
    unstable = np.full_like(growth, np.nan)
    large = np.zeros_like(growth)
    index = {(r[ax_x.name], r[ax_y.name]): r for r in rows}
    for j, y in enumerate(ax_y.values):
        for i, x in enumerate(ax_x.values):
            r = index[(x, y)]
            if r["status"] == "ok":
                growth[j, i] = r["max_real_part"]
                unstable[j, i] = 0.0 if r["stable"] else 1.0
                large[j, i] = 1.0 if r["tip_over_length"] > LARGE_DEFLECTION else 0.0
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    lim = float(np.nanmax(np.abs(growth))) if np.isfinite(growth).any() else 1.0
    im = ax.pcolormesh(_edges(ax_x.values), _edges(ax_y.values), growth, cmap="RdBu_r", vmin=-lim, vmax=lim,
                       shading="flat")
    fig.colorbar(im, ax=ax, label="largest real part of the eigenvalues (1/s)")
    if len(ax_x.values) > 1 and len(ax_y.values) > 1 and np.nanmin(unstable) < 0.5 < np.nanmax(unstable):
        ax.contour(ax_x.values, ax_y.values, unstable, levels=[0.5], colors="k", linewidths=1.5)
    if large.any():  # hatch the cells whose equilibrium is beyond moderate deflection
        from matplotlib.patches import Rectangle

        ex, ey = _edges(ax_x.values), _edges(ax_y.values)
        for j, i in zip(*np.nonzero(large)):
            ax.add_patch(Rectangle((ex[i], ey[j]), ex[i + 1] - ex[i], ey[j + 1] - ey[j], fill=False, hatch="//",
                                   edgecolor="0.35", linewidth=0.0))
    ax.set_xlabel(ax_x.name)
    ax.set_ylabel(ax_y.name)
    ax.set_title(f"stability of the linearised plant ({plan.scenario.name} plant parameters, n = {n})\n"
                 f"black: flutter boundary; hatched: |tip| > {LARGE_DEFLECTION:g} L at the equilibrium", fontsize=8)
    _save(fig, path)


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
            if not _Targets(plan.paths[plan.scenario.plant], plan.paths[plan.scenario.controller]).project_plant:
                raise SweepError("--stability-map needs the project's plant (RotatingPipe): it linearises "
                                 "fmu_plant's model")
        out = Path(args.out)
        if not args.stability_map:
            _write_manifest(plan, out, argv)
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
    return 0


def add_sweep_arguments(parser) -> None:
    parser.add_argument("--grid", action="append", metavar="NAME=START:STOP:COUNT",
                        help="grid axis: COUNT equally spaced values of a plant or controller parameter (NAME goes "
                             "to every FMU that has it, plant.NAME/controller.NAME to one); repeatable, points "
                             "are the product of the axes")
    parser.add_argument("--samples", type=int, default=None, metavar="N", help="Monte Carlo samples (per grid point)")
    parser.add_argument("--uncertain", action="append", metavar="NAME=P%",
                        help="perturb the plant's parameter NAME uniformly within +-P %% of its nominal value "
                             "(the controller keeps its nominal model); repeatable")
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
