"""The plant FMU ``RotatingPipe``: a thin adapter over ``PipeModel`` and ``NewmarkIntegrator``.

A communication step of length h is integrated in ``ceil(h / max_internal_step)`` equal Newmark
sub-steps with the actuator voltages held (zero-order hold), exactly as the monolithic runner does.
Outputs are the state at the communication point; none depends directly on an input. q and qd are
taken after every step; the derived outputs (sensor voltages, tip deflections, hub motion) are computed
from that state when first read, with the same functions, so a master that reads only q and qd does not
pay for them.
"""
from __future__ import annotations

import copy
import math
from typing import ClassVar

import numpy as np

from fmu_common.ports import Enumeration, Port, PortError, indexed
from fmu_common.slave import MAX_SUBSTEPS, GuardedSlave

from ..errors import PlantError
from ..hub import hub_motion
from ..integrators import NewmarkIntegrator
from ..model import PipeModel
from ..parameters import PARAMETER_SPECS, PlantParameters

#: Parameters that may change between communication steps; the model is rebuilt, the state kept.
TUNABLE = ("U", "v_max", "damping_beta", "max_internal_step")
_DERIVED = frozenset(("sensors", "tips", "hub"))  # output groups computed when first read
HUB_PARAMETERS = ("omega", "t_spinup", "spinup_profile")

ENUMERATIONS = {
    "spinup_profile": Enumeration("SpinupProfile", ("smooth", "ramp", "constant"), (
        "Omega = omega (t/T - sin(2 pi t/T) / (2 pi)) for t < T = t_spinup, omega after (default)",
        "constant angular acceleration omega/T for t < T, omega after",
        "Omega = omega from t = 0")),
    "end_velocity": Enumeration("EndVelocity", ("absolute", "relative"), (
        "discharge work with the free end's absolute velocity (DESIGN.md section 3, default)",
        "discharge work with the relative velocity, the seed's Eq. 13 as printed")),
}


def parameter_ports(specs, defaults: PlantParameters, tunable=(), group="Plant parameters", overrides=None):
    """Ports for plant parameters (PARAMETER_SPECS entries) with their units, ranges and defaults."""
    overrides = overrides or {}
    ports = []
    for spec in specs:
        default = getattr(defaults, spec.name)
        variability = "tunable" if spec.name in tunable else "fixed"
        common = dict(causality="parameter", variability=variability, initial="exact", group=group)
        if spec.kind == "choice":
            enum = ENUMERATIONS[spec.name]
            assert enum.items == spec.choices, spec.name
            ports.append(Port(spec.name, "Enumeration", description=f"{spec.description}; {enum.text()}",
                              start=enum.items.index(default) + 1, enumeration=enum, **common))
        elif spec.kind == "bool":
            ports.append(Port(spec.name, "Boolean", description=spec.description, start=bool(default), **common))
        else:
            kw = dict(low=spec.low, high=spec.high, low_open=spec.low_open, high_open=spec.high_open)
            kw.update(overrides.get(spec.name, {}))
            port = Port(spec.name, "Real", description=spec.description, unit=spec.unit or None,
                        start=float(default), **kw, **common)
            port.description = f"{spec.description}; accepted: {port.range_text()}"
            ports.append(port)
    return ports


def plant_parameters(values: dict, names) -> PlantParameters:
    """PlantParameters from FMU variable values (enumerations as their item names); validates all."""
    kwargs = {}
    for name in names:
        value = values[name]
        if name in ENUMERATIONS:
            value = ENUMERATIONS[name].items[int(value) - 1]
        kwargs[name] = value
    return PlantParameters().replace(**kwargs)


