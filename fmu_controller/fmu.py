"""Controller FMUs: thin pythonfmu adapters over ``fmu_controller.laws``.

All three take the plant's outputs by the plant's names (``q1[k]``, ``q2[k]``, ``q1_dot[k]``,
``q2_dot[k]``) and give ``v_a[1..N]``, so any of them (or any FMU with the same ports) can drive
``RotatingPipe``. ``v_a`` is computed from the inputs at the communication point (direct feedthrough);
``fmi2DoStep(t, h)`` advances the law's internal states to t + h with those inputs held.

The actuator matrix comes from the controller's own nominal plant parameters (same names as the plant's,
so a master can set both consistently, or set them differently to study model error).

The laws of AdaptiveRobustController and PDController are made by ``fmu_controller.kernel.make_law``: evaluated by
the native controllers' C where the library is built (bundled by pipe-cosim build), else by numpy (a warning
says why). With a compiled law the FMU puts its checked inputs straight into the law's block.
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np

from fmu_common.ports import Port, indexed
from fmu_common.slave import GuardedSlave
from fmu_plant.errors import PlantError
from fmu_plant.fmi.plant import parameter_ports, plant_parameters
from fmu_plant.model import PipeModel
from fmu_plant.parameters import SPECS_BY_NAME, PlantParameters

from fmu_common.ports import Enumeration

from .kernel import binding as _law_binding
from .kernel.compiled import CompiledLaw
from .kernel.compiled import make_law as compiled_law
from .laws import AdaptiveRobustLaw, PassiveLaw, PDLaw, default_gains, default_law_gains, nominal_actuator_matrix
from .robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel, nominal_quasi_static

_law_binding.preload_bundled()  # inside an FMU: while its extraction folder exists (fmu_plant/kernel/binding.py)

LAW = Enumeration("ControlLaw", ("feedforward", "seed"), (
    "default: the seed's adaptive-robust feedback on the deviation from the nominal quasi-static state, with "
    "feedforward of the hub motion, integral action, anti-windup, a voltage budget and bounded adaptation "
    "(fmu_controller/robust.py, docs/control.md)",
    "the seed's law exactly as corrected in docs/control.md (Eqs. 20-29; fmu_controller/laws.py)"))
#: The nominal plant parameters the actuator matrix K_pea and the coordinates depend on. In the patch basis the
#: trial functions are the modes of the stepped structure, so the coordinates q that the gains act on depend on
#: its stiffness and mass (EI, rho, r_in, rho_fluid, m_tip, the layers' E, density and piezo_stiffness), not only
#: on the patch geometry: a controller whose nominal structure differs from the plant's reads the plant's q as
#: other shapes (model error; set both from the same values, as the scenarios' "parameters" do).
NOMINAL_PARAMETERS = ("L", "r_out", "r_in", "EI", "rho", "rho_fluid", "m_tip", "piezo_x0", "piezo_length",
                      "piezo_width", "piezo_thickness", "piezo_E", "piezo_rho", "piezo_e31", "piezo_stiffness",
                      "v_max")
#: The default law's quasi-static model needs the whole static plant (not the hub profile, not the damping).
STATIC_PARAMETERS = NOMINAL_PARAMETERS + ("r_hub", "U", "piezo_eps33", "end_velocity")


class ControllerSlave(GuardedSlave):
    """Common part: plant-state inputs, voltage outputs, nominal plant parameters, the law's state."""

    n_modes: ClassVar[int] = 3
    #: The basis of the plant coordinates the gains and the nominal K_pea are for (resolved, never ``auto``);
    #: fixed per build like n_modes. Controllers that carry gains publish both as constants.
    basis: ClassVar[str] = "patch"
    #: False for a controller that does not read the plant's coordinates (it publishes no basis, n_modes)
    reads_coordinates: ClassVar[bool] = True
    expected_errors = (ValueError, PlantError)
    feedthrough: ClassVar[bool] = True
    nominal: ClassVar[tuple[str, ...]] = NOMINAL_PARAMETERS
    nominal_tunable: ClassVar[tuple[str, ...]] = ("v_max",)

    def __init__(self, **kwargs):
        self._law = None
        self._preview = None  # law built from the current values before initialisation (initial unknowns)
        self._v = None  # cached output for the current inputs and law state
        self._in = None  # cached (q, qd) arrays of the current input values
        self._staged_for = None  # the compiled law whose block holds the current input values
        super().__init__(**kwargs)
        n = self.n_modes
        self._q_names = indexed("q1", n) + indexed("q2", n)
        self._qd_names = indexed("q1_dot", n) + indexed("q2_dot", n)
        self._in_names = self._q_names + self._qd_names
        # the inputs a compiled law reads, in its block's order (fmu_controller/kernel/binding.py Layout)
        self._stage_names = self._in_names + [name for name, _, _ in self.hub_inputs()]

    # -- ports ----------------------------------------------------------------------------------------
    def coordinate_ports(self) -> list[Port]:
        """The inputs the law reads besides the hub motion: the plant's generalised coordinates and rates."""
        n = self.n_modes
        ports = []
        for name in indexed("q1", n) + indexed("q2", n) + indexed("q1_dot", n) + indexed("q2_dot", n):
            coord = name.split("[")[0]
            rate = coord.endswith("_dot")
            what = "stretch s" if coord.startswith("q1") else "lateral deflection w2"
            used = "" if self.feedthrough else " (not used by this controller)"
            ports.append(Port(name, "Real", "input", "continuous", unit="m/s" if rate else "m", start=0.0,
                              group="Inputs", description=(
                                  f"{'Rate of the p' if rate else 'P'}lant's generalised coordinate "
                                  f"{name.replace('_dot', '')} of the {what}; connect RotatingPipe.{name}{used}")))
        return ports

    def define_ports(self):
        nc = PipeModel.N_CHANNELS
        ports = []
        # first (declared before the arrays they size in the FMI 3.0 build): a full-state controller with gains
        # says which coordinates they are for
        if self.nominal and self.reads_coordinates:
            ports.append(Port("basis", "String", "local", "constant", initial="exact", start=self.basis,
                              group="Gains", description=(
                                  f"Trial-function basis of the plant coordinates q1, q2 that the gains and the "
                                  f"nominal actuator matrix are for: {self.basis!r}; the plant's constant basis "
                                  "must be the same (the harness checks it before time zero)")))
            ports.append(Port("n_modes", "Integer", "local", "constant", initial="exact", start=self.n_modes,
                              group="Gains", description=(
                                  f"Number n of plant trial functions per field the gains are for: {self.n_modes}; "
                                  "the plant's constant n_modes must be the same")))
        coordinates = self.coordinate_ports()
        ports += coordinates
        inputs = [p.name for p in coordinates]
        for name, unit, text in self.hub_inputs():
            ports.append(Port(name, "Real", "input", "continuous", unit=unit, start=0.0, group="Inputs",
                              description=f"{text}; connect RotatingPipe.{name}"))
            inputs.append(name)
        deps = tuple(inputs) if self.feedthrough else ()
        for k, name in enumerate(indexed("v_a", nc)):
            ports.append(Port(name, "Real", "output", "continuous", initial="calculated", unit="V",
                              dependencies=deps, initial_dependencies=None if self.feedthrough else (),
                              group="Outputs", description=(
                                  f"Actuator voltage of piezo layer {k + 1}; connect RotatingPipe.{name}")))
        if self.nominal:
            ports += parameter_ports([SPECS_BY_NAME[name] for name in self.nominal], PlantParameters(),
                                     tunable=self.nominal_tunable, group="Nominal plant parameters",
                                     overrides={"piezo_length": dict(low=0.0, low_open=True)})
            for p in ports:
                if p.name == "piezo_length":
                    p.description = f"Length of the piezo patch the controller acts through; accepted: {p.range_text()}"
                if p.group == "Nominal plant parameters":
                    p.description = f"Nominal plant: {p.description}"
        ports += self.gain_ports()
        return ports

    def gain_ports(self) -> list[Port]:
        return []

    def hub_inputs(self) -> list[tuple[str, str, str]]:
        """(name, unit, description) of inputs besides the plant coordinates (none by default)."""
        return []

    def _hub(self):
        return ()

    @staticmethod
    def _vector(prefix, values, unit, what, tunable, low_open, units=None):
        ports = []
        for k, value in enumerate(np.asarray(values, dtype=float).tolist(), 1):
            u = units[k - 1] if units else unit
            port = Port(f"{prefix}[{k}]", "Real", "parameter", "tunable" if tunable else "fixed", initial="exact",
                        unit=u, start=value, low=0.0, low_open=low_open, group="Gains", description="")
            port.description = f"{what(k)}; accepted: {port.range_text()}"
            ports.append(port)
        return ports

    def coordinate(self, k: int) -> str:
        n = self.n_modes
        return f"q1[{k}] (stretch)" if k <= n else f"q2[{k - n}] (lateral)"

    # -- the law --------------------------------------------------------------------------------------
    def make_law(self):
        raise NotImplementedError

    def _vec(self, prefix, count):
        return np.array([self._values[f"{prefix}[{k}]"] for k in range(1, count + 1)])

    def _actuator_matrix(self):
        params = plant_parameters(self._values, self.nominal)
        return nominal_actuator_matrix(params, self.n_modes, self.basis), params.v_max

    def _inputs(self):
        x = self._in
        if x is None:
            v = self._values
            x = self._in = (np.array([v[name] for name in self._q_names]),
                            np.array([v[name] for name in self._qd_names]))
        return x

    def _staged(self):
        """The law if it is compiled, with the current inputs in its block (they passed the FMU's checks, so the
        law's own checks are skipped); None for a numpy law or before initialisation (the general path)."""
        law = self._law
        if not isinstance(law, CompiledLaw):
            return None
        if self._staged_for is not law:
            values = self._values
            law.stage([values[name] for name in self._stage_names])
            self._staged_for = law
        return law

    def initialize(self, start_time):
        law = self.make_law()
        law.reset(start_time)
        self._law, self._preview, self._v, self._staged_for = law, None, None, None

    def step(self, t, h):
        law = self._staged()
        if law is not None:
            law.staged_advance(t + h)
        else:
            self._law.advance(t + h, *self._inputs(), *self._hub())
        self._v = None

    fast_inputs = True  # inputs have no range: the default accept_inputs (finite) is check_value's test

    def inputs_changed(self, names, values):
        self._v = None
        if names == self._stage_names and isinstance(self._law, CompiledLaw):  # every input in the block's order
            self._law.stage(values)
            self._staged_for, self._in = self._law, None
            return
        self._staged_for = None
        k = len(self._in_names)
        if names[:k] == self._in_names:  # the coordinates in the plant's output order: the arrays straight away
            m = len(self._q_names)
            self._in = (np.array(values[:m]), np.array(values[m:k]))
        else:
            self._in = None

    def output_reader(self, ports):
        idx = [int(p.name[4:-1]) - 1 for p in ports]  # v_a[k]

        def read():
            v = self._v
            if v is None:
                law = self._staged()
                if law is not None:
                    v = self._v = law.staged_output()
                elif self._law is None:  # before initialisation: the general path
                    return None
                else:
                    v = self._v = self._law.output(*self._inputs(), *self._hub()).tolist()
            return [v[k] for k in idx]
        return read

    def output_value(self, port):
        if self._v is None:
            law = self._law
            if law is None:  # before initialisation: the initial unknowns from the current values
                if self._preview is None:
                    self._preview = self.make_law()
                    self._preview.reset(self._start_time)
                law = self._preview
            self._v = law.output(*self._inputs(), *self._hub())
        return float(self._v[int(port.name[4:-1]) - 1])

    def value_changed(self, port, old):
        self._v = self._in = self._staged_for = None
        if port.causality != "parameter":
            return
        self._preview = None
        if self._mode == "stepping":  # a tunable gain or v_max: a new law that continues the old state
            law = self.make_law()
            law.set_state(self._law.get_state())
            self._law = law

    # -- state ----------------------------------------------------------------------------------------
    def capture(self):
        return {"law": self._law.get_state()}

    def restore(self, core):
        self._v = self._preview = self._in = self._staged_for = None
        if core is None:
            self._law = None
            return
        law = self.make_law()
        law.set_state(core["law"])
        self._law = law


