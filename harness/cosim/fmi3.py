"""One FMI 3.0 co-simulation FMU instance through FMPy's ``fmpy.fmi3.FMU3Slave``, behind ``FMUInstance``'s interface.

``FMU3Instance`` is a sibling of ``harness.cosim.fmi.FMUInstance`` (it inherits the checked ``call``/``bind``,
the log, ``names`` and ``convert``) so the system, the master, the recorder and ``pipe-cosim run`` drive both
kinds alike, and mixed 2.0/3.0 systems run:

- Names: ``variables`` is the same flat view a 2.0 FMU gives: scalars by name and every element of an array
  variable ``q1`` (shape (n,)) as ``q1[1]`` .. ``q1[n]`` (FMI 2.0's names of the same ports). So connections by
  name join a 2.0 plant's ``q1[k]`` to a 3.0 controller's array ``q1`` element by element, and a 3.0 plant's
  array to a 3.0 controller's array. ``arrays`` lists the array variables; ``variable``, ``get_value`` and
  ``set_values`` also take an array's own name (a list of values).
- Types: ``Variable.type`` is in FMI 2.0 terms (Real, Integer, Enumeration, Boolean, String) so that the
  connection checks and the recorder treat both alike; ``fmi3_type`` is the FMI 3.0 type used for the calls
  (Float64, Int32, Int64 for an enumeration, UInt64, Boolean, String).
- Buffers: ``buffer(names)`` returns a plan (the FMI 3.0 value references of the arrays and scalars the names
  cover, a staging array) and a value array in FMI 2.0 ctypes; a get or set covering whole arrays in order is
  one direct fmi3Get/fmi3Set* call on that array; otherwise the values are gathered or scattered through the
  staging array (a set of some elements of an array reads the array first, then writes it whole).
- Life cycle: ``setup_experiment`` keeps the start and stop time for ``fmi3EnterInitializationMode``;
  ``exit_initialization_mode`` enters Step Mode (no event mode); ``do_step`` is ``fmi3DoStep``.
"""
from __future__ import annotations

import ctypes
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3ValueReference

from harness.cosim.fmi import FMUInstance, Variable, model_description
from harness.errors import FMUCallError, HarnessError

#: FMI 3.0 type -> (FMI 2.0 vocabulary, ctypes element type of the call)
_TYPES = {"Float64": ("Real", ctypes.c_double), "Float32": ("Real", ctypes.c_float),
          "Int32": ("Integer", ctypes.c_int32), "Int64": ("Integer", ctypes.c_int64),
          "UInt64": ("Integer", ctypes.c_uint64), "UInt32": ("Integer", ctypes.c_uint32),
          "Int16": ("Integer", ctypes.c_int16), "UInt16": ("Integer", ctypes.c_uint16),
          "Int8": ("Integer", ctypes.c_int8), "UInt8": ("Integer", ctypes.c_uint8),
          "Enumeration": ("Enumeration", ctypes.c_int64), "Boolean": ("Boolean", ctypes.c_bool),
          "String": ("String", ctypes.c_char_p)}
#: the ctypes element type of a buffer in FMI 2.0 terms (what a 2.0 FMU's buffer of the same type holds)
_BUFFER_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Enumeration": ctypes.c_int,
                 "Boolean": ctypes.c_int}
_PY = {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}


@dataclass(frozen=True)
class Variable3(Variable):
    fmi3_type: str = "Float64"
    array: str | None = None  # the array variable this element belongs to
    index: int = 0  # element index in the array (0-based)
    size: int = 1  # number of elements of the FMI 3.0 variable


def _parse_start(text, ftype: str, size: int):
    if text is None:
        return [None] * size
    parts = str(text).split() if ftype != "String" else [text]
    conv = {"Float64": float, "Float32": float, "Boolean": lambda s: s.lower() in ("true", "1"),
            "String": str}.get(ftype, int)
    values = [conv(p) for p in parts]
    if len(values) == 1 and size > 1:
        values = values * size
    return values