class RotatingPipeSlave(GuardedSlave):
    """Rotating fluid-conveying pipe with piezo layers (Khajehpour & Azadi 2015), FMI 2.0 co-simulation."""

    #: Number of trial functions for each of s and w2; fixed per build (the generated entry module sets it).
    n_modes: ClassVar[int] = 3
    #: Trial functions (fmu_plant.basis, resolved: never ``auto``); fixed per build like n_modes.
    basis: ClassVar[str] = "patch"
    expected_errors = (ValueError, PlantError)  # PlantError: also DivergenceError, reported as fmi2Error
    description = ("Rotating flexible cantilever pipe conveying fluid with a piezoelectric patch "
                   "(Khajehpour & Azadi, LAJSS 12 (2015) 1042-1060)")

    def __init__(self, **kwargs):
        self._model: PipeModel | None = None
        self._integ: NewmarkIntegrator | None = None
        self._params: PlantParameters | None = None
        super().__init__(**kwargs)
        n = self.n_modes
        self._va = indexed("v_a", PipeModel.N_CHANNELS)
        self._vs = indexed("v_s", PipeModel.N_CHANNELS)
        self._q_names = indexed("q1", n) + indexed("q2", n)
        self._qd_names = indexed("q1_dot", n) + indexed("q2_dot", n)
        # the outputs at the last communication point, one slot each, in groups computed together
        groups = (("state", self._q_names + self._qd_names), ("sensors", self._vs),
                  ("tips", ["tip_lateral", "tip_axial"]), ("hub", ["theta", "Omega", "Omega_dot"]))
        self._slot = {name: k for k, name in enumerate(name for _, names in groups for name in names)}
        self._group = [g for g, names in groups for _ in names]
        self._first = {g: self._slot[names[0]] for g, names in groups}
        self._out: list[float] = [math.nan] * len(self._slot)  # filled in place, never rebound
        self._point = None  # (model, q, t) the derived outputs are computed from
        self._missing = _DERIVED  # derived groups not yet computed for this point

    # -- ports ----------------------------------------------------------------------------------------
    def define_ports(self):
        n, nc = self.n_modes, PipeModel.N_CHANNELS
        out = dict(causality="output", variability="continuous", initial="calculated", dependencies=(),
                   initial_dependencies=())  # the pipe starts at rest whatever the parameters
        ports = parameter_ports(PARAMETER_SPECS, PlantParameters(), tunable=TUNABLE)
        ports.append(Port("max_internal_step", "Real", "parameter", "tunable", initial="exact", unit="s", start=1e-3,
                          low=0.0, low_open=True, group="Numerics",
                          description="Largest Newmark step; a longer communication step is split into equal "
                                      "sub-steps no longer than this; accepted: a finite number in (0, inf) s"))
        ports.append(Port("n_modes", "Integer", "local", "constant", initial="exact", start=n, group="Numerics",
                          description=f"Number n of trial functions for each of s and w2 (seed Eqs. 14, 43); "
                                      f"fixed at build time: this FMU has n = {n}"))
        ports.append(Port("basis", "String", "local", "constant", initial="exact", start=self.basis, group="Numerics",
                          description=f"Trial functions of the generalised coordinates q1, q2 (fmu_plant.basis, "
                                      f"docs/model.md section 7); fixed at build time: this FMU has {self.basis!r}; "
                                      "full-state controllers must have gains for the same basis and n_modes"))
        ports.append(Port("n_channels", "Integer", "local", "constant", initial="exact", start=nc, group="Numerics",
                          description="Number N of voltage channels: one per piezo layer (+j side, -j side)"))
        side = ("+j side, in the plane of rotation", "-j side")
        for k, name in enumerate(self._names("v_a", nc)):
            ports.append(Port(name, "Real", "input", "continuous", unit="V", start=0.0, group="Inputs",
                              description=f"Actuator voltage of piezo layer {k + 1} ({side[k]}), held over the "
                                          "communication step; accepted: a finite voltage in [-v_max, v_max]"))
        for k, name in enumerate(self._names("v_s", nc)):
            ports.append(Port(name, "Real", unit="V", group="Outputs", description=(
                f"Open-circuit sensor voltage of piezo layer {k + 1} ({side[k]}), seed Eq. 15"), **out))
        for coord, what in (("q1", "stretch s"), ("q2", "lateral deflection w2")):
            for k, name in enumerate(self._names(coord, n)):
                ports.append(Port(name, "Real", unit="m", group="Outputs", description=(
                    f"Generalised coordinate {k + 1} of the {what} (seed Eq. 14; trial function {k + 1} of the "
                    f"basis {self.basis!r})"),
                    **out))
        for coord, what in (("q1_dot", "q1"), ("q2_dot", "q2")):
            for k, name in enumerate(self._names(coord, n)):
                ports.append(Port(name, "Real", unit="m/s", group="Outputs",
                                  description=f"Rate of {what}[{k + 1}]", **out))
        ports.append(Port("tip_lateral", "Real", unit="m", group="Outputs",
                          description="Lateral (chordwise) deflection w2 at the free end x = L", **out))
        ports.append(Port("tip_axial", "Real", unit="m", group="Outputs",
                          description="Axial deflection w1 = s - 1/2 int w2'^2 at the free end x = L (seed Eq. 7)",
                          **out))
        hub = dict(out, initial_dependencies=HUB_PARAMETERS)
        ports.append(Port("Omega", "Real", unit="rad/s", group="Outputs",
                          description="Hub angular velocity (prescribed spin-up, see spinup_profile)", **hub))
        ports.append(Port("Omega_dot", "Real", unit="rad/s2", group="Outputs",
                          description="Hub angular acceleration", **hub))
        ports.append(Port("theta", "Real", unit="rad", group="Outputs", description="Hub rotation angle", **hub))
        return ports

    @staticmethod
    def _names(prefix, count):
        return indexed(prefix, count)

    # -- values -----------------------------------------------------------------------------------
    def check_value(self, port, value):
        if port.causality == "input":  # v_a[k]
            v = float(value)
            vmax = self._values["v_max"]
            if not (math.isfinite(v) and abs(v) <= vmax * (1 + 1e-12)):
                port.reject(v, f"a finite voltage in [-v_max, v_max] = [{-vmax:g}, {vmax:g}] V")
            return v
        return port.check(value)

    fast_inputs = True

    def accept_inputs(self, names, values):
        bound = self._values["v_max"] * (1 + 1e-12)  # as check_value
        return math.isfinite(sum(values)) and max(map(abs, values)) <= bound

    def value_changed(self, port, old):
        if port.causality != "parameter" or self._mode != "stepping" or port.name == "max_internal_step":
            return
        params = plant_parameters(self._values, [s.name for s in PARAMETER_SPECS])  # validates the whole set
        self._swap_model(PipeModel(params, self.n_modes, self.basis), params)

    def _swap_model(self, model: PipeModel, params: PlantParameters) -> None:
        """Continue the current motion with a rebuilt model (a tunable parameter changed)."""
        self._integ.continue_on(model)  # keeps t, q, qd, v_a; qdd consistent with the new model
        self._model, self._params = model, params
        self._update_outputs(self._time)

    def output_value(self, port):
        if self._mode in ("instantiated", "initialization"):
            return self._rest_outputs()[port.name]
        k = self._slot[port.name]
        if self._group[k] in self._missing:
            self._fill(self._group[k])
        return self._out[k]

    def output_reader(self, ports):
        idx = [self._slot[p.name] for p in ports]
        groups = sorted({self._group[k] for k in idx} & _DERIVED)
        out = self._out

        def read():
            if self._mode not in ("stepping", "terminated"):
                return None
            for g in groups:
                if g in self._missing:
                    self._fill(g)
            return [out[k] for k in idx]
        return read

    def _hub(self, t):
        v = self._values
        profile = ENUMERATIONS["spinup_profile"].items[int(v["spinup_profile"]) - 1]
        return hub_motion(t, v["omega"], v["t_spinup"], profile)

    def _rest_outputs(self) -> dict:
        """Outputs before the first step: the pipe at rest (q = qd = 0), the hub at the start time."""
        out = dict.fromkeys(self._q_names + self._qd_names + self._vs + ["tip_lateral", "tip_axial"], 0.0)
        out["theta"], out["Omega"], out["Omega_dot"] = self._hub(self._start_time)
        return out

    def _update_outputs(self, t: float) -> None:
        """The outputs at the communication point t: q and qd now, the derived ones when first read."""
        integ = self._integ
        q = integ.q
        self._out[:len(q) + len(integ.qd)] = q.tolist() + integ.qd.tolist()
        self._point = (self._model, q.copy(), t)
        self._missing = _DERIVED

    def _fill(self, group: str) -> None:
        m, q, t = self._point
        out, k = self._out, self._first[group]
        if group == "sensors":
            v = m.sensor_voltages(q).tolist()
            out[k:k + len(v)] = v
        elif group == "tips":
            out[k], out[k + 1] = m.tip_lateral(q), m.tip_axial(q)
        else:
            hub = m.hub(t)
            out[k], out[k + 1], out[k + 2] = hub.theta, hub.Omega, hub.Omega_dot
        self._missing = self._missing - {group}

    # -- life cycle ---------------------------------------------------------------------------------
    def initialize(self, start_time):
        params = plant_parameters(self._values, [s.name for s in PARAMETER_SPECS])
        self._model = PipeModel(params, self.n_modes, self.basis)
        self._params = params
        self._integ = NewmarkIntegrator(self._model, start_time)
        self._update_outputs(start_time)

    def step(self, t, h):
        h_max = self._values["max_internal_step"]
        n_sub = max(1, int(math.ceil(h / h_max - 1e-9)))
        if n_sub > MAX_SUBSTEPS:
            raise PortError(f"communicationStepSize = {h!r} s needs {n_sub} internal steps of at most "
                            f"max_internal_step = {h_max!r} s; accepted: at most {MAX_SUBSTEPS} "
                            "(raise max_internal_step or shorten the step)")
        h_sub = h / n_sub  # equal sub-steps: the Newmark tangent is reused across steps
        v = np.array([self._values[name] for name in self._va])
        integ = self._integ
        for _ in range(n_sub):
            integ.step(h_sub, v)
        self._update_outputs(t + h)

    # -- state ----------------------------------------------------------------------------------------
    def capture(self):
        # the whole integrator, Newton tangent cache included: a restored run continues bit-identically
        return {"integrator": {k: copy.deepcopy(v) for k, v in vars(self._integ).items() if k != "model"}}

    def restore(self, core):
        if core is None:
            self._model = self._integ = self._params = self._point = None
            self._missing = _DERIVED
            return
        params = plant_parameters(self._values, [s.name for s in PARAMETER_SPECS])
        if self._model is None or params != self._params:
            self._model, self._params = PipeModel(params, self.n_modes, self.basis), params
        integ = NewmarkIntegrator(self._model)
        vars(integ).update(copy.deepcopy(core["integrator"]))
        self._integ = integ
        self._update_outputs(self._time)