class AdaptiveRobustControllerSlave(ControllerSlave):
    """The default controller: parameter ``law`` = feedforward (default, fmu_controller/robust.py) or seed
    (the seed's Eqs. 20-29 exactly as corrected in docs/control.md, fmu_controller/laws.py)."""

    description = ("Adaptive-robust piezo controller of Khajehpour & Azadi (2015). Default (law = feedforward): the "
                   "seed's adaptive-robust feedback (Eqs. 20-29 corrected) on the deviation from the quasi-static "
                   "state "
                   "of the controller's own nominal model, plus feedforward of the hub motion (inputs Omega, "
                   "Omega_dot), integral action on the tip deflection with anti-windup, a voltage budget that gives "
                   "the damping priority, and adaptation with leakage and projection. law = seed: the seed's law "
                   "exactly (filtered error, adaptation sign, pseudo-inverse, saturation at v_max)")
    nominal = STATIC_PARAMETERS
    nominal_tunable = ("v_max", "U")

    def hub_inputs(self):
        return [("Omega", "rad/s", "Hub angular velocity (read by law = feedforward)"),
                ("Omega_dot", "rad/s2", "Hub angular acceleration (read by law = feedforward)")]

    def _hub(self):
        if self._values.get("law", 1) == 2:
            return ()
        return (self._values["Omega"], self._values["Omega_dot"])

    def gain_ports(self):
        g = default_gains(self.n_modes, self.basis)["adaptive_robust"]
        f = default_law_gains(self.n_modes, "seed", self.basis)
        c = self.coordinate
        ports = [Port("law", "Enumeration", "parameter", "fixed", initial="exact", start=1, enumeration=LAW,
                      group="Gains", description=f"Control law; {LAW.text()}")]
        ports += self._vector("K_D", g["K_D"], "N.s/m", lambda k: (
            f"law = seed: diagonal entry {k} of the gain K_D on the filtered error sigma (seed Eq. 20), coordinate "
            f"{c(k)}"), tunable=True, low_open=True)
        ports += self._vector("Lambda", g["Lambda"], "1/s", lambda k: (
            f"law = seed: diagonal entry {k} of Lambda in sigma = qd + Lambda q (seed Eq. 22 corrected), coordinate "
            f"{c(k)}"), tunable=True, low_open=True)
        ports += self._vector("K_D_dev", f["K_D"], "N.s/m", lambda k: (
            f"law = feedforward: diagonal entry {k} of K_D on sigma = (qd - qd_s) + Lambda_dev (q - q_s), the "
            f"deviation from the quasi-static state, coordinate {c(k)} (default: tuned for the seed's patch layout)"),
            tunable=True, low_open=True)
        ports += self._vector("Lambda_dev", f["Lambda"], "1/s", lambda k: (
            f"law = feedforward: diagonal entry {k} of Lambda_dev in sigma, coordinate {c(k)}"),
            tunable=True, low_open=True)
        ports += self._vector("gamma", g["gamma"], None, lambda k: (
            f"Adaptation rate of the bound estimate mu_hat[{k}] (seed Eq. 28, sign corrected), with |e| counted "
            "in m (the seed's regressor S = [1, |e|, |e|^2] mixes m and m/s)"),
            tunable=True, low_open=False, units=("N/m", "N/m2", "N/m3"))
        ports += self._vector("mu0", g["mu0"], None, lambda k: (
            f"Initial bound estimate mu_hat[{k}](t0) = delta{k - 1} (seed Eq. 29)"),
            tunable=False, low_open=False, units=("N", "N/m", "N/m2"))
        ports += self._vector("mu_max", f["mu_max"], None, lambda k: (
            f"law = feedforward: upper bound of the projection of mu_hat[{k}]"),
            tunable=False, low_open=False, units=("N", "N/m", "N/m2"))
        for name, unit, value, low_open, text in (
                ("epsilon0", "W", g["epsilon0"], True, "Initial boundary-layer width eps(t0) of the robust term "
                                                      "(seed Eq. 25)"),
                ("K_epsilon", "1/s", g["K_epsilon"], False, "Decay rate of eps: eps = epsilon0 exp(-K_epsilon "
                                                           "(t - t0))"),
                ("eps_min", "W", f["eps_min"], False, "law = feedforward: floor of eps (0: none)"),
                ("k_leak", "1/s", f["k_leak"], False, "law = feedforward: leakage rate of mu_hat towards mu0"),
                ("k_I", "1/s", f["k_I"], False, "law = feedforward: integral rate on the tip deflection"),
                ("v_fb_max", "V", f["v_fb_max"], False, "law = feedforward: cap of the feedback (damping) voltage "
                                                         "per channel, at most v_max"),
                ("slew", "V/s", f["slew"], True, "law = feedforward: slew-rate limit of the quasi-static voltage "
                                                  "(a fast ramp to v_max would excite the first bending mode)")):
            port = Port(name, "Real", "parameter", "fixed", initial="exact", unit=unit, start=float(value), low=0.0,
                        low_open=low_open, group="Gains", description="")
            port.description = f"{text}; accepted: {port.range_text()}"
            ports.append(port)
        ports.append(Port("feedforward", "Boolean", "parameter", "fixed", initial="exact", start=True, group="Gains",
                          description="law = feedforward: feedforward of the quasi-static tip deflection on (true) "
                                      "or off (integral action only)"))
        return ports

    def make_law(self):
        v = self._values
        m = 2 * self.n_modes
        if v["law"] == 2:  # the seed's law, exactly
            K, v_max = self._actuator_matrix()
            return compiled_law(AdaptiveRobustLaw, K, v_max, K_D=self._vec("K_D", m), Lambda=self._vec("Lambda", m),
                                gamma=self._vec("gamma", 3), epsilon0=v["epsilon0"], K_epsilon=v["K_epsilon"],
                                mu0=self._vec("mu0", 3))
        params = plant_parameters(v, self.nominal)
        return compiled_law(
            FeedforwardAdaptiveRobustLaw, nominal_quasi_static(params, self.n_modes, self.basis), params.v_max,
            K_D=self._vec("K_D_dev", m), Lambda=self._vec("Lambda_dev", m), gamma=self._vec("gamma", 3),
            epsilon0=v["epsilon0"], K_epsilon=v["K_epsilon"], mu0=self._vec("mu0", 3), k_I=v["k_I"], feedforward=bool(v["feedforward"]),
            v_fb_max=min(v["v_fb_max"], params.v_max), k_leak=v["k_leak"], mu_max=self._vec("mu_max", 3),
            eps_min=v["eps_min"], slew=v["slew"])


