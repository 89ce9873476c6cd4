"""The plan of a sweep: grid axes and Monte Carlo uncertainties parsed from the command line, checked
against the FMUs and the parameter specifications before any work, and the points they make (docs/sweep.md).
"""
from __future__ import annotations

import hashlib
import json
import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from harness.cosim.timing import whole_steps
from harness.errors import ScenarioError
from harness.values import finite_number
from harness.studies import metrics as metrics_mod
from harness.studies.run import check_run_options, fmu_path, with_run_options
from harness.studies.scenarios import Scenario, load

TABLE = "sweep.csv"
MANIFEST = "sweep.json"
STABILITY_TABLE = "stability.csv"
STATUS_COLUMNS = ("status", "error")
#: which FMUs a point ran on (native, python, native + python), the plant FMU of the case, why any is Python
FMU_COLUMNS = ("fmus", "plant_fmu", "fmu_notes")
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
    """A plant parameter drawn around its nominal value x0: ``uniform`` on [x0 (1 - p), x0 (1 + p)] (``NAME=P%``,
    p = P / 100) or ``log-uniform`` on [x0 a, x0 b] (``NAME=xA..B``: log(x / x0) uniform on [log a, log b], so a
    factor range such as x0.5..2 is symmetric on a log scale: a factor below 1 as likely as its inverse)."""

    name: str  # plant variable name (column name)
    low: float  # factor of the nominal value at the low end of the range
    high: float  # ... and at the high end
    distribution: str = "uniform"  # or "log-uniform"
    nominal: float = math.nan

    @property
    def percent(self) -> float | None:
        """P of ``NAME=P%``; None for a factor range."""
        return 100.0 * (self.high - 1.0) if self.distribution == "uniform" else None

    @property
    def spec(self) -> str:
        """The range as given on the command line (``P%`` or ``xA..B``)."""
        return f"{self.percent:g}%" if self.distribution == "uniform" else f"x{self.low:g}..{self.high:g}"

    def manifest(self) -> dict:
        out = {"nominal": self.nominal, "distribution": self.distribution, "low_factor": self.low,
               "high_factor": self.high}
        if self.distribution == "uniform":
            out["percent"] = self.percent
        return out


def _number(text: str, what: str, spec: str) -> float:
    return finite_number(text, f"{spec}: {what}", SweepError)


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
    """``NAME=P%`` (uniform, 0 < P < 100) or ``NAME=xA..B`` (log-uniform factor, 0 < A < B); ``plant.NAME`` too."""
    spec = f"--uncertain {text!r}"
    accepted = "NAME=P% (uniform, e.g. EI=5%) or NAME=xA..B (log-uniform factor, e.g. damping_beta=x0.5..2)"
    name, sep, rng = text.partition("=")
    name, rng = name.strip(), rng.strip()
    if not sep or not name or not (rng.endswith("%") or rng.startswith("x")):
        raise SweepError(f"{spec} is not accepted; accepted: {accepted} of a plant parameter")
    head, dot, rest = name.partition(".")
    if dot:
        if head != "plant" or not rest:
            raise SweepError(f"{spec}: only the plant's parameters are perturbed (the controller keeps its "
                             f"nominal model); accepted: {accepted}, NAME or plant.NAME")
        name = rest
    if rng.endswith("%"):
        p = _number(rng[:-1].strip(), "P", spec)
        if not 0 < p < 100:
            raise SweepError(f"{spec}: P = {p:g} is not accepted; accepted: 0 < P < 100 (percent of the nominal "
                             "value)")
        return Uncertain(name, 1.0 - p / 100.0, 1.0 + p / 100.0, "uniform")
    a, dots, b = rng[1:].partition("..")
    if not dots:
        raise SweepError(f"{spec} is not accepted; accepted: {accepted}")
    a, b = _number(a.strip(), "A", spec), _number(b.strip(), "B", spec)
    if not 0 < a < b:
        raise SweepError(f"{spec}: factors A = {a:g}, B = {b:g} are not accepted; accepted: 0 < A < B (factors of "
                         "the nominal value)")
    return Uncertain(name, a, b, "log-uniform")


