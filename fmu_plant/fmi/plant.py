"""The plant FMU ``RotatingPipe``: a thin adapter over ``PipeModel`` and ``NewmarkIntegrator``.

A communication step of length h is integrated in ``ceil(h / max_internal_step)`` equal Newmark
sub-steps with the actuator voltages held (zero-order hold), exactly as the monolithic runner does.
The driven inputs (``Omega_in``, ``Omega_dot_in`` with ``spinup_profile = input``; ``U_in``, ``U_dot_in``
with ``flow_profile = input``; ``F_tip`` always) are given to ``PipeModel.set_inputs`` at the step start:
the rates and F_tip are held, the speeds ramp with them over the step (docs/model.md section 11).
Outputs are the state at the communication point; none depends directly on an input (``hub_torque`` is
the torque at the end of the step, with the inputs held over it). q and qd are
taken after every step; the derived outputs (sensor voltages, tip deflections, hub motion) are computed
from that state when first read, with the same functions, so a master that reads only q and qd does not
pay for them.
"""
from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from fmu_common.ports import Enumeration, Port, PortError, indexed
from fmu_common.slave import MAX_SUBSTEPS, GuardedSlave

from ..errors import PlantError
from ..hub import hub_motion
from ..integrators import NewmarkIntegrator
from ..kernel import binding as _kernel_binding
from ..model import InputSegment, PipeModel
from ..parameters import PARAMETER_SPECS, PlantParameters

#: Parameters that may change between communication steps; the model is rebuilt, the state kept.
TUNABLE = ("U", "v_max", "damping_beta", "max_internal_step")
_DERIVED = frozenset(("sensors", "tips", "hub", "torque"))  # output groups computed when first read
HUB_PARAMETERS = ("omega", "t_spinup", "spinup_profile", "Omega_in", "Omega_dot_in")
#: The driven inputs: (port name, unit, lower bound, description); PipeModel.set_inputs keyword in DRIVEN_KEYS.
DRIVEN = (
    ("Omega_in", "rad/s", None, "Hub angular velocity at the step start, used with spinup_profile = input: over the "
     "step the hub speed ramps with Omega_dot_in, Omega(t) = Omega_in + Omega_dot_in (t - t_n)"),
    ("Omega_dot_in", "rad/s2", None, "Hub angular acceleration, used with spinup_profile = input; held over the "
     "communication step"),
    ("U_in", "m/s", 0.0, "Flow velocity of the fluid relative to the pipe at the step start, used with flow_profile "
     "= input (the parameter U otherwise): over the step U(t) = U_in + U_dot_in (t - t_n), which must stay >= 0"),
    ("U_dot_in", "m/s2", None, "Rate of the flow velocity, used with flow_profile = input; held over the "
     "communication step; it adds the unsteady-flow load M U_dot (L - x) w'' (Paidoussis)"),
    ("F_tip", "N", None, "Lateral force at the free end along +j (in the plane of rotation, the rotating frame's "
     "j, not the deflected normal), a disturbance; held over the communication step; default 0"),
)
DRIVEN_KEYS = ("Omega", "Omega_dot", "U", "U_dot", "F_tip")

ENUMERATIONS = {
    "spinup_profile": Enumeration("SpinupProfile", ("smooth", "ramp", "constant", "input"), (
        "Omega = omega (t/T - sin(2 pi t/T) / (2 pi)) for t < T = t_spinup, omega after (default)",
        "constant angular acceleration omega/T for t < T, omega after",
        "Omega = omega from t = 0",
        "from the inputs Omega_in, Omega_dot_in (a drive FMU): Omega_dot_in held, the speed ramps with it over "
        "each step; omega and t_spinup are not used")),
    "flow_profile": Enumeration("FlowProfile", ("constant", "input"), (
        "U = the parameter U (default)",
        "from the inputs U_in, U_dot_in (a pump FMU): U_dot_in held, U ramps with it over each step; the "
        "parameter U is not used")),
    "end_velocity": Enumeration("EndVelocity", ("absolute", "relative"), (
        "discharge work with the free end's absolute velocity (DESIGN.md section 3, default)",
        "discharge work with the relative velocity, the seed's Eq. 13 as printed")),
}

_kernel_binding.preload_bundled()  # inside an FMU: while its extraction folder exists (see there)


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


def _torque(model: PipeModel, integ: NewmarkIntegrator, t: float, left: bool = True) -> float:
    """hub_torque of the integrator's state at t: after a step its acceleration belongs to the left limit of
    the hub motion at t (the end of the step), at the start to the right limit."""
    hub = model.hub(t, left=left)
    args = (integ.q, integ.qd, integ.qdd, hub.Omega, hub.Omega_dot, hub.U, hub.U_dot, hub.F_tip)
    if integ.backend == "c":  # the kernel's torque terms: the same polynomial, ~20 times faster than numpy's
        return integ.kernel_model.hub_torque(*args)
    return model.hub_torque(*args)


