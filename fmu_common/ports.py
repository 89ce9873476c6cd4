"""Port (FMI scalar variable) metadata shared by the FMU adapters and the model-description writer.

One ``Port`` per FMI variable: the adapters register and check values with it, ``harness/packaging/build.py``
writes the model description and the documentation page from the same list, so the two cannot drift.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 UnitDefinitions/BaseUnit attributes).
UNITS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "kg": {"kg": 1},
    "kg/m3": {"kg": 1, "m": -3},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "m/s2": {"m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N/m2": {"kg": 1, "m": -1, "s": -2},
    "N/m3": {"kg": 1, "m": -2, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m2": {"kg": 1, "m": 3, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "C/m2": {"A": 1, "s": 1, "m": -2},
    "F/m": {"kg": -1, "m": -3, "s": 4, "A": 2},
}


class PortError(ValueError):
    """A value not accepted by a port; the message names the variable, the value and the range."""


@dataclass(frozen=True)
class Enumeration:
    """An FMI 2.0 enumeration type: item k (1-based) is ``items[k - 1]``."""

    name: str
    items: tuple[str, ...]
    descriptions: tuple[str, ...]

    def text(self) -> str:
        return ", ".join(f"{k} ({item})" for k, item in enumerate(self.items, 1))


@dataclass
class Port:
    """One FMI scalar variable.

    ``type``: Real, Integer, Boolean, String or Enumeration (accessed as Integer, FMI 2.0).
    ``dependencies``: for outputs, the names of the inputs the value depends on directly (ModelStructure
    Outputs) -- an empty tuple means none; ``initial_dependencies``: the knowns an initial unknown
    depends on (ModelStructure InitialUnknowns), None for "all".
    ``low``/``high`` with ``low_open``/``high_open``: accepted range of a Real, checked on every set.
    """

    name: str
    type: str
    causality: str
    variability: str
    description: str
    unit: str | None = None
    start: Any = None
    initial: str | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    enumeration: Enumeration | None = None
    dependencies: tuple[str, ...] | None = None
    initial_dependencies: tuple[str, ...] | None = None
    group: str = ""  # documentation grouping
    value_reference: int = field(default=-1, compare=False)

    # -- accepted values -------------------------------------------------------------------------
    def range_text(self) -> str:
        if self.type == "Enumeration":
            return self.enumeration.text()
        if self.type == "Boolean":
            return "true or false"
        if self.type == "String":
            return "a string"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        lb = "(" if (self.low is None or self.low_open) else "["
        hb = ")" if (self.high is None or self.high_open) else "]"
        unit = f" {self.unit}" if self.unit else ""
        return f"a finite number in {lb}{lo}, {hi}{hb}{unit}"

    def reject(self, value, accepted: str | None = None):
        kind = {"input": "input", "parameter": "parameter"}.get(self.causality, "variable")
        unit = f" {self.unit}" if self.unit and isinstance(value, float) else ""
        raise PortError(f"{kind} {self.name!r} = {value!r}{unit} is not accepted; "
                        f"accepted: {accepted or self.range_text()}")

    def check(self, value):
        """The value converted to the port's Python type, or PortError naming the variable and range."""
        if self.type == "Real":
            x = float(value)
            if not math.isfinite(x):
                self.reject(x)
            if self.low is not None and (x < self.low or (self.low_open and x == self.low)):
                self.reject(x)
            if self.high is not None and (x > self.high or (self.high_open and x == self.high)):
                self.reject(x)
            return x
        if self.type == "Enumeration":
            k = int(value)
            if not 1 <= k <= len(self.enumeration.items):
                self.reject(k)
            return k
        if self.type == "Integer":
            k = int(value)
            if (self.low is not None and k < self.low) or (self.high is not None and k > self.high):
                self.reject(k)
            return k
        if self.type == "Boolean":
            return bool(value)
        return str(value)

    @property
    def fmi_type(self) -> str:
        """The FMI access type (fmi2Get/Set<type>)."""
        return "Integer" if self.type == "Enumeration" else self.type


def indexed(prefix: str, count: int) -> list[str]:
    """Structured names prefix[1] .. prefix[count]."""
    return [f"{prefix}[{k}]" for k in range(1, count + 1)]