def read_variables3(md):
    """(flat variables by name, arrays by name) of an FMI 3.0 model description."""
    by_vr = {v.valueReference: v for v in md.modelVariables}
    deps: dict[str, tuple | None] = {}
    for u in md.outputs:
        deps[u.variable.name] = None if u.dependencies is None else tuple(d.name for d in u.dependencies)
    flat: dict[str, Variable3] = {}
    arrays: dict[str, Variable3] = {}
    for v in md.modelVariables:
        if v.causality == "independent" or v.type in ("Clock", "Binary"):
            continue
        ftype = "Enumeration" if v.type == "Enumeration" else v.type
        kind = _TYPES[ftype][0]
        shape = []
        for d in v.dimensions:
            shape.append(int(d.start) if d.start is not None else int(by_vr[d.valueReference].start))
        size = 1
        for s in shape:
            size *= s
        items = tuple(i.name for i in v.declaredType.items) if v.type == "Enumeration" and v.declaredType else ()
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None and hasattr(v.declaredType, "unit")
                          else None)
        starts = _parse_start(v.start, ftype, size)
        if v.causality == "output":
            feed = deps.get(v.name)
            if feed is not None:  # the inputs it depends on, as flat names (an array: all its elements)
                names = []
                for d in feed:
                    dv = next((w for w in md.modelVariables if w.name == d), None)
                    n = 1
                    for dim in (dv.dimensions if dv is not None else []):
                        n *= int(dim.start) if dim.start is not None else int(by_vr[dim.valueReference].start)
                    names += [d] if dv is None or not dv.dimensions else [f"{d}[{k}]" for k in range(1, n + 1)]
                feed = tuple(names)
        else:
            feed = ()
        common = dict(type=kind, causality=v.causality, variability=v.variability, value_reference=v.valueReference,
                      unit=unit, items=items, feedthrough=feed, fmi3_type=ftype, size=size)
        if not shape:
            flat[v.name] = Variable3(v.name, start=starts[0], **common)
            continue
        if len(shape) != 1:
            raise HarnessError(f"{v.name}: arrays of {len(shape)} dimensions are not supported (1 only)")
        arrays[v.name] = Variable3(v.name, start=starts, **common)
        for k in range(size):
            name = f"{v.name}[{k + 1}]"
            if name in flat:
                raise HarnessError(f"the element {name} of the array {v.name} has the name of another variable")
            flat[name] = Variable3(name, start=starts[k], array=v.name, index=k, **common)
    return flat, arrays


class _Plan:
    """The FMI 3.0 call behind a buffer of flat names: value references, a staging array, element positions."""

    def __init__(self, inst: "FMU3Instance", names, fmi_type: str):
        self.names = list(names)
        refs: list[Variable3] = []
        offset: dict[str, int] = {}
        positions = []
        total = 0
        for n in self.names:
            v = inst.variable(n)
            key = v.array or v.name
            if key not in offset:
                head = inst.arrays[key] if v.array else v
                offset[key] = total
                refs.append(head)
                total += head.size
            positions.append(offset[key] + (v.index if v.array else 0))
        types = {r.fmi3_type for r in refs}
        if len(types) > 1:
            raise HarnessError(f"FMU '{inst.name}': one buffer of the FMI 3.0 types {', '.join(sorted(types))}")
        self.fmi3_type = types.pop() if types else {"Real": "Float64", "Boolean": "Boolean"}.get(fmi_type, "Int32")
        self.ctype = _TYPES[self.fmi3_type][1]
        self.vrs = (fmi3ValueReference * len(refs))(*[r.value_reference for r in refs])
        self.n_values = total
        self.stage = (self.ctype * max(total, 1))()
        self.positions = positions
        self.whole = positions == list(range(total))  # every element of every variable, in order
        self.get_name = f"fmi3Get{'Int64' if self.fmi3_type == 'Enumeration' else self.fmi3_type}"
        self.set_name = f"fmi3Set{'Int64' if self.fmi3_type == 'Enumeration' else self.fmi3_type}"

    def direct(self, values) -> bool:
        return self.whole and getattr(values, "_type_", None) is self.ctype and len(values) == self.n_values


class _MultiPlan:
    """A buffer whose names are of several FMI 3.0 types (Float32 and Float64 outputs, Int8 .. UInt64): one
    ``_Plan`` per type, and per name the plan and the position in it."""

    def __init__(self, inst: "FMU3Instance", names, fmi_type: str):
        self.names = list(names)
        by_type: dict[str, list[str]] = {}
        for n in self.names:
            by_type.setdefault(inst.variable(n).fmi3_type, []).append(n)
        self.plans = [_Plan(inst, members, fmi_type) for members in by_type.values()]
        where = {n: (k, plan.positions[j]) for k, plan in enumerate(self.plans) for j, n in enumerate(plan.names)}
        self.positions = [where[n] for n in self.names]
        self.whole = False