def draw(seed: int, sample: int, u: Uncertain) -> float:
    """Sample ``sample``'s value of ``u``, reproducible from the seed, the sample index and the name: uniform on
    [x0 low, x0 high], or x0 exp(uniform on [log low, log high]) (log-uniform). Both use one uniform number r in
    [-1, 1) of the same generator, so a parameter's draws do not depend on the other parameters."""
    rng = np.random.default_rng([seed, sample, zlib.crc32(u.name.encode())])
    r = rng.uniform(-1.0, 1.0)
    if u.distribution == "uniform":
        return float(u.nominal * (1.0 + (u.high - 1.0) * r))
    la, lb = math.log(u.low), math.log(u.high)
    return float(u.nominal * math.exp(0.5 * (la + lb) + 0.5 * (lb - la) * r))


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
    fmus: tuple = ()  # ((role, harness.sweep.fmus.FMURef), ...): the FMUs of the point (empty: the paths above)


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
    fmus: object = None  # harness.sweep.fmus.SweepFMUs (None: the Python FMUs of ``paths``, e.g. a stability map)

    @property
    def parameter_columns(self) -> list[str]:
        return (["sample"] if self.samples else []) + [a.name for a in self.axes] + [u.name for u in self.uncertain]

    @property
    def columns(self) -> list[str]:
        return (["point_id"] + self.parameter_columns + list(self.metric_keys) + list(metrics_mod.STABILITY_KEYS)
                + list(FMU_COLUMNS) + list(STATUS_COLUMNS))

    def task(self, p: Point) -> PointTask:
        s, t = self.scenario, self.twin
        return PointTask(p.id, s, t, self.paths[s.plant], self.paths[s.controller],
                         self.paths[t.controller] if t is not None else None,
                         tuple(self.settings) + p.settings, self.keep_timeseries,
                         self.fmus.refs(p.settings) if self.fmus is not None else ())

    def row(self, p: Point, result: dict) -> dict:
        row = {"point_id": p.id, **({"sample": p.sample} if self.samples else {}), **dict(p.values)}
        metrics = result.get("metrics") or {}
        for k in self.metric_keys:
            row[k] = metrics.get(k)
        stability = result.get("stability") or {}
        for k in metrics_mod.STABILITY_KEYS:
            row[k] = stability.get(k)
        row["fmus"] = result.get("fmus", "")
        row["plant_fmu"] = result.get("plant_fmu", "")
        row["fmu_notes"] = "; ".join(result.get("fmu_notes") or ())
        row["status"] = "failed" if result.get("error") else "ok"
        row["error"] = result.get("error") or ""
        return row


def _fields(s: Scenario) -> dict:
    """The scenario's fields for the point ids; ``disturbance_time`` only when set, so the ids of the sweeps made
    before it existed stay valid."""
    d = asdict(s)
    if d.get("disturbance_time") is None:
        d.pop("disturbance_time", None)
    return d


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def default_scenario(scenarios: dict[str, Scenario]) -> str:
    """The first seed case of the file (the first scenario if none is marked 'seed')."""
    return next((n for n, s in scenarios.items() if s.group == "seed"), next(iter(scenarios)))


class Targets:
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
    targets = Targets(paths[base.plant], paths[base.controller])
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
            raise SweepError(f"--uncertain {u.name}={u.spec}: the nominal value of plant.{u.name} is 0; a "
                             "relative uncertainty needs a nonzero nominal value (set one with --set)")
        uncertain[k] = u = Uncertain(u.name, u.low, u.high, u.distribution, x0)
        for x in (x0 * u.low, x0 * u.high):
            flag = f"--uncertain {u.name}={u.spec} (nominal {x0:g})"
            targets.check_value("plant", u.name, x, flag)
            if targets.project_plant:  # cross-checks at the ends of the range (e.g. r_in < r_out)
                from fmu_plant.errors import ParameterError

                try:
                    targets.plant_parameters(base_settings + [(f"plant.{u.name}", x)])
                except ParameterError as exc:
                    raise SweepError(f"{flag}: {exc}") from None

    plant_changes = bool(targets.project_plant)
    description = {"scenario": _fields(base), "twin": _fields(twin) if twin else None,
                   "fmus": {k: str(v) for k, v in sorted(paths.items())}, "settings": [list(s) for s in settings]}
    fmus = None
    mode = getattr(args, "fmus", "python")
    if not getattr(args, "stability_map", False):
        from harness.sweep.fmus import SweepFMUs

        fmus = SweepFMUs(base, twin, settings, Path(args.fmu_dir), mode, fmu_path)
        if mode != "python":  # the Python sweep's ids stay those of the sweeps made before --fmus existed
            description["fmu_choice"] = fmus.describe()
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
    if base.disturbance_time is not None:
        keys = tuple(keys) + metrics_mod.DISTURBANCE_KEYS
    plan = SweepPlan(base, twin, paths, list(settings), axes, uncertain, samples, args.seed, points, keys,
                     base_key, bool(getattr(args, "keep_timeseries", False)), description, fmus)
    if fmus is not None:
        for p in points:  # a given native FMU without a variant of a point's values: an error before any work
            try:
                fmus.refs(p.settings)
            except ScenarioError as exc:
                raise SweepError(f"point {', '.join(f'{c} = {x:g}' for c, x in p.values)}: {exc}") from None
    return plan