class PDControllerSlave(ControllerSlave):
    """PD feedback of the generalised coordinates through the actuator pseudo-inverse, saturated."""

    description = ("PD piezo controller: v_a = sat(pinv(K_pea) (kp q + kd qd)) on the nominal actuator matrix, "
                   "saturated at v_max")

    def gain_ports(self):
        g = default_gains(self.n_modes, self.basis)["pd"]
        c = self.coordinate
        ports = self._vector("kp", g["kp"], "N/m", lambda k: f"Proportional gain on coordinate {c(k)}",
                             tunable=True, low_open=False)
        ports += self._vector("kd", g["kd"], "N.s/m", lambda k: f"Derivative gain on the rate of coordinate {c(k)}",
                              tunable=True, low_open=False)
        return ports

    def make_law(self):
        K, v_max = self._actuator_matrix()
        m = 2 * self.n_modes
        return compiled_law(PDLaw, K, v_max, kp=self._vec("kp", m), kd=self._vec("kd", m))


class PassiveControllerSlave(ControllerSlave):
    """Zero volts on every channel: the uncontrolled case."""

    description = "Passive controller: zero volts on every piezo layer (the uncontrolled twin)"
    feedthrough = False
    nominal = ()

    def make_law(self):
        return PassiveLaw(PipeModel.N_CHANNELS)