class FMU3Instance(FMUInstance):
    """An instantiated FMI 3.0 co-simulation FMU with a flat view of its variables (arrays as elements)."""

    _TERMINATE, _FREE = "fmi3Terminate", "fmi3FreeInstance"

    def __init__(self, path: str | Path, name: str, logging: bool = True):
        self.path = Path(path)
        self.name = name
        self.time: float | None = None
        if not self.path.is_file():
            raise HarnessError(f"FMU '{name}': file {self.path} not found")
        try:
            self.md = read_model_description(str(self.path))
        except Exception as exc:
            raise HarnessError(f"FMU '{name}': {self.path} is not a readable FMU ({exc})") from None
        if not self.md.fmiVersion.startswith("3.") or self.md.coSimulation is None:
            raise HarnessError(f"FMU '{name}': {self.path} is not an FMI 3.0 co-simulation FMU "
                               f"(fmiVersion {self.md.fmiVersion})")
        self.model_name = self.md.modelName
        self.variables, self.arrays = read_variables3(self.md)
        self.messages: list[str] = []
        self._raw: dict = {}
        self._plans: dict = {}
        self._start = (0.0, None)
        self._tmp = tempfile.mkdtemp(prefix=f"pipe-cosim-{name}-")
        self.fmu = None
        try:
            unzipdir = extract(str(self.path), unzipdir=self._tmp)
            self.fmu = FMU3Slave(guid=self.md.instantiationToken, unzipDirectory=unzipdir,
                                 modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as exc:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise HarnessError(f"FMU '{name}': cannot load {self.path} ({exc})") from None
        self._flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        self._flag_refs = [ctypes.byref(f) for f in self._flags]
        self._step = None  # bound fmi3DoStep (do_step)
        try:
            self.fmu.instantiate(loggingOn=logging, logMessage=self._log3)
        except Exception:
            pass
        if not self.fmu.component:
            self._release()
            raise FMUCallError(name, "fmi3InstantiateCoSimulation", None, None, self.take_messages())
        self._state = "instantiated"

    def _log3(self, env, status, category, message):
        self._log(env, None, status, category, message)

    # -- variables --------------------------------------------------------------------------------------
    def variable(self, name: str) -> Variable3:
        v = self.variables.get(name) or self.arrays.get(name)
        if v is None:
            raise HarnessError(f"FMU '{self.name}' ({self.model_name}) has no variable {name!r}")
        return v

    def _plan(self, names, fmi_type: str = "Real"):
        key = (tuple(names), fmi_type)
        plan = self._plans.get(key)
        if plan is None:
            flat = [e for n in names for e in self._elements(n)]
            cls = _Plan if len({self.variable(e).fmi3_type for e in flat}) <= 1 else _MultiPlan
            plan = self._plans[key] = cls(self, flat, fmi_type)
        return plan

    def _elements(self, name: str) -> list[str]:
        """A flat name as is; an array's name as its elements' names."""
        if name in self.arrays:
            return [f"{name}[{k}]" for k in range(1, self.arrays[name].size + 1)]
        self.variable(name)
        return [name]

    def set_values(self, values: dict) -> None:
        for name, value in values.items():
            v = self.variable(name)
            if v.type == "String":
                self.call("fmi3SetString", (fmi3ValueReference * 1)(v.value_reference), 1,
                          (ctypes.c_char_p * 1)(str(value).encode("utf-8")), 1)
                continue
            elements = self._elements(name)
            raw = value if name in self.arrays else [value]
            if len(raw) != len(elements):
                raise HarnessError(f"value for {self.name}.{name} is not accepted; accepted: {len(elements)} values")
            plan = self._plan([name], v.type)
            converted = [self.convert(e, x) for e, x in zip(elements, raw)]
            self._write(plan, converted)

    def get_value(self, name: str):
        v = self.variable(name)
        if v.type == "String":
            buf = (ctypes.c_char_p * 1)()
            self.call("fmi3GetString", (fmi3ValueReference * 1)(v.value_reference), 1, buf, 1)
            return buf[0].decode("utf-8")
        plan = self._plan([name], v.type)
        self.call(plan.get_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)
        out = [_PY[v.type](plan.stage[p]) for p in plan.positions]
        return out if name in self.arrays else out[0]

    def _write(self, plan: _Plan, values) -> None:
        if not plan.whole:  # some elements of an array: the others keep their values
            self.call(plan.get_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)
        for p, x in zip(plan.positions, values):
            plan.stage[p] = x
        self.call(plan.set_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)

    def buffer(self, names, fmi_type: str = "Real"):
        """(plan, values): ``values`` a ctypes array in FMI 2.0 terms, one element per name."""
        plan = self._plan(names, fmi_type)
        if plan.whole and plan.ctype is _BUFFER_CTYPE.get(fmi_type):
            return plan, plan.stage  # Float64 arrays and scalars in order: the call writes the buffer itself
        return plan, (_BUFFER_CTYPE.get(fmi_type, ctypes.c_double) * len(plan.names))()

    def get_into(self, plan, values, fmi_type: str = "Real") -> None:
        self.getter(plan, values, fmi_type)()

    def set_from(self, plan, values, fmi_type: str = "Real") -> None:
        self.setter(plan, values, fmi_type)()

    def getter(self, plan, values, fmi_type: str = "Real"):
        if isinstance(plan, _MultiPlan):
            gets = [self.bind(p.get_name, p.vrs, len(p.vrs), p.stage, p.n_values) for p in plan.plans]
            stages, where = [p.stage for p in plan.plans], plan.positions

            def gather_all():
                for get_one in gets:
                    get_one()
                for i, (k, pos) in enumerate(where):
                    values[i] = stages[k][pos]
            return gather_all
        get = self.bind(plan.get_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)
        if values is plan.stage:
            return get
        positions, stage = plan.positions, plan.stage

        def gather():
            get()
            for i, p in enumerate(positions):
                values[i] = stage[p]
        return gather

    def setter(self, plan, values, fmi_type: str = "Real"):
        if isinstance(plan, _MultiPlan):
            parts = []
            for k, p in enumerate(plan.plans):
                mine = [i for i, (j, _) in enumerate(plan.positions) if j == k]
                view = (_BUFFER_CTYPE.get(fmi_type, ctypes.c_double) * len(mine))()
                parts.append((mine, view, self.setter(p, view, fmi_type)))

            def scatter_all():
                for mine, view, put_one in parts:
                    for j, i in enumerate(mine):
                        view[j] = values[i]
                    put_one()
            return scatter_all
        if plan.direct(values):
            return self.bind(plan.set_name, plan.vrs, len(plan.vrs), values, plan.n_values)
        put = self.bind(plan.set_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)
        read = None if plan.whole else self.bind(plan.get_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)
        positions, stage = plan.positions, plan.stage

        def scatter():
            if read is not None:
                read()
            for i, p in enumerate(positions):
                stage[p] = values[i]
            put()
        return scatter

    # -- life cycle -------------------------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self._start = (float(start_time), None if stop_time is None else float(stop_time))

    def enter_initialization_mode(self) -> None:
        start, stop = self._start
        self.call("fmi3EnterInitializationMode", False, 0.0, start, stop is not None, 0.0 if stop is None else stop)
        self._state = "initialization"

    def exit_initialization_mode(self) -> None:
        self.call("fmi3ExitInitializationMode")
        self._state = "stepping"

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        step = self._step
        if step is None:  # fmi3DoStep with the component and the four result pointers bound once
            fast, comp = self._function("fmi3DoStep"), self.fmu.component
            e, term, early, last = self._flag_refs
            step = self._step = lambda t_, h_: fast(comp, t_, h_, True, e, term, early, last)
        try:
            status = step(t, h)
        except Exception as exc:
            status = getattr(exc, "status", None)
            if status is None:
                self._broken("fmi3DoStep", exc)
        if status:
            self._failed("fmi3DoStep", status)
        if self._flags[1].value:  # terminateSimulation
            raise FMUCallError(self.name, "fmi3DoStep (terminateSimulation = true)", t, status,
                               self.take_messages())
        self.time = t + h




def open_fmu(path: str | Path, name: str, logging: bool = True) -> FMUInstance:
    """An instance of a co-simulation FMU of either version: ``FMUInstance`` (FMI 2.0) or ``FMU3Instance`` (FMI
    3.0, the same interface); here rather than in ``harness.cosim.fmi`` so that the two modules form no cycle."""
    path = Path(path)
    version = None
    if path.is_file():
        try:
            version = model_description(path)[0].fmiVersion
        except Exception:
            version = None  # FMUInstance reports the unreadable file
    if version is not None and version.startswith("3."):
        return FMU3Instance(path, name, logging)
    return FMUInstance(path, name, logging)
