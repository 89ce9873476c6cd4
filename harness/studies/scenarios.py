"""Scenario data (libcosim's "scenario"): which FMUs, which parameters, how long, from a JSON file.

The shipped file is ``harness/data/scenarios.json``; users may pass their own of the same form::

    {"defaults": {"plant": "RotatingPipe", "step": 0.001, "stop_time": 20.0, ...},
     "scenarios": [{"name": ..., "controller": "AdaptiveRobustController" | "path/to/X.fmu",
                    "parameters": {NAME: value}, "plant_parameters": {...}, "controller_parameters": {...},
                    "twin": "name of the uncontrolled case", "unconnected": {"plant": ["input", ...]},
                    "inputs": {"INSTANCE.NAME" or "NAME": time table}, ...}]}

``inputs`` drives FMU inputs from time tables (``harness.cosim.tables``): a number, or
``{"t": [...], "value": [...], "rate": "NAME"}`` (piecewise linear; ``rate`` also sets NAME to the slope), e.g.
``"plant.Omega_in": {"t": [0, 4, 20], "value": [0, 2, 2], "rate": "Omega_dot_in"}`` with
``spinup_profile = input``. A bare NAME means the plant's input.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

from harness.cosim.master import ALGORITHMS
from harness.cosim.tables import parse_table
from harness.errors import HarnessError, ScenarioError

SHIPPED = "scenarios.json"
#: The plant's driven inputs (issue 13): a system model feeds them from a drive or a pump FMU or from time tables
#: (``inputs``); otherwise they stay at their start values (no forcing, U_in the parameter U's default) and need not
#: be listed under ``unconnected``.
DRIVEN_INPUTS = ("Omega_in", "Omega_dot_in", "U_in", "U_dot_in", "F_tip")
_DEFAULTS = {"plant": "RotatingPipe", "step": 1e-3, "stop_time": 20.0, "output_interval": 0.01, "master": "jacobi",
             "spinup_end": 8.0, "quasi_static_cutoff_hz": 0.4, "settling_band": 0.05}
_KEYS = set(_DEFAULTS) | {"name", "description", "group", "configuration", "controller", "twin", "parameters",
                          "plant_parameters", "controller_parameters", "unconnected", "inputs", "disturbance_time"}


@dataclass(frozen=True)
class Scenario:
    name: str
    controller: str
    plant: str = "RotatingPipe"
    description: str = ""
    group: str = ""
    configuration: str = ""
    twin: str | None = None
    step: float = 1e-3
    stop_time: float = 20.0
    output_interval: float = 0.01
    master: str = "jacobi"
    spinup_end: float = 8.0  # fallback when the plant FMU has no t_spinup parameter
    quasi_static_cutoff_hz: float = 0.4
    settling_band: float = 0.05
    parameters: dict = field(default_factory=dict)
    plant_parameters: dict = field(default_factory=dict)
    controller_parameters: dict = field(default_factory=dict)
    unconnected: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)  # {(instance, input): TimeTable}
    disturbance_time: float | None = None  # s: start of a disturbance (metrics.json gets its decay time)

    def with_(self, **changes) -> "Scenario":
        return replace(self, **changes)

    def settings(self) -> list[tuple[str, object]]:
        """The scenario's parameters as ``--set`` pairs (NAME for all FMUs, INSTANCE.NAME for one)."""
        out = list(self.parameters.items())
        out += [(f"plant.{k}", v) for k, v in self.plant_parameters.items()]
        out += [(f"controller.{k}", v) for k, v in self.controller_parameters.items()]
        return out


