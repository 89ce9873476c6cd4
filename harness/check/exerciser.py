"""The child side of ``pipe-cosim check``: ``Exerciser`` runs the checks on one FMU through
``harness.cosim.fmi.FMUInstance`` and reports one JSON line per event (``python -m harness.check.exerciser --child``):
``start`` when a check begins, ``forbidden`` just before it makes a call that FMI 2.0.4 forbids the importer (so
that the parent grades a crash from there on as the answer to that call), ``result`` with pass, fail, warn or n/a.
One cohesive thing: the checks themselves, one method each (module over 500 lines for that reason).

FMI 3.0 co-simulation FMUs get the same checks with the FMI 3.0 calls (``harness.cosim.fmi3.FMU3Instance``, its
flat view of the arrays): fmi3DoStep, fmi3Reset, fmi3Get/SetFMUState, fmi3(De)serializeFMUState, fmi3GetFloat64
and fmi3SetFloat64 of a wrong value reference or of a whole array with one element changed; FMI 3.0 has no
fmi2SetupExperiment, so ``wrong-setup-after-init`` is fmi3EnterConfigurationMode in Step Mode there (the FMUs'
structural parameters are not tunable: no Reconfiguration Mode). The grading is the same: FMI 3.0 also makes the
importer keep to the state machine (section 3.2 / 4.2) and leaves the FMU's answer to other calls open.
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import sys
from pathlib import Path

from harness.check.catalog import (BY_ID, FORBIDDEN, VARIABLE_PATTERN, CheckFailed, CheckWarning, NotApplicable, Run,
                                   count_text, grade, status_name)
from harness.cosim.fmi import _RAW, FMUInstance, fmi2ValueReference, read_variables
from harness.cosim.fmi3 import FMU3Instance, read_variables3
from harness.errors import FMUCallError, HarnessError

#: FMI 2.0 function -> its FMI 3.0 counterpart (the calls the checks make by name)
FMI3_CALLS = {"fmi2Reset": "fmi3Reset", "fmi2Terminate": "fmi3Terminate", "fmi2GetFMUstate": "fmi3GetFMUState",
              "fmi2SetFMUstate": "fmi3SetFMUState", "fmi2FreeFMUstate": "fmi3FreeFMUState",
              "fmi2SerializedFMUstateSize": "fmi3SerializedFMUStateSize",
              "fmi2SerializeFMUstate": "fmi3SerializeFMUState", "fmi2DeSerializeFMUstate": "fmi3DeserializeFMUState",
              "fmi2ExitInitializationMode": "fmi3ExitInitializationMode", "fmi2GetReal": "fmi3GetFloat64",
              "fmi2SetReal": "fmi3SetFloat64"}


class _WarningsRecorded:
    """Lets fmi2Warning / fmi3Warning through (FMI 2.0.4 section 2.1.3: the computation can continue) and records
    it in ``warnings`` as (function, log messages); every other status above OK still raises."""

    def __init__(self, path, name: str, warnings: list):
        self.warnings = warnings
        super().__init__(path, name)

    def _failed(self, function: str, status: int):
        if status == 1:
            self.warnings.append((function, self.take_messages()))
            return
        super()._failed(function, status)


class CheckedInstance(_WarningsRecorded, FMUInstance):
    """An ``FMUInstance`` (FMI 2.0) whose warnings are recorded, not raised."""


class CheckedInstance3(_WarningsRecorded, FMU3Instance):
    """An ``FMU3Instance`` (FMI 3.0) whose warnings are recorded, not raised."""


class Exerciser:
    """Runs the checks on one FMU in this process."""

    def __init__(self, path: Path, steps: int, step: float | None, rtol: float, settings: dict | None = None):
        from fmpy import read_model_description

        self.path = Path(path)
        self.md = read_model_description(str(self.path))
        self.fmi3 = self.md.fmiVersion.startswith("3.")
        self.variables = read_variables3(self.md)[0] if self.fmi3 else read_variables(self.md)
        cs = self.md.coSimulation
        self.caps = {k: bool(getattr(cs, k, False)) for k in (
            "canGetAndSetFMUstate", "canSerializeFMUstate", "canHandleVariableCommunicationStepSize")}
        de = self.md.defaultExperiment
        self.t0 = float(de.startTime) if de is not None and de.startTime is not None else 0.0
        if step is None:
            if de is not None and de.stepSize is not None and float(de.stepSize) > 0:
                step = float(de.stepSize)
            elif de is not None and de.stopTime is not None and float(de.stopTime) > self.t0:
                step = (float(de.stopTime) - self.t0) / steps
            else:
                step = 1e-3
        self.h = step
        self.n = steps
        self.rtol = rtol
        self.settings = dict(settings or {})  # --set: values instead of start values (inputs held)
        v = self.variables.values()
        self.real_outputs = [x.name for x in v if x.causality == "output" and x.type == "Real"]
        self.other_outputs = [x.name for x in v if x.causality == "output" and x.type in
                              ("Integer", "Enumeration", "Boolean")]
        self.inputs = [x.name for x in v if x.causality == "input" and x.start is not None]
        self.real_inputs = [n for n in self.inputs if self.variables[n].type == "Real"]
        self.parameters = [x.name for x in v if x.causality == "parameter" and x.start is not None
                           and x.variability in ("fixed", "tunable")]
        self.runs: list[Run] = []  # every recorded run (for the finite check)
        self.cache: dict = {}
        self._count = 0
        self.on_forbidden = lambda: None  # called just before a call FMI 2.0.4 forbids the importer
        self.begin("sequence")

    def begin(self, check_id: str) -> None:
        """Start ``check_id``: no forbidden call made yet, no fmi2Warning recorded yet."""
        self.check_id = check_id
        self.forbidden_made = False
        self.warnings: list = []  # (function, messages) of permitted calls that returned fmi2Warning

    def warning_text(self) -> str:
        function, messages = self.warnings[0]
        first = f" ({messages[0]})" if messages else ""
        return (f"{count_text(self.warnings, 'permitted call')} returned fmi2Warning (FMI 2.0.4 section 2.1.3: "
                f"things are not quite right, but the computation can continue), the first {function}{first}")

    # -- instances ------------------------------------------------------------------------------------
    def new(self):
        self._count += 1
        cls = CheckedInstance3 if self.fmi3 else CheckedInstance
        return cls(self.path, f"check{self._count}", self.warnings)

    def fn(self, function: str) -> str:
        """The FMI function of this FMU's version for the FMI 2.0 name."""
        return FMI3_CALLS.get(function, function) if self.fmi3 else function

    def free(self, inst) -> None:
        """fmi2FreeInstance / fmi3FreeInstance explicitly (its status is void), then unload."""
        if inst.fmu is not None and inst.fmu.component:
            (inst.fmu.fmi3FreeInstance if self.fmi3 else inst.fmu.fmi2FreeInstance)(inst.fmu.component)
            inst.fmu.component = None
        inst.close()

    def step_call(self, t: float, h: float, no_rewind: int = 1) -> tuple:
        """(function, arguments) of one step from t by h."""
        if not self.fmi3:
            return "fmi2DoStep", (t, h, no_rewind)
        flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        return "fmi3DoStep", (t, h, bool(no_rewind), *[ctypes.byref(f) for f in flags])

    def start(self, inst, t0: float | None = None, stop: float | None = None) -> None:
        """Setup (with ``stop`` as a defined stopTime, if given), initialization with every parameter and input
        at its start value."""
        inst.setup_experiment(self.t0 if t0 is None else t0, stop)
        inst.enter_initialization_mode()
        names = self.parameters + self.inputs
        inst.set_values({n: self.value(n) for n in names + [n for n in self.settings if n not in names]})
        inst.exit_initialization_mode()

    def value(self, name: str):
        """The value a parameter or input is set to: its --set value, else its start value."""
        return self.settings.get(name, self.variables[name].start)

    def _buffers(self, inst):
        b = {"real": inst.buffer(self.real_outputs) if self.real_outputs else None,
             "in": inst.buffer(self.real_inputs) if self.real_inputs else None}
        others = {}
        for n in self.other_outputs:
            t = self.variables[n].type
            others.setdefault("Boolean" if t == "Boolean" else "Integer", []).append(n)
        b["others"] = [(t, inst.buffer(names, t)) for t, names in sorted(others.items())]
        if b["in"] is not None:
            vrs, vals = b["in"]
            for k, n in enumerate(self.real_inputs):
                vals[k] = float(self.value(n))
        return b

    def record(self, inst, run: Run, t: float, b) -> None:
        run.times.append(t)
        if b["real"] is not None:
            inst.get_into(*b["real"])
            run.reals.append(list(b["real"][1]))
        else:
            run.reals.append([])
        other = []
        for t_name, (vrs, vals) in b["others"]:
            inst.get_into(vrs, vals, t_name)
            other += [int(x) for x in vals]
        run.others.append(other)

    def steps(self, inst, coefficients, run: Run | None = None, rewind: bool = False) -> Run:
        """Step through t0 + c h for consecutive coefficients c (the first is where the FMU is), recording."""
        run = run if run is not None else Run()
        b = self._buffers(inst)
        if not run.times:
            self.record(inst, run, self.t0 + coefficients[0] * self.h, b)
        for c0, c1 in zip(coefficients, coefficients[1:]):
            t, h = self.t0 + c0 * self.h, (c1 - c0) * self.h
            if b["in"] is not None:
                inst.set_from(*b["in"])
            inst.time = t
            function, args = self.step_call(t, h, 0 if rewind else 1)
            inst.call(function, *args)
            inst.time = t + h
            self.record(inst, run, t + h, b)
        if not any(r is run for r in self.runs):
            self.runs.append(run)
        return run

    def uniform(self, first: int = 0, last: int | None = None):
        return list(range(first, (self.n if last is None else last) + 1))

    def reference(self) -> Run:
        """The first run of a fresh instance (from the sequence check, or made here)."""
        if "run1" not in self.cache:
            inst = self.new()
            self.start(inst)
            self.cache["run1"] = self.steps(inst, self.uniform())
            self.free(inst)
        return self.cache["run1"]

    # -- checks ---------------------------------------------------------------------------------------
    def reset(self, inst) -> None:
        inst.call(self.fn("fmi2Reset"))
        inst._state = "instantiated"  # FMUInstance.close terminates only a stepping instance

    def terminate(self, inst) -> None:
        inst.call(self.fn("fmi2Terminate"))
        inst._state = "terminated"

    def check_sequence(self) -> str:
        inst = self.new()
        self.start(inst)
        run1 = self.cache["run1"] = self.steps(inst, self.uniform())
        for key, terminate_first in (("run2", False), ("run3", True)):
            if terminate_first:
                self.terminate(inst)
            self.reset(inst)
            self.start(inst)
            self.cache[key] = self.steps(inst, self.uniform())
        self.terminate(inst)
        self.free(inst)
        return (f"instantiate, setup, initialization, {self.n} steps of {self.h!r} s, reset, again, terminate, "
                f"reset, again, terminate, free: every call fmi2OK{' or fmi2Warning' if self.warnings else ''} "
                f"({count_text(self.parameters, 'parameter')} and "
                f"{count_text(self.inputs, 'input')} set to their start values"
                + (f" or, {len(self.settings)} of them, to the --set values" if self.settings else "")
                + f", {len(run1.reals[0]) + len(run1.others[0])} outputs read at every point)")

    def check_reset(self) -> str:
        if "run3" not in self.cache:
            raise CheckFailed("not checked: the call sequence did not complete (see above)")
        for key, when in (("run2", "from Step Complete"), ("run3", "from Terminated")):
            why = self.cache["run1"].same_as(self.cache[key])
            if why:
                raise CheckFailed(f"after fmi2Reset {when} the run is not the first run again: {why}")
        return "the runs after fmi2Reset from Step Complete and from Terminated repeat the first bit for bit"

    def check_determinism(self) -> str:
        ref = self.reference()
        inst = self.new()
        self.start(inst)
        run = self.steps(inst, self.uniform())
        self.free(inst)
        why = ref.same_as(run)
        if why:
            raise CheckFailed(f"a second fresh instance with the same inputs gives other outputs: {why}")
        return f"two fresh instances: {len(ref.times)} communication points bit-identical"

    def _wrong(self, prepare, call: str, *args, what: str = "") -> str:
        """``prepare(inst)`` on a fresh instance, then ``call(*args)`` (or ``call(*args[0](inst))``), which must
        return fmi2Error; ``what`` prefixes the message (the variable concerned)."""
        try:
            return what + self._rejected(prepare, call, *args)
        except CheckFailed as exc:
            raise CheckFailed(what + str(exc)) from None

    def _rejected(self, prepare, call: str, *args) -> str:
        inst = self.new()
        prepare(inst)
        if len(args) == 1 and callable(args[0]):
            args = args[0](inst)
        before = len(self.warnings)
        self.forbidden_made = True
        self.on_forbidden()
        try:
            status = inst.call(call, *args)
        except FMUCallError as exc:
            status = exc.status
        del self.warnings[before:]  # an fmi2Warning of the wrong call itself is this check's finding
        expected = "expected fmi2Error" if BY_ID[self.check_id].kind != FORBIDDEN else \
            "fmi2Error expected (FMI 2.0.4 forbids the importer this call and does not prescribe the answer)"
        if status == 4:  # after fmi2Fatal no function may be called on any instance: leave it
            raise CheckFailed(f"{call} returned fmi2Fatal; {expected} (a wrong call, not a broken FMU: "
                              "after fmi2Fatal the instance cannot even be reset)")
        if status != 3:
            self.free(inst)
            raise CheckFailed(f"{call} returned {status_name(status)}; {expected}")
        inst.take_messages()
        try:
            self.reset(inst)
            self.start(inst)
            self.steps(inst, [0, 1])
        except FMUCallError as exc:
            raise CheckFailed(f"{call} returned fmi2Error, but fmi2Reset and a normal start failed "
                              f"afterwards: {exc}") from None
        self.free(inst)
        return f"{call} returned fmi2Error; fmi2Reset and a normal start worked afterwards"

    def _setup(self, inst):
        inst.setup_experiment(self.t0)

    def _stepping(self, inst):
        self.start(inst)
        self.steps(inst, [0, 1])

    def _initializing(self, inst):
        inst.setup_experiment(self.t0)
        inst.enter_initialization_mode()

    def _wrong_step(self, prepare, t: float, h: float):
        function, args = self.step_call(t, h)
        return self._wrong(prepare, function, *args)

    def check_wrong_dostep_instantiated(self):
        return self._wrong_step(lambda inst: None, self.t0, self.h)

    def check_wrong_dostep_initialization(self):
        return self._wrong_step(self._initializing, self.t0, self.h)

    def check_wrong_enter_twice(self):
        if self.fmi3:
            return self._wrong(self._initializing, "fmi3EnterInitializationMode", False, 0.0, self.t0, False, 0.0)
        return self._wrong(self._initializing, "fmi2EnterInitializationMode")

    def check_wrong_exit_without_enter(self):
        return self._wrong(self._setup, self.fn("fmi2ExitInitializationMode"))

    def check_wrong_setup_after_init(self):
        if self.fmi3:  # no fmi3SetupExperiment: Configuration Mode is for Instantiated only
            return self._wrong(self.start, "fmi3EnterConfigurationMode")
        return self._wrong(self.start, "fmi2SetupExperiment", 0, 0.0, self.t0, 0, 0.0)

    def _wrong_set(self, name: str, value_of, what: str):
        """fmi2Set* of ``name`` while stepping, to ``value_of(inst)``: must be refused."""
        v = self.variables[name]
        if self.fmi3:
            def arguments3(inst):  # the whole FMI 3.0 variable, this element set to the value
                plan = inst._plan([v.array or name], v.type)
                value = value_of(inst)
                if plan.n_values > 1:
                    inst.call(plan.get_name, plan.vrs, len(plan.vrs), plan.stage, plan.n_values)
                plan.stage[v.index if v.array else 0] = value
                return plan.vrs, len(plan.vrs), plan.stage, plan.n_values
            return self._wrong(self._stepping, inst_plan_setter(v), arguments3, what=what)
        ctype, _, setter = _RAW[v.type]

        def arguments(inst):
            return (fmi2ValueReference * 1)(v.value_reference), 1, (ctype * 1)(value_of(inst))
        return self._wrong(self._stepping, setter, arguments, what=what)

    def check_wrong_fixed_parameter(self):
        fixed = [n for n in self.parameters if self.variables[n].variability == "fixed"
                 and self.variables[n].type != "String"]
        if not fixed:
            raise NotApplicable("no fixed parameter with a start value")
        name = fixed[0]
        return self._wrong_set(name, lambda inst: inst.convert(name, self.variables[name].start),
                               f"{name} set to its start value: ")

    def check_wrong_set_output(self):
        outputs = self.real_outputs + self.other_outputs
        if not outputs:
            raise NotApplicable("no Real, Integer, Enumeration or Boolean output")
        name = outputs[0]
        return self._wrong_set(name, lambda inst: inst.get_value(name),
                               f"{name} set to its current value while stepping: ")

    def check_wrong_dostep_terminated(self):
        def terminated(inst):
            self._stepping(inst)
            self.terminate(inst)
        return self._wrong_step(terminated, self.t0 + self.h, self.h)

    def check_wrong_negative_step(self):
        return self._wrong_step(self.start, self.t0, -self.h)

    def check_wrong_value_reference(self):
        """fmi2GetReal and fmi2SetReal of a value reference no variable has, and fmi2SetReal of a Real constant
        if there is one, each while stepping in a fresh instance: fmi2Error (FMI 2.0.4 section 2.1.2)."""
        used = {v.value_reference for v in self.variables.values()}
        top = max(used, default=-1)
        wrong = top + 1 if top < 2 ** 32 - 1 else next(k for k in range(2 ** 32) if k not in used)
        if self.fmi3:  # the value references of the independent variable and the layer's own count as used
            used |= {v.valueReference for v in self.md.modelVariables}
            top = max(used, default=-1)
            wrong = top + 1
        real = ctypes.c_double
        get, put = self.fn("fmi2GetReal"), self.fn("fmi2SetReal")
        more = (1,) if self.fmi3 else ()  # FMI 3.0: nValues
        calls = [f"{get} and {put} of valueReference {wrong} (no variable has it)"]
        self._wrong(self._stepping, get, lambda inst: ((fmi2ValueReference * 1)(wrong), 1, (real * 1)(), *more),
                    what=f"valueReference {wrong} (no variable has it) read: ")
        self._wrong(self._stepping, put, lambda inst: ((fmi2ValueReference * 1)(wrong), 1, (real * 1)(0.0), *more),
                    what=f"valueReference {wrong} (no variable has it) set: ")
        constants = [x for x in self.variables.values() if x.variability == "constant" and x.type == "Real"
                     and x.start is not None]
        if constants:
            c = constants[0]
            self._wrong_set(c.name, lambda inst: float(c.start), f"the constant {c.name} set to its start value: ")
            calls.append(f"{put} of the constant {c.name}")
        return (f"{', '.join(calls)} while stepping: each returned fmi2Error; fmi2Reset and a normal start worked "
                "afterwards")

    def check_wrong_past_stop_time(self):
        """Setup with stopTime = t0 + 2 h, two steps of h (they end on stopTime), then one more: fmi2Error."""
        stop = self.t0 + 2 * self.h

        def to_the_stop_time(inst):
            self.start(inst, stop=stop)
            self.steps(inst, [0, 1, 2])
        return (f"stopTime = {stop!r} s defined: two steps of {self.h!r} s to it returned fmi2OK, "
                + self._wrong_step(to_the_stop_time, stop, self.h))

    def _needs(self, *flags):
        missing = [f for f in flags if not self.caps[f]]
        if missing:
            raise NotApplicable(f"not declared: {', '.join(missing)}")

    def check_state(self) -> str:
        self._needs("canGetAndSetFMUstate")
        k1 = self.n // 2
        inst, head, state = self._saved_at(k1)
        first = self.steps(inst, self.uniform(k1), self._continuing(head), rewind=True)
        inst.call(self.fn("fmi2SetFMUstate"), state)
        again = Run()
        self.record(inst, again, head.times[-1], self._buffers(inst))  # the outputs at t1 count too
        again = self.steps(inst, self.uniform(k1), again, rewind=True)
        inst.call(self.fn("fmi2FreeFMUstate"), ctypes.byref(state))
        self.free(inst)
        why = first.same_as(again)
        if why:
            raise CheckFailed(f"after fmi2SetFMUstate to t1 = {head.times[-1]!r} s the steps to t2 do not repeat: "
                              f"{why}")
        ref = self.reference()
        why = ref.same_as(Run(head.times + first.times[1:], head.reals + first.reals[1:],
                              head.others + first.others[1:]))
        if why:
            raise CheckFailed(f"the run with fmi2GetFMUstate in it is not the plain run: {why}")
        return (f"state at t1 = {head.times[-1]!r} s, {self.n - k1} steps to t2, restored, the same steps again: "
                "bit-identical")

    def _saved_at(self, k1: int):
        """A fresh instance stepped to t0 + k1 h, its run so far, and its fmi2GetFMUstate there."""
        from fmpy.fmi2 import fmi2FMUstate

        inst = self.new()
        self.start(inst)
        head = self.steps(inst, self.uniform(0, k1))
        state = fmi2FMUstate()
        inst.call(self.fn("fmi2GetFMUstate"), ctypes.byref(state))
        return inst, head, state

    @staticmethod
    def _continuing(head: Run) -> Run:
        """A run that starts with the last point of ``head``."""
        return Run([head.times[-1]], [head.reals[-1]], [head.others[-1]])

    def check_serialize(self) -> str:
        from fmpy.fmi2 import fmi2FMUstate

        self._needs("canGetAndSetFMUstate", "canSerializeFMUstate")
        k1 = self.n // 2
        inst, head, state = self._saved_at(k1)
        size = ctypes.c_size_t()
        inst.call(self.fn("fmi2SerializedFMUstateSize"), state, ctypes.byref(size))
        buf = (ctypes.c_uint8 * size.value)() if self.fmi3 else ctypes.create_string_buffer(size.value)
        inst.call(self.fn("fmi2SerializeFMUstate"), state, buf, size)
        data = bytes(buf) if self.fmi3 else buf.raw
        inst.call(self.fn("fmi2FreeFMUstate"), ctypes.byref(state))
        first = self.steps(inst, self.uniform(k1), self._continuing(head))
        self.free(inst)
        fresh = self.new()
        self.start(fresh)
        buf2 = (ctypes.c_uint8 * len(data)).from_buffer_copy(data) if self.fmi3 else \
            ctypes.create_string_buffer(data, len(data))
        state2 = fmi2FMUstate()
        fresh.call(self.fn("fmi2DeSerializeFMUstate"), buf2, len(data), ctypes.byref(state2))
        fresh.call(self.fn("fmi2SetFMUstate"), state2)
        fresh.call(self.fn("fmi2FreeFMUstate"), ctypes.byref(state2))
        again = Run()
        self.record(fresh, again, head.times[-1], self._buffers(fresh))  # the outputs at t1 count too
        again = self.steps(fresh, self.uniform(k1), again)
        self.free(fresh)
        why = first.same_as(again)
        if why:
            raise CheckFailed(f"the fresh instance's continuation from t1 = {head.times[-1]!r} s is not the "
                              f"original's: {why}")
        return (f"{len(data)} bytes at t1 = {head.times[-1]!r} s into a fresh instance: its {self.n - k1} steps to "
                "t2 are bit-identical to the original's")

    def variable_coefficients(self) -> list:
        cs, c, k = [0.0], 0.0, 0
        while c < self.n:
            c = min(c + VARIABLE_PATTERN[k % len(VARIABLE_PATTERN)], float(self.n))
            cs.append(c)
            k += 1
        return cs

    def check_variable_steps(self) -> str:
        import numpy as np

        self._needs("canHandleVariableCommunicationStepSize")
        cs = self.variable_coefficients()
        twice = list(range(0, self.n + 1, 2)) + ([self.n] if self.n % 2 else [])
        quarter = [k / 4 for k in range(4 * self.n + 1)]
        runs = []
        for coefficients in (cs, twice, quarter):
            inst = self.new()
            self.start(inst)
            runs.append(self.steps(inst, coefficients))
            self.free(inst)
        run = runs[0]
        bad = [t for t, r in zip(run.times, run.reals) if not np.all(np.isfinite(r))]
        if bad:
            raise CheckWarning(f"non-finite outputs with variable steps, first at t = {bad[0]!r} s (not required by "
                               "FMI 2.0.4, as in the finite-outputs check)")
        sizes = np.diff(cs)
        head = f"{len(cs) - 1} steps of {sizes.min():g} h to {sizes.max():g} h to t = {self.t0 + cs[-1] * self.h!r} s"
        if not self.real_outputs:
            return head + ": every call fmi2OK (no Real output to compare)"
        uni = np.array(self.reference().reals, float)
        scale = np.max(np.abs(uni), axis=0)
        scale[scale == 0] = 1.0

        def deviation(coefficients, other: Run):
            worst, where, name = 0.0, None, None
            for c, r in zip(coefficients, other.reals):
                if float(c).is_integer():
                    d = np.abs(np.asarray(r, float) - uni[int(c)]) / scale
                    if d.max() > worst:
                        worst, where, name = float(d.max()), self.t0 + c * self.h, self.real_outputs[int(np.argmax(d))]
            return worst, where, name

        worst, where, name = deviation(cs, run)
        spread = max(deviation(twice, runs[1])[0], deviation(quarter, runs[2])[0])
        limit = spread + self.rtol
        text = (f"{head}: deviation from the uniform run {worst:.2g} of the output's largest magnitude"
                + (f" ({name} at t = {where!r} s)" if name else "")
                + f"; accepted: <= {limit:.2g} (uniform runs at 2 h and h/4 deviate by up to {spread:.2g}, "
                f"+ --rtol {self.rtol:g})")
        if worst > limit:  # the bound is the checker's yardstick; FMI 2.0.4 sets no accuracy
            raise CheckWarning(text + "; the bound is the checker's, not FMI 2.0.4's")
        return text

    def check_finite(self) -> str:
        if not self.runs:
            self.reference()
        if not self.real_outputs:
            raise NotApplicable("the FMU has no Real output")
        points = 0
        for run in self.runs:
            for t, r in zip(run.times, run.reals):
                points += 1
                bad = [n for n, x in zip(self.real_outputs, r) if not math.isfinite(x)]
                if bad:
                    raise CheckFailed(f"{bad[0]} = {r[self.real_outputs.index(bad[0])]!r} at t = {t!r} s"
                                      + (f" (and {len(bad) - 1} more outputs)" if len(bad) > 1 else ""))
        return f"{len(self.real_outputs)} Real outputs finite at {points} communication points of {len(self.runs)} runs"