class RotatingPipeSlave(GuardedSlave):
    """Rotating fluid-conveying pipe with piezo layers (Khajehpour & Azadi 2015), FMI 2.0 co-simulation."""

    #: Number of trial functions for each of s and w2; fixed per build (the generated entry module sets it).
    n_modes: ClassVar[int] = 3
    #: Trial functions (fmu_plant.basis, resolved: never ``auto``); fixed per build like n_modes.
    basis: ClassVar[str] = "patch"
    expected_errors = (ValueError, PlantError)  # PlantError: also DivergenceError, reported as fmi2Error
    description = ("Rotating flexible cantilever pipe conveying fluid with a piezoelectric patch "
                   "(Khajehpour & Azadi, LAJSS 12 (2015) 1042-1060)")
    #: Model-specific items of the documentation page's Behaviour list (harness/packaging/description.py).
    behaviour_notes = (
        "System ports: with spinup_profile = input the hub follows Omega_in and Omega_dot_in, with flow_profile = "
        "input the flow follows U_in and U_dot_in; F_tip (N, along the rotating frame's +j at the tip) acts in every "
        "profile. Over a communication step from t_n the rates and F_tip are held and the speeds ramp with them: "
        "Omega(t) = Omega_in + Omega_dot_in (t - t_n), U(t) = U_in + U_dot_in (t - t_n) (a master has no values of "
        "the next point; holding Omega while Omega_dot is nonzero would be inconsistent). A drive whose speed "
        "follows the acceleration it reports feeds the plant without jumps; other jumps restart the integrator "
        "with a consistent acceleration. A time-varying U adds the unsteady-flow load M U_dot (L - x) w'' "
        "(Paidoussis & Issid 1974).",
        "hub_torque (N m) is the torque the hub applies to the pipe, the fluid in it, the layers and the tip mass "
        "(not to the hub's own inertia), positive in the sense of Omega, in every spinup_profile: the rate of "
        "their angular momentum plus the angular momentum the fluid carries out at the tip minus what it brings in "
        "at the root, minus the moment of F_tip. It is the value at the end of the step with the inputs held "
        "over it, so it has no direct feedthrough; a drive model closes the loop through its own state "
        "(J dOmega/dt = tau_motor - hub_torque).",
        "A step over which the flow would reverse (U_in + U_dot_in h < 0) is refused with fmi2Error naming "
        "U_dot_in; the FMU stays usable and the step can be retried with other inputs.",
    )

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
                  ("tips", ["tip_lateral", "tip_axial"]), ("hub", ["theta", "Omega", "Omega_dot"]),
                  ("torque", ["hub_torque"]))
        self._driven = [name for name, *_ in DRIVEN]
        self._va_set = frozenset(self._va)
        self._slot = {name: k for k, name in enumerate(name for _, names in groups for name in names)}
        self._group = [g for g, names in groups for _ in names]
        self._first = {g: self._slot[names[0]] for g, names in groups}
        self._out: list[float] = [math.nan] * len(self._slot)  # filled in place, never rebound
        self._point = None  # (model, integrator, q, t) the derived outputs are computed from
        self._missing = _DERIVED  # derived groups not yet computed for this point
        self._held = None  # (model, input segment, driven values) of the last step: the segment still serves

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
        for name, unit, low, text in DRIVEN:
            port = Port(name, "Real", "input", "continuous", unit=unit, start=0.5 if name == "U_in" else 0.0,
                        low=low, group="Inputs", description=text)
            port.description = f"{text}; accepted: {port.range_text()}"
            ports.append(port)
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
        ports.append(Port("hub_torque", "Real", unit="N.m", group="Outputs", description=(
            "Torque about the spin axis that the hub applies to the pipe and everything it carries (pipe, fluid "
            "inside, layers, tip mass; not the hub's own inertia), positive in the sense of Omega: dH/dt plus the "
            "angular momentum the fluid carries out minus what it brings in, minus the moment of F_tip "
            "(docs/model.md section 11); at the end of the step, with its inputs; in every spinup_profile"),
            **dict(out, initial_dependencies=None)))
        return ports

    @staticmethod
    def _names(prefix, count):
        return indexed(prefix, count)

    # -- values -----------------------------------------------------------------------------------
    def check_value(self, port, value):
        if port.causality == "input" and port.name in self._va_set:  # v_a[k]
            v = float(value)
            vmax = self._values["v_max"]
            if not (math.isfinite(v) and abs(v) <= vmax * (1 + 1e-12)):
                port.reject(v, f"a finite voltage in [-v_max, v_max] = [{-vmax:g}, {vmax:g}] V")
            return v
        return port.check(value)

    fast_inputs = True

    def accept_inputs(self, names, values):
        bound = self._values["v_max"] * (1 + 1e-12)  # as check_value
        va = self._va_set
        return math.isfinite(sum(values)) and all(abs(v) <= bound for n, v in zip(names, values) if n in va)

    def _refused(self, t, h):
        why = super()._refused(t, h)
        if why is None and self._params is not None and self._params.flow_profile == "input":
            v = self._values
            if v["U_in"] + v["U_dot_in"] * h < 0:
                return (f"input 'U_dot_in' = {v['U_dot_in']!r} m/s2 is not accepted with U_in = {v['U_in']!r} m/s "
                        f"over the step h = {h!r} s: the flow would reverse; accepted: U_dot_in >= -U_in / h = "
                        f"{-v['U_in'] / h:g} m/s2")
        return why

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
            return self._rest_torque() if port.name == "hub_torque" else self._rest_outputs()[port.name]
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
        if profile == "input":
            return 0.0, v["Omega_in"], v["Omega_dot_in"]
        return hub_motion(t, v["omega"], v["t_spinup"], profile)

    def _driven_values(self) -> dict:
        v = self._values
        return dict(zip(DRIVEN_KEYS, (v[name] for name in self._driven)))

    def _rest_outputs(self) -> dict:
        """Outputs before the first step: the pipe at rest (q = qd = 0), the hub at the start time."""
        out = dict.fromkeys(self._q_names + self._qd_names + self._vs + ["tip_lateral", "tip_axial"], 0.0)
        out["theta"], out["Omega"], out["Omega_dot"] = self._hub(self._start_time)
        out["hub_torque"] = math.nan
        return out

    def _rest_torque(self) -> float:
        """hub_torque before the first step: the pipe at rest with the consistent acceleration."""
        params = plant_parameters(self._values, [s.name for s in PARAMETER_SPECS])
        model = PipeModel(params, self.n_modes, self.basis)
        model.set_inputs(self._start_time, **self._driven_values())
        return _torque(model, NewmarkIntegrator(model, self._start_time), self._start_time, left=False)

    def _update_outputs(self, t: float, left: bool = False) -> None:
        """The outputs at the communication point t: q and qd now, the derived ones when first read.
        ``left``: the integrator's acceleration belongs to the left limit of the hub motion at t (after a step)."""
        integ = self._integ
        q = integ.q
        self._out[:len(q) + len(integ.qd)] = q.tolist() + integ.qd.tolist()
        self._point = (self._model, integ, q.copy(), t, left)
        self._missing = _DERIVED

    def _fill(self, group: str) -> None:
        m, integ, q, t, left = self._point
        out, k = self._out, self._first[group]
        if group == "sensors":
            v = m.sensor_voltages(q).tolist()
            out[k:k + len(v)] = v
        elif group == "tips":
            out[k], out[k + 1] = m.tip_lateral(q), m.tip_axial(q)
        elif group == "hub":
            hub = m.hub(t)
            out[k], out[k + 1], out[k + 2] = hub.theta, hub.Omega, hub.Omega_dot
        else:
            out[k] = _torque(m, integ, t, left)
        self._missing = self._missing - {group}

    # -- life cycle ---------------------------------------------------------------------------------
    def initialize(self, start_time):
        params = plant_parameters(self._values, [s.name for s in PARAMETER_SPECS])
        self._model = PipeModel(params, self.n_modes, self.basis)
        self._params = params
        self._model.set_inputs(start_time, **self._driven_values())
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
        values = self._values
        v = np.array([values[name] for name in self._va])
        integ, model = self._integ, self._model
        driven = tuple([values[name] for name in self._driven])
        held = self._held
        if held is None or held[0] is not model or held[1] is not model.inputs or held[2] != driven:
            model.set_inputs(t, **dict(zip(DRIVEN_KEYS, driven)))
            seg = model.inputs
            # prescribed hub and flow, no jump: this segment serves every later step with the same driven values
            # (a new one would differ only in t0 and theta0, which only the input profiles read)
            self._held = None if (model._hub_input or model._flow_input or seg.jumped) else (model, seg, driven)
        for _ in range(n_sub):
            integ.step(h_sub, v)
        self._update_outputs(t + h, left=True)

    # -- state ----------------------------------------------------------------------------------------
    def capture(self):
        # the whole integrator state, Newton tangent cache included: a restored run continues bit-identically
        # (get_state: the same dict for the numpy and the compiled backend)
        return {"integrator": self._integ.get_state(), "inputs": self._model.inputs._asdict(),
                "left": self._point[4]}

    def restore(self, core):
        if core is None:
            self._model = self._integ = self._params = self._point = None
            self._missing = _DERIVED
            return
        params = plant_parameters(self._values, [s.name for s in PARAMETER_SPECS])
        if self._model is None or params != self._params:
            self._model, self._params = PipeModel(params, self.n_modes, self.basis), params
        self._model.inputs = InputSegment(**core["inputs"])
        integ = NewmarkIntegrator(self._model)
        integ.set_state(core["integrator"])
        self._integ = integ
        self._update_outputs(self._time, core["left"])