def _positive(where, key, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ScenarioError(f"{where}: {key} = {value!r} is not accepted; accepted: a finite number > 0")
    return float(value)


def _input_tables(where: str, spec: dict) -> dict:
    """{"INSTANCE.NAME" or "NAME": table} -> {(instance, NAME): TimeTable}; ScenarioError naming the entry."""
    out = {}
    for key, table in spec.items():
        head, _, rest = key.partition(".")
        target = (head, rest) if rest else ("plant", key)
        if not target[1] or target in out:
            raise ScenarioError(f"{where}: inputs key {key!r} is not accepted; accepted: NAME or INSTANCE.NAME, "
                                "each input once")
        try:
            out[target] = parse_table(table, f"{where}: inputs[{key!r}]")
        except HarnessError as exc:
            raise ScenarioError(str(exc)) from None
    return out


def parse(doc: dict, source: str = "scenarios file") -> dict[str, Scenario]:
    if not isinstance(doc, dict) or not isinstance(doc.get("scenarios"), list):
        raise ScenarioError(f"{source}: expected an object with a list 'scenarios'")
    defaults = dict(_DEFAULTS)
    defaults.update(doc.get("defaults", {}))
    out: dict[str, Scenario] = {}
    for k, entry in enumerate(doc["scenarios"]):
        where = f"{source}, scenario {k + 1}"
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or not entry["name"]:
            raise ScenarioError(f"{where}: every scenario needs a non-empty string 'name'")
        where = f"{source}, scenario {entry['name']!r}"
        unknown = set(entry) - _KEYS
        if unknown:
            raise ScenarioError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}; accepted: "
                                + ", ".join(sorted(_KEYS)))
        if "controller" not in entry:
            raise ScenarioError(f"{where}: 'controller' is missing (an FMU name in dist/ or a path to a .fmu)")
        merged = {**{k2: v for k2, v in defaults.items() if k2 in _DEFAULTS}, **entry}
        for key in ("step", "stop_time", "output_interval", "spinup_end", "quasi_static_cutoff_hz", "settling_band"):
            merged[key] = _positive(where, key, merged[key]) if key != "spinup_end" or merged[key] else 0.0
        if merged["master"] not in ALGORITHMS:
            raise ScenarioError(f"{where}: master = {merged['master']!r}; accepted: {', '.join(ALGORITHMS)}")
        for key in ("parameters", "plant_parameters", "controller_parameters", "unconnected", "inputs"):
            if not isinstance(merged.get(key, {}), dict):
                raise ScenarioError(f"{where}: {key!r} must be an object")
        merged["inputs"] = _input_tables(where, merged.get("inputs", {}))
        td = merged.get("disturbance_time")
        if td is not None and (isinstance(td, bool) or not isinstance(td, (int, float)) or not math.isfinite(td)
                               or not 0 <= td < merged["stop_time"]):
            raise ScenarioError(f"{where}: disturbance_time = {td!r} is not accepted; accepted: a number of seconds "
                                f"from 0 to below stop_time = {merged['stop_time']:g}")
        if entry["name"] in out:
            raise ScenarioError(f"{where}: the name is used twice")
        out[entry["name"]] = Scenario(**merged)
    for s in out.values():
        if s.twin is not None and s.twin not in out:
            raise ScenarioError(f"{source}, scenario {s.name!r}: twin {s.twin!r} is not a scenario of the file")
    return out


def load(path: str | Path | None = None) -> dict[str, Scenario]:
    """The scenarios of ``path`` (default: the shipped harness/data/scenarios.json), in file order."""
    if path is None:
        text = resources.files("harness").joinpath("data", SHIPPED).read_text()
        return parse(json.loads(text), f"harness/data/{SHIPPED}")
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"scenarios file {path} not found") from None
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"scenarios file {path} is not valid JSON ({exc})") from None
    return parse(doc, str(path))


def open_inputs(unconnected: dict, plant, fed) -> dict:
    """``unconnected`` plus the driven inputs the plant instance has (``DRIVEN_INPUTS``) that nothing in ``fed``
    (a set of (instance, input) pairs: connections and tables) feeds."""
    out = {k: list(v) for k, v in unconnected.items()}
    names = set(plant.names("input"))
    extra = [n for n in DRIVEN_INPUTS if n in names and (plant.name, n) not in fed and n not in out.get(plant.name, [])]
    if extra:
        out.setdefault(plant.name, []).extend(extra)
    return out