def inst_plan_setter(v) -> str:
    """The fmi3Set* function of a flat FMI 3.0 variable."""
    return {"Float64": "fmi3SetFloat64", "Enumeration": "fmi3SetInt64"}.get(v.fmi3_type, f"fmi3Set{v.fmi3_type}")


def child_main(argv) -> int:
    """``python -m harness.check.exerciser --child FMU --results FILE ...``: run checks, one JSON line per event."""
    import faulthandler

    faulthandler.enable()  # a crash prints the Python stack on stderr; the signal still ends the process
    p = argparse.ArgumentParser(prog="python -m harness.check.exerciser")
    p.add_argument("--child", required=True)
    p.add_argument("--results", required=True)
    p.add_argument("--only", required=True)
    p.add_argument("--steps", type=int, required=True)
    p.add_argument("--step", type=float, default=None)
    p.add_argument("--rtol", type=float, required=True)
    p.add_argument("--settings", default="{}")
    a = p.parse_args(argv)
    with open(a.results, "a", encoding="utf-8") as out:
        def emit(**event):
            out.write(json.dumps(event) + "\n")
            out.flush()
        ex = Exerciser(Path(a.child), a.steps, a.step, a.rtol, json.loads(a.settings))
        for cid in a.only.split(","):
            emit(id=cid, event="start")
            ex.begin(cid)
            ex.on_forbidden = lambda: emit(id=ex.check_id, event="forbidden")
            try:
                status, detail = "pass", getattr(ex, "check_" + cid.replace("-", "_"))()
                if ex.warnings:
                    status, detail = "warn", f"{detail}; but {ex.warning_text()}"
            except NotApplicable as exc:
                status, detail = "n/a", str(exc)
            except CheckWarning as exc:
                status, detail = "warn", str(exc)
            except CheckFailed as exc:
                status, detail = grade(cid, "finding", ex.forbidden_made), str(exc)
            except HarnessError as exc:
                status, detail = grade(cid, "error", ex.forbidden_made), str(exc)
            except Exception as exc:  # an FMPy/ctypes failure: still a finding about this FMU
                status, detail = grade(cid, "error", ex.forbidden_made), f"{type(exc).__name__}: {exc}"
            if ex.fmi3:  # the texts name the FMI 3.0 functions and statuses (the grading rests on the same rules)
                detail = detail.replace("fmi2", "fmi3").replace("FMUstate", "FMUState") \
                    .replace("FMI 2.0.4 forbids", "FMI 3.0 forbids")
            emit(id=cid, event="result", status=status, detail=detail)
    return 0


if __name__ == "__main__":
    raise SystemExit(child_main(sys.argv[1:]))