class SensorControllerSlave(AdaptiveRobustControllerSlave):
    """The default law on a Kalman estimate from the sensor voltages (fmu_controller/observer.py): inputs v_s[k],
    Omega, Omega_dot only. The filter and the law use the controller's own nominal model (``auto`` basis, n = 3),
    so the controller does not depend on the plant's basis or number of modes."""

    description = ("Sensor-based piezo controller: a Kalman filter on the controller's own nominal model estimates the "
                   "pipe's state from the sensor layers' voltages v_s and the hub motion (Omega, Omega_dot); the "
                   "default law of AdaptiveRobustController (feedforward of the hub motion, integral action, voltage "
                   "budget, the seed's adaptive-robust feedback) acts on the estimate. Assumed sensor noise: standard "
                   "deviation sqrt(sigma_s^2 + (sigma_rel v_s)^2) per channel; assumed model error: constant "
                   "relative errors of the fluid density, the tip mass and the elastic stiffness (priors "
                   "sigma_rho_fluid, sigma_m_tip, sigma_stiffness), estimated as disturbance states. It does not read the plant's "
                   "generalised coordinates and does not depend on the plant's basis")
    nominal = STATIC_PARAMETERS + ("damping_beta",)
    reads_coordinates = False  # its own model's basis (``basis``) is internal: any plant basis and n will do

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._in_names = indexed("v_s", PipeModel.N_CHANNELS)

    def coordinate_ports(self):
        return [Port(name, "Real", "input", "continuous", unit="V", start=0.0, group="Inputs",
                     description=f"Voltage of sensing layer {k}; connect RotatingPipe.{name}")
                for k, name in enumerate(indexed("v_s", PipeModel.N_CHANNELS), 1)]

    def hub_inputs(self):
        return [("Omega", "rad/s", "Hub angular velocity"), ("Omega_dot", "rad/s2", "Hub angular acceleration")]

    def _hub(self):
        return (self._values["Omega"], self._values["Omega_dot"])

    def _inputs(self):
        x = self._in
        if x is None:
            x = self._in = (np.array([self._values[name] for name in self._in_names]),)
        return x

    def inputs_changed(self, names, values):
        self._v = None
        k = len(self._in_names)
        self._in = (np.array(values[:k]),) if names[:k] == self._in_names else None

    def gain_ports(self):
        ports = [p for p in super().gain_ports()
                 if p.name != "law" and not p.name.startswith(("K_D[", "Lambda["))]
        for name, value, low_open, text in (
                ("sigma_s", 1e-3, True, "Assumed sensor noise floor (standard deviation, V)"),
                ("sigma_rel", 0.01, False, "Assumed sensor noise relative to the signal (standard deviation / |v_s|)"),
                ("sigma_f", 1.0, False, "Assumed process noise: standard deviation of an unmodelled generalised force "
                                        "per coordinate (N)"),
                ("sigma_rho_fluid", 0.2, False, "Assumed model error: prior standard deviation of the relative error "
                                                "of the fluid density (disturbance state)"),
                ("sigma_m_tip", 0.5, False, "Assumed model error: prior standard deviation of the relative error of "
                                            "the tip mass (disturbance state)"),
                ("sigma_stiffness", 0.1, False, "Assumed model error: prior standard deviation of the relative error "
                                                "of the elastic stiffness (EI; disturbance state)")):
            port = Port(name, "Real", "parameter", "fixed", initial="exact", unit="V" if name == "sigma_s" else
                        ("N" if name == "sigma_f" else None), start=value, low=0.0, low_open=low_open, group="Gains",
                        description="")
            port.description = f"{text}; accepted: {port.range_text()}"
            ports.append(port)
        return ports

    def make_law(self):
        from .observer import NominalDynamics, SensorBasedLaw

        v = self._values
        m = 2 * self.n_modes
        params = plant_parameters(v, self.nominal)
        model = PipeModel(params, self.n_modes, self.basis)
        law = FeedforwardAdaptiveRobustLaw(
            QuasiStaticModel.from_model(model), params.v_max, K_D=self._vec("K_D_dev", m),
            Lambda=self._vec("Lambda_dev", m), gamma=self._vec("gamma", 3), epsilon0=v["epsilon0"],
            K_epsilon=v["K_epsilon"], mu0=self._vec("mu0", 3), k_I=v["k_I"], feedforward=bool(v["feedforward"]),
            v_fb_max=min(v["v_fb_max"], params.v_max), k_leak=v["k_leak"], mu_max=self._vec("mu_max", 3),
            eps_min=v["eps_min"], slew=v["slew"])
        return SensorBasedLaw(NominalDynamics(model), law, sigma_s=v["sigma_s"], sigma_rel=v["sigma_rel"],
                              sigma_f=v["sigma_f"],
                              sigma_rho_fluid=v["sigma_rho_fluid"], sigma_m_tip=v["sigma_m_tip"],
                              sigma_stiffness=v["sigma_stiffness"])
