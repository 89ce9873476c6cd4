"""Plant parameters in SI units: the seed's Table 1 plus the documented decisions of docs/model.md.

Every physical parameter carries its unit, a description and its accepted range; the FMU, the CLI and
the docs read them from ``PARAMETER_SPECS`` so that there is exactly one list.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from .errors import ParameterError

SPINUP_PROFILES = ("smooth", "ramp", "constant", "input")
FLOW_PROFILES = ("constant", "input")
END_VELOCITIES = ("absolute", "relative")


@dataclass(frozen=True)
class ParameterSpec:
    """Metadata of one parameter: unit, meaning and the accepted closed/open range."""

    name: str
    unit: str
    description: str
    low: float | None = None  # lower bound
    low_open: bool = False  # True: value must be > low, else >= low
    high: float | None = None
    high_open: bool = False
    choices: tuple[str, ...] | None = None  # for string-valued switches
    kind: str = "real"  # "real", "bool" or "choice"

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        lb = "(" if (self.low is None or self.low_open) else "["
        hb = ")" if (self.high is None or self.high_open) else "]"
        return f"{lb}{lo}, {hi}{hb} {self.unit}".rstrip()

    def check(self, value: Any) -> Any:
        """Return the value converted to its type, or raise ParameterError naming the parameter."""
        if self.choices is not None:
            if value not in self.choices:
                raise ParameterError(self.name, value, self.range_text())
            return value
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            if value in (0, 1):
                return bool(value)
            raise ParameterError(self.name, value, self.range_text())
        if isinstance(value, bool):
            raise ParameterError(self.name, value, self.range_text())
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ParameterError(self.name, value, self.range_text()) from None
        if not math.isfinite(x):
            raise ParameterError(self.name, value, "a finite number in " + self.range_text())
        if self.low is not None and (x < self.low or (self.low_open and x == self.low)):
            raise ParameterError(self.name, value, self.range_text())
        if self.high is not None and (x > self.high or (self.high_open and x == self.high)):
            raise ParameterError(self.name, value, self.range_text())
        return x


def _spec(name, unit, description, low=None, high=None, low_open=False, high_open=False, **kw):
    return ParameterSpec(name, unit, description, low, low_open, high, high_open, **kw)


#: The canonical parameter list (DESIGN.md section 4). Order is the documentation order.
PARAMETER_SPECS: tuple[ParameterSpec, ...] = (
    _spec("L", "m", "Pipe length (seed Table 1)", 0.0, low_open=True),
    _spec("r_out", "m", "Outer radius of the pipe (seed Table 1)", 0.0, low_open=True),
    _spec("r_in", "m", "Inner radius of the pipe, wetted by the fluid (seed Table 1); must be < r_out", 0.0),
    _spec("EI", "N.m2", "Bending stiffness of the bare pipe (seed Table 1); E = EI/I, EA = E*A", 0.0, low_open=True),
    _spec("rho", "kg/m3", "Density of the pipe material (seed Table 1)", 0.0, low_open=True),
    _spec("r_hub", "m", "Hub radius: distance from the rotation axis to the clamped root (seed Table 1)", 0.0),
    _spec("rho_fluid", "kg/m3", "Density of the conveyed fluid (decision: water)", 0.0),
    _spec("U", "m/s", "Flow velocity of the fluid relative to the pipe", 0.0),
    _spec("omega", "rad/s", "Final hub angular velocity reached after the spin-up", None),
    _spec("t_spinup", "s", "Duration of the spin-up from rest to omega", 0.0, low_open=True),
    _spec("spinup_profile", "", "Hub speed profile: smooth (default), ramp (constant acceleration), constant, or "
          "input (Omega and Omega_dot set from outside, PipeModel.set_inputs; the FMU's Omega_in, Omega_dot_in)",
          choices=SPINUP_PROFILES, kind="choice"),
    _spec("flow_profile", "", "Flow velocity: constant (U, default) or input (U and U_dot set from outside, "
          "PipeModel.set_inputs; the FMU's U_in, U_dot_in)", choices=FLOW_PROFILES, kind="choice"),
    _spec("m_tip", "kg", "Tip mass at x = L (decision: 0.1 kg)", 0.0),
    _spec("piezo_x0", "m", "Distance from the root to the start of the piezo patch; patch must end at or before L",
          0.0),
    _spec("piezo_length", "m", "Length of the piezo patch (0 = bare pipe)", 0.0),
    _spec("piezo_width", "m", "Width b_p of each piezo layer", 0.0, low_open=True),
    _spec("piezo_thickness", "m", "Thickness h_p of each piezo layer", 0.0, low_open=True),
    _spec("piezo_E", "Pa", "Young's modulus of the piezo layers (decision: PZT-5A, 1/s11^E)", 0.0, low_open=True),
    _spec("piezo_rho", "kg/m3", "Density of the piezo layers (decision: PZT-5A)", 0.0),
    _spec("piezo_e31", "C/m2", "Effective piezoelectric stress constant e31 = d31*E_p of the layers", None),
    _spec("piezo_eps33", "F/m", "Effective dielectric permittivity of the layers (plane stress)", 0.0,
          low_open=True),
    _spec("v_max", "V", "Voltage limit of a layer; field v_max/h_p must stay within the material rating", 0.0,
          low_open=True),
    _spec("piezo_stiffness", "", "Include the layers' own stiffness (seed Eq. 10); false = Appendix A",
          kind="bool"),
    _spec("end_velocity", "", "End velocity in the discharge work: absolute (default) or relative (seed Eq. 13)",
          choices=END_VELOCITIES, kind="choice"),
    _spec("damping_beta", "s", "Stiffness-proportional (Kelvin-Voigt) structural damping coefficient", 0.0),
)

SPECS_BY_NAME: dict[str, ParameterSpec] = {s.name: s for s in PARAMETER_SPECS}


@dataclass(frozen=True)
class PlantParameters:
    """Physical parameters of the rotating fluid-conveying pipe with piezo layers (SI units).

    Defaults: seed Table 1 for the pipe and hub; the decisions of docs/model.md for what the seed
    leaves open (water, PZT-5A layers 0.5 mm x 20 mm, 0.1 kg tip mass, 200 V, smooth spin-up).
    Construction validates every value; use ``replace`` to derive a modified set.
    """

    L: float = 1.0
    r_out: float = 0.025
    r_in: float = 0.02
    EI: float = 8.9782
    rho: float = 2766.0
    r_hub: float = 0.05
    rho_fluid: float = 1000.0
    U: float = 0.5
    omega: float = 1.0
    t_spinup: float = 8.0
    spinup_profile: str = "smooth"
    flow_profile: str = "constant"
    m_tip: float = 0.1
    piezo_x0: float = 0.4
    piezo_length: float = 0.2
    piezo_width: float = 0.02
    piezo_thickness: float = 0.5e-3
    piezo_E: float = 61.0e9
    piezo_rho: float = 7750.0
    piezo_e31: float = -10.4
    piezo_eps33: float = 1.33e-8
    v_max: float = 200.0
    piezo_stiffness: bool = True
    end_velocity: str = "absolute"
    damping_beta: float = 0.0

    def __post_init__(self):
        for spec in PARAMETER_SPECS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        if not self.r_in < self.r_out:
            raise ParameterError("r_in", self.r_in, f"[0, r_out) = [0, {self.r_out:g}) m")
        end = self.piezo_x0 + self.piezo_length
        if self.piezo_length > 0 and end > self.L * (1 + 1e-12):
            raise ParameterError(
                "piezo_x0", self.piezo_x0,
                f"[0, L - piezo_length] = [0, {self.L - self.piezo_length:g}] m so that the patch "
                f"(ends at {end:g} m) lies on the pipe of length L = {self.L:g} m")
        if self.piezo_length > self.L:
            raise ParameterError("piezo_length", self.piezo_length, f"[0, L] = [0, {self.L:g}] m")

    # -- construction helpers -------------------------------------------------------------------
    def replace(self, **changes) -> "PlantParameters":
        unknown = set(changes) - set(SPECS_BY_NAME)
        if unknown:
            raise ParameterError(sorted(unknown)[0], changes[sorted(unknown)[0]],
                                 "a known parameter name: " + ", ".join(SPECS_BY_NAME))
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> "PlantParameters":
        return cls().replace(**dict(values))

    def as_dict(self) -> dict[str, Any]:
        return {s.name: getattr(self, s.name) for s in PARAMETER_SPECS}

    # -- derived quantities ---------------------------------------------------------------------
    @property
    def area(self) -> float:
        """Cross-section area of the pipe wall A_p (m^2)."""
        return math.pi * (self.r_out**2 - self.r_in**2)

    @property
    def second_moment(self) -> float:
        """Second moment of area I of the pipe wall (m^4)."""
        return math.pi / 4.0 * (self.r_out**4 - self.r_in**4)

    @property
    def youngs_modulus(self) -> float:
        """E = EI / I (seed Table 1 gives EI; docs/model.md)."""
        return self.EI / self.second_moment

    @property
    def EA(self) -> float:
        """Axial stiffness of the bare pipe, E * A (N)."""
        return self.youngs_modulus * self.area

    @property
    def pipe_mass_per_length(self) -> float:
        """m = rho * A (kg/m)."""
        return self.rho * self.area

    @property
    def fluid_mass_per_length(self) -> float:
        """M_f = rho_fluid * pi * r_in^2 (kg/m)."""
        return self.rho_fluid * math.pi * self.r_in**2

    @property
    def has_piezo(self) -> bool:
        return self.piezo_length > 0.0

    @property
    def piezo_mass_per_length(self) -> float:
        """Both layers together: 2 rho_p b_p h_p (kg/m)."""
        return 2.0 * self.piezo_rho * self.piezo_width * self.piezo_thickness

    @property
    def piezo_lever_arm(self) -> float:
        """Distance from the pipe axis to the mid-plane of a layer, r_out + h_p/2 (m)."""
        return self.r_out + 0.5 * self.piezo_thickness

    @property
    def piezo_EA(self) -> float:
        """Axial stiffness added by both layers, 2 E_p b_p h_p (N)."""
        return 2.0 * self.piezo_E * self.piezo_width * self.piezo_thickness

    @property
    def piezo_EI(self) -> float:
        """Bending stiffness added by both layers about the pipe axis (N m^2)."""
        a, b = self.r_out, self.r_out + self.piezo_thickness
        return 2.0 * self.piezo_E * self.piezo_width * (b**3 - a**3) / 3.0

    @property
    def piezo_capacitance(self) -> float:
        """Capacitance of one layer, eps33 b_p L_p / h_p (F) (seed Eq. 18-19 with the 1/h_p restored)."""
        return self.piezo_eps33 * self.piezo_width * self.piezo_length / self.piezo_thickness

    @property
    def mass_ratio(self) -> float:
        """beta = M_f / (m + M_f) of the pipe-conveying-fluid literature."""
        m, M = self.pipe_mass_per_length, self.fluid_mass_per_length
        return M / (m + M)

    @property
    def flow_velocity_nondim(self) -> float:
        """u = U L sqrt(M_f / EI)."""
        return self.U * self.L * math.sqrt(self.fluid_mass_per_length / self.EI)


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse NAME=VALUE from the command line into a (name, typed value) pair, validated."""
    if "=" not in text:
        raise ParameterError(text, None, "an assignment NAME=VALUE")
    name, _, raw = text.partition("=")
    name, raw = name.strip(), raw.strip()
    spec = SPECS_BY_NAME.get(name)
    if spec is None:
        raise ParameterError(name, raw, "a known parameter name: " + ", ".join(SPECS_BY_NAME))
    if spec.kind == "bool":
        low = raw.lower()
        if low in ("1", "true", "yes", "on"):
            return name, True
        if low in ("0", "false", "no", "off"):
            return name, False
        raise ParameterError(name, raw, spec.range_text())
    if spec.kind == "choice":
        return name, spec.check(raw)
    try:
        value = float(raw)
    except ValueError:
        raise ParameterError(name, raw, spec.range_text()) from None
    return name, spec.check(value)
