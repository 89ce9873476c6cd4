"""Inputs driven from time tables (a scenario's ``inputs``): an FMU input set from a table at every
communication point, instead of from another FMU's output.

A table is piecewise linear in time, ``{"t": [t0, t1, ...], "value": [v0, v1, ...]}``, held at its first value
before t0 and at its last after the last time. With ``"rate": "NAME"`` the table also sets the input NAME to its
slope on the segment that starts at the communication point (0 outside the table): ``Omega_in`` with
``"rate": "Omega_dot_in"`` gives the plant a hub speed and an acceleration that agree, so its ramp over the step
(docs/model.md section 11) follows the table exactly. A table given as a single number is a constant input.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from harness.errors import HarnessError


@dataclass(frozen=True)
class TimeTable:
    times: tuple[float, ...]
    values: tuple[float, ...]
    rate: str | None = None  # the input that receives the slope

    def value(self, t: float) -> float:
        ts, vs = self.times, self.values
        if t <= ts[0]:
            return vs[0]
        if t >= ts[-1]:
            return vs[-1]
        k = bisect.bisect_right(ts, t) - 1
        return vs[k] + (vs[k + 1] - vs[k]) * (t - ts[k]) / (ts[k + 1] - ts[k])

    def slope(self, t: float) -> float:
        """The slope on the segment [t_k, t_(k+1)) that contains t (right-continuous)."""
        ts, vs = self.times, self.values
        if t < ts[0] or t >= ts[-1]:
            return 0.0
        k = bisect.bisect_right(ts, t) - 1
        return (vs[k + 1] - vs[k]) / (ts[k + 1] - ts[k])


def parse_table(spec, where: str) -> TimeTable:
    """A ``TimeTable`` from its JSON form; HarnessError naming ``where`` and what is accepted."""
    accepted = ('a finite number, or {"t": [increasing finite times], "value": [finite numbers, as many], '
                '"rate": "NAME" (optional)}')
    if isinstance(spec, (int, float)) and not isinstance(spec, bool):
        if not math.isfinite(spec):
            raise HarnessError(f"{where} = {spec!r} is not accepted; accepted: {accepted}")
        return TimeTable((0.0,), (float(spec),))
    if not isinstance(spec, dict) or set(spec) - {"t", "value", "rate"} or "t" not in spec or "value" not in spec:
        raise HarnessError(f"{where} = {spec!r} is not accepted; accepted: {accepted}")
    ts, vs, rate = spec["t"], spec["value"], spec.get("rate")
    ok = (isinstance(ts, list) and isinstance(vs, list) and len(ts) == len(vs) >= 1
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in ts + vs)
          and all(b > a for a, b in zip(ts, ts[1:])) and (rate is None or (isinstance(rate, str) and rate)))
    if not ok:
        raise HarnessError(f"{where} = {spec!r} is not accepted; accepted: {accepted}")
    return TimeTable(tuple(map(float, ts)), tuple(map(float, vs)), rate)


class TableInputs:
    """The table-driven inputs of one FMU instance, set together by one fmi2SetReal per communication point."""

    def __init__(self, instance, tables: dict[str, TimeTable]):
        self.instance = instance
        names, self._sources = [], []
        for name, table in tables.items():
            names.append(name)
            self._sources.append((table, False))
            if table.rate is not None:
                names.append(table.rate)
                self._sources.append((table, True))
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise HarnessError(f"FMU '{instance.name}': input {dup[0]!r} is set by two tables (as a value and as "
                               "the rate of another table)")
        for name in names:
            var = instance.variable(name)
            if var.causality != "input" or var.type != "Real":
                raise HarnessError(f"FMU '{instance.name}': {name!r} is not a Real input (causality "
                                   f"{var.causality!r}, type {var.type}); a time table can only drive Real inputs")
        self.names = names
        self._vrs, self._buf = instance.buffer(names, "Real")
        self._set = instance.setter(self._vrs, self._buf, "Real")

    def apply(self, t: float) -> None:
        buf = self._buf
        for k, (table, is_rate) in enumerate(self._sources):
            buf[k] = table.slope(t) if is_rate else table.value(t)
        self._set()
