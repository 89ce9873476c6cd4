"""``pipe-cosim check FMU...``: load and exercise FMI 2.0 co-simulation FMUs, one pass/fail line per check.

``fmpy.validation`` reads the model description only; this runs the binary. Each FMU is exercised in a
fresh child process (``python -m harness.check.checker --child ...``) through ``harness.cosim.fmi.FMUInstance`` (FMPy's
``FMU2Slave``), so a crash of the FMU (segfault, abort) or a hang ends the child, not the checker: the
parent reports the check that was running as failed with the signal, and starts a new child for the
checks still to do. The checks only use what the model description declares: inputs, outputs and
parameters with their start values, the DefaultExperiment and the capability flags; a check needing a
capability the FMU does not declare is reported as ``n/a (not declared: <flag>)``.

Checks (the ids are the ``--only`` names):

``sequence``   instantiate, setup, initialization (every parameter and input set to its start value or
               its ``--set`` value; inputs held),
               N steps, fmi2Reset, the same again, fmi2Terminate, fmi2Reset, the same again, fmi2Terminate,
               fmi2FreeInstance: every call returns fmi2OK.
``reset``      the runs after fmi2Reset (from Step Complete and from Terminated) repeat the first run
               bit for bit.
``determinism`` a second fresh instance, same inputs: outputs bit-identical at every communication point.
``wrong-*``    calls that the FMI 2.0 co-simulation state machine (FMI 2.0.x section 4.2.4) or a variable's
               causality forbids (fmi2Set* of an output), each in a fresh instance: it must return fmi2Error
               (not fmi2OK, not fmi2Fatal, no crash), and fmi2Reset plus a normal start must work afterwards.
``state``      fmi2GetFMUstate at t1, steps to t2, fmi2SetFMUstate, the same steps again: bit-identical.
``serialize``  the state at t1 serialized, deserialized into a fresh instance, stepped to t2: bit-identical
               to the original instance's continuation.
``variable-steps`` steps of 0.25 h to 2 h reaching the same end time as the uniform run: every call
               fmi2OK, outputs finite, and at the common points as close to the uniform run (relative to each
               output's largest magnitude in it) as uniform runs at 2 h and at h/4 are, plus ``--rtol``.
``finite``     every Real output finite at every communication point of every run above.
``exit``       the child process ended normally after the checks (no crash at unload or at exit).

Exit status: 0 every check passed (or n/a), 1 a check failed, 2 bad arguments (a missing file, not an
FMU, not FMI 2.0 co-simulation, a bad option value, a ``--set`` name no FMU can take).
"""
from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from harness.errors import STATUS_NAMES, FMUCallError, HarnessError

#: (id, label) in the order they run; labels are what the report prints.
CHECKS = (
    ("sequence", "FMI 2.0 call sequence"),
    ("reset", "fmi2Reset restarts the FMU"),
    ("determinism", "determinism (two fresh instances)"),
    ("wrong-dostep-instantiated", "wrong state: fmi2DoStep before initialization"),
    ("wrong-dostep-initialization", "wrong state: fmi2DoStep in Initialization Mode"),
    ("wrong-enter-twice", "wrong state: fmi2EnterInitializationMode twice"),
    ("wrong-exit-without-enter", "wrong state: fmi2ExitInitializationMode without fmi2EnterInitializationMode"),
    ("wrong-setup-after-init", "wrong state: fmi2SetupExperiment after initialization"),
    ("wrong-fixed-parameter", "wrong state: fmi2Set* of a fixed parameter after initialization"),
    ("wrong-set-output", "wrong call: fmi2Set* of an output"),
    ("wrong-dostep-terminated", "wrong state: fmi2DoStep after fmi2Terminate"),
    ("wrong-negative-step", "wrong call: fmi2DoStep with a negative step size"),
    ("state", "fmi2GetFMUstate/fmi2SetFMUstate round trip"),
    ("serialize", "fmi2SerializeFMUstate/fmi2DeSerializeFMUstate into a fresh instance"),
    ("variable-steps", "variable communication steps"),
    ("finite", "finite outputs"),
)
LABELS = dict(CHECKS) | {"exit": "clean process exit"}
CHECK_IDS = tuple(c for c, _ in CHECKS)
#: Relative steps of the variable-step run (multiples of h, sum 6 per cycle, every partial sum exact in binary).
VARIABLE_PATTERN = (0.5, 1.5, 0.25, 0.75, 2.0, 1.0)
DEFAULT_STEPS = 20
DEFAULT_RTOL = 1e-6
DEFAULT_TIMEOUT = 300.0


class CheckFailed(Exception):
    """A check's finding (the message says what was expected and what happened)."""


class NotApplicable(Exception):
    """The check does not apply to this FMU (the message says why)."""


# ---------------------------------------------------------------------------------------------------
# the child: exercise one FMU
@dataclass
class Run:
    """Recorded outputs of one run: times and, per communication point, the Real and the other values."""
    times: list = field(default_factory=list)
    reals: list = field(default_factory=list)
    others: list = field(default_factory=list)

    def same_as(self, other: "Run", first: int = 0) -> str | None:
        """None if bit-identical from point ``first`` on, else where they first differ."""
        import numpy as np

        a, b = self.reals[first:], other.reals[first:]
        if len(a) != len(b):
            return f"{len(a)} against {len(b)} communication points"
        for k, (x, y, u, v) in enumerate(zip(a, b, self.others[first:], other.others[first:])):
            x, y = np.asarray(x, float), np.asarray(y, float)
            if x.tobytes() != y.tobytes() or u != v:
                return f"differ at t = {self.times[first + k]!r} s (max |difference| {_maxdiff(x, y):.3g})"
        return None


def _maxdiff(x, y) -> float:
    import numpy as np

    d = np.abs(np.asarray(x, float) - np.asarray(y, float))
    return float(np.nanmax(d)) if d.size and not np.all(np.isnan(d)) else 0.0


def _count(items, noun: str) -> str:
    return f"{len(items)} {noun}" + ("" if len(items) == 1 else "s")


def _status_name(status) -> str:
    return f"fmi2{STATUS_NAMES[status]}" if isinstance(status, int) and 0 <= status < len(STATUS_NAMES) else \
        f"status {status}"


class Exerciser:
    """Runs the checks on one FMU in this process."""

    def __init__(self, path: Path, steps: int, step: float | None, rtol: float, settings: dict | None = None):
        from fmpy import read_model_description

        from harness.cosim.fmi import read_variables

        self.path = Path(path)
        self.md = read_model_description(str(self.path))
        self.variables = read_variables(self.md)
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

    # -- instances ------------------------------------------------------------------------------------
    def new(self):
        from harness.cosim.fmi import FMUInstance

        self._count += 1
        return FMUInstance(self.path, f"check{self._count}")

    @staticmethod
    def free(inst) -> None:
        """fmi2FreeInstance explicitly (its status is void), then unload."""
        if inst.fmu is not None and inst.fmu.component:
            inst.fmu.fmi2FreeInstance(inst.fmu.component)
            inst.fmu.component = None
        inst.close()

    def start(self, inst, t0: float | None = None) -> None:
        """Setup, initialization with every parameter and input at its start value."""
        inst.setup_experiment(self.t0 if t0 is None else t0)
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
            inst.call("fmi2DoStep", t, h, 0 if rewind else 1)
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
    @staticmethod
    def reset(inst) -> None:
        inst.call("fmi2Reset")
        inst._state = "instantiated"  # FMUInstance.close terminates only a stepping instance

    @staticmethod
    def terminate(inst) -> None:
        inst.call("fmi2Terminate")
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
                f"reset, again, terminate, free: every call fmi2OK ({_count(self.parameters, 'parameter')} and "
                f"{_count(self.inputs, 'input')} set to their start values"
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
        try:
            inst.call(call, *args)
            status = 0
        except FMUCallError as exc:
            status = exc.status
        if status == 4:  # after fmi2Fatal no function may be called on any instance: leave it
            raise CheckFailed(f"{call} returned fmi2Fatal; expected fmi2Error (a wrong call, not a broken FMU: "
                              "after fmi2Fatal the instance cannot even be reset)")
        if status != 3:
            self.free(inst)
            raise CheckFailed(f"{call} returned {_status_name(status)}; expected fmi2Error")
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

    def _initializing(self, inst):
        inst.setup_experiment(self.t0)
        inst.enter_initialization_mode()

    def check_wrong_dostep_instantiated(self):
        return self._wrong(lambda inst: None, "fmi2DoStep", self.t0, self.h, 1)

    def check_wrong_dostep_initialization(self):
        return self._wrong(self._initializing, "fmi2DoStep", self.t0, self.h, 1)

    def check_wrong_enter_twice(self):
        return self._wrong(self._initializing, "fmi2EnterInitializationMode")

    def check_wrong_exit_without_enter(self):
        return self._wrong(self._setup, "fmi2ExitInitializationMode")

    def check_wrong_setup_after_init(self):
        return self._wrong(self.start, "fmi2SetupExperiment", 0, 0.0, self.t0, 0, 0.0)

    def _wrong_set(self, name: str, value_of, what: str):
        """fmi2Set* of ``name`` while stepping, to ``value_of(inst)``: must be refused."""
        v = self.variables[name]
        from harness.cosim.fmi import _RAW, fmi2ValueReference

        ctype, _, setter = _RAW[v.type]

        def stepping(inst):
            self.start(inst)
            self.steps(inst, [0, 1])

        def arguments(inst):
            return (fmi2ValueReference * 1)(v.value_reference), 1, (ctype * 1)(value_of(inst))
        return self._wrong(stepping, setter, arguments, what=what)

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
            self.start(inst)
            self.steps(inst, [0, 1])
            self.terminate(inst)
        return self._wrong(terminated, "fmi2DoStep", self.t0 + self.h, self.h, 1)

    def check_wrong_negative_step(self):
        return self._wrong(self.start, "fmi2DoStep", self.t0, -self.h, 1)

    def _needs(self, *flags):
        missing = [f for f in flags if not self.caps[f]]
        if missing:
            raise NotApplicable(f"not declared: {', '.join(missing)}")

    def check_state(self) -> str:
        self._needs("canGetAndSetFMUstate")
        k1 = self.n // 2
        inst, head, state = self._saved_at(k1)
        first = self.steps(inst, self.uniform(k1), self._continuing(head), rewind=True)
        inst.call("fmi2SetFMUstate", state)
        again = Run()
        self.record(inst, again, head.times[-1], self._buffers(inst))  # the outputs at t1 count too
        again = self.steps(inst, self.uniform(k1), again, rewind=True)
        inst.call("fmi2FreeFMUstate", ctypes.byref(state))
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
        inst.call("fmi2GetFMUstate", ctypes.byref(state))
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
        inst.call("fmi2SerializedFMUstateSize", state, ctypes.byref(size))
        buf = ctypes.create_string_buffer(size.value)
        inst.call("fmi2SerializeFMUstate", state, buf, size)
        data = buf.raw
        inst.call("fmi2FreeFMUstate", ctypes.byref(state))
        first = self.steps(inst, self.uniform(k1), self._continuing(head))
        self.free(inst)
        fresh = self.new()
        self.start(fresh)
        buf2 = ctypes.create_string_buffer(data, len(data))
        state2 = fmi2FMUstate()
        fresh.call("fmi2DeSerializeFMUstate", buf2, len(data), ctypes.byref(state2))
        fresh.call("fmi2SetFMUstate", state2)
        fresh.call("fmi2FreeFMUstate", ctypes.byref(state2))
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
            raise CheckFailed(f"non-finite outputs with variable steps, first at t = {bad[0]!r} s")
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
        if worst > limit:
            raise CheckFailed(text)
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


def child_main(argv) -> int:
    """``python -m harness.check.checker --child FMU --results FILE ...``: run checks, one JSON line per event."""
    import faulthandler

    faulthandler.enable()  # a crash prints the Python stack on stderr; the signal still ends the process
    p = argparse.ArgumentParser(prog="python -m harness.check.checker")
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
            try:
                detail = getattr(ex, "check_" + cid.replace("-", "_"))()
                emit(id=cid, event="result", status="pass", detail=detail)
            except NotApplicable as exc:
                emit(id=cid, event="result", status="n/a", detail=str(exc))
            except CheckFailed as exc:
                emit(id=cid, event="result", status="fail", detail=str(exc))
            except HarnessError as exc:
                emit(id=cid, event="result", status="fail", detail=str(exc))
            except Exception as exc:  # an FMPy/ctypes failure: still a failed check of this FMU
                emit(id=cid, event="result", status="fail", detail=f"{type(exc).__name__}: {exc}")
    return 0


# ---------------------------------------------------------------------------------------------------
# the parent
@dataclass
class Result:
    id: str
    status: str  # pass, fail, n/a
    detail: str


def _signal_text(returncode: int) -> str:
    if returncode < 0:
        try:
            sig = signal.Signals(-returncode)
            return f"signal {sig.name} ({signal.strsignal(sig) or sig.name})"
        except ValueError:
            return f"signal {-returncode}"
    return f"exit status {returncode}"


def _tail(path: Path, lines: int = 6) -> str:
    """What the dead child printed last; for a crash, faulthandler's message and the innermost frames."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    fatal = [k for k, line in enumerate(text) if line.startswith("Fatal Python error")]
    if fatal:
        k = fatal[-1]
        frames = [line.strip() for line in text[k + 1:] if line.strip().startswith("File ")]
        return "\n".join([text[k], "most recent call first:"] + frames[:lines - 2])
    return "\n".join(text[-lines:])


def run_checks(path: Path, steps: int = DEFAULT_STEPS, step: float | None = None, rtol: float = DEFAULT_RTOL,
               timeout: float = DEFAULT_TIMEOUT, only=CHECK_IDS, settings: dict | None = None) -> list[Result]:
    """Every check on one FMU, in child processes; a child that dies costs the check it was running."""
    root = str(Path(__file__).resolve().parents[2])  # the directory holding the harness package
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    done: dict[str, Result] = {}
    todo = list(only)
    exit_result = Result("exit", "pass", "the child process ended normally after its checks")
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-check-") as tmp:
        attempt = 0
        while todo:
            attempt += 1
            results = Path(tmp) / f"results{attempt}.jsonl"
            stderr = Path(tmp) / f"stderr{attempt}.txt"
            cmd = [sys.executable, "-m", "harness.check.checker", "--child", str(Path(path).resolve()),
                   "--results", str(results),
                   "--only", ",".join(todo), "--steps", str(steps), "--rtol", repr(rtol)]
            if step is not None:
                cmd += ["--step", repr(step)]
            if settings:
                cmd += ["--settings", json.dumps(settings)]
            with open(stderr, "wb") as err:
                proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=env,
                                        cwd=tmp)
                try:
                    returncode = proc.wait(timeout=timeout)
                    timed_out = False
                except subprocess.TimeoutExpired:
                    proc.kill()
                    returncode = proc.wait()
                    timed_out = True
            running = None
            if results.is_file():
                for line in results.read_text(encoding="utf-8").splitlines():
                    try:
                        event = json.loads(line)
                    except ValueError:  # the child died while writing this line
                        continue
                    if event["event"] == "start":
                        running = event["id"]
                    else:
                        done[event["id"]] = Result(event["id"], event["status"], event["detail"])
                        running = None
            todo = [c for c in todo if c not in done]
            if returncode == 0 and not timed_out and not todo:
                break
            if returncode == 0 and not timed_out and todo:
                running = running or todo[0]
            tail = _tail(stderr)
            if timed_out:
                why = f"no answer within {timeout:g} s (--timeout); the FMU process was killed"
            else:
                why = f"the FMU process died with {_signal_text(returncode)}"
            if running is None:
                if todo:  # died before starting a check (loading the model description, importing)
                    running = todo[0]
                else:  # every check reported; the process died at unload or exit
                    exit_result = Result("exit", "fail", f"{why} after the checks (at unload or exit)"
                                         + (f"\n{tail}" if tail else ""))
                    break
            done[running] = Result(running, "fail", f"{why} during this check" + (f"\n{tail}" if tail else ""))
            todo = [c for c in todo if c not in done]
    return [done[c] for c in only] + [exit_result]


def _fmu_problem(path: Path) -> str | None:
    """Why ``path`` cannot be checked (bad argument), or None."""
    import zipfile

    if not path.is_file():
        return f"{path}: file not found"
    if not zipfile.is_zipfile(path):
        return f"{path}: not an FMU (not a ZIP archive); accepted: an FMI 2.0 co-simulation .fmu"
    from fmpy import read_model_description

    try:
        md = read_model_description(str(path))
    except Exception as exc:
        return f"{path}: not an FMU (no readable modelDescription.xml: {exc})"
    if md.fmiVersion != "2.0":
        return f"{path}: FMI version {md.fmiVersion}; accepted: FMI 2.0 co-simulation FMUs"
    if md.coSimulation is None:
        return f"{path}: not a co-simulation FMU (model exchange only); accepted: FMI 2.0 co-simulation FMUs"
    return None


def _settings(texts, paths) -> tuple[dict, list[str]]:
    """--set NAME=VALUE per FMU ({path: {name: value}}), and the problems (unknown names, bad values)."""
    from fmpy import read_model_description

    from harness.cosim.fmi import FMUInstance, read_variables

    per_fmu = {path: {} for path in paths}
    problems = []
    variables = {path: read_variables(read_model_description(str(path))) for path in paths}
    for text in texts:
        name, sep, value = (x.strip() for x in text.partition("="))
        if not sep or not name or not value:
            problems.append(f"--set {text!r} is not accepted; accepted: NAME=VALUE")
            continue
        having = [path for path in paths if name in variables[path]
                  and variables[path][name].causality in ("input", "parameter")
                  and variables[path][name].variability != "constant"]
        if not having:
            problems.append(f"--set {name}: no FMU given has an input or a parameter {name!r}; accepted: the name "
                            "of an input or a fixed or tunable parameter of at least one FMU")
        for path in having:
            converter = FMUInstance.__new__(FMUInstance)  # convert() reads only the variables and the name
            converter.variables, converter.name = variables[path], path.name
            try:
                per_fmu[path][name] = converter.convert(name, value)
            except HarnessError as exc:
                problems.append(f"--set {name}: {exc}")
    return per_fmu, problems


def add_check_arguments(parser) -> None:
    parser.add_argument("fmus", nargs="+", metavar="FMU", help="FMI 2.0 co-simulation FMUs to check")
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, metavar="N",
                        help=f"communication steps per run (2..100000, default {DEFAULT_STEPS})")
    parser.add_argument("--step", type=float, default=None, metavar="H",
                        help="communication step in s (default: the FMU's DefaultExperiment stepSize, else "
                             "(stopTime - startTime)/N, else 0.001)")
    parser.add_argument("--rtol", type=float, default=DEFAULT_RTOL, metavar="R",
                        help="variable-step check: accepted deviation from the uniform run beyond that of uniform "
                             "runs at 2 h and h/4, relative to each output's largest magnitude "
                             f"(default {DEFAULT_RTOL:g})")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT, metavar="S",
                        help=f"seconds a child process may take before it is killed (default {DEFAULT_TIMEOUT:g})")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="set this input or parameter instead of its start value in every FMU that has it "
                             "(inputs are held); repeatable")
    parser.add_argument("--only", action="append", choices=CHECK_IDS, metavar="CHECK",
                        help="run only this check (repeatable): " + ", ".join(CHECK_IDS))


def run_check_command(args) -> int:
    """The ``check`` sub-command."""
    problems = []
    if not 2 <= args.steps <= 100_000:
        problems.append(f"--steps {args.steps} is not accepted; accepted: an integer in [2, 100000]")
    for flag, value in (("--step", args.step), ("--timeout", args.timeout), ("--rtol", args.rtol)):
        if value is not None and not (math.isfinite(value) and value > 0):
            problems.append(f"{flag} {value!r} is not accepted; accepted: a finite number > 0")
    paths = [Path(p) for p in args.fmus]
    problems += [p for p in (_fmu_problem(path) for path in paths) if p]
    settings = {}
    if not problems:
        settings, more = _settings(args.set or [], paths)
        problems += more
    if problems:
        for p in problems:
            print(f"pipe-cosim check: error: {p}", file=sys.stderr)
        return 2
    only = tuple(c for c in CHECK_IDS if c in (args.only or CHECK_IDS))
    totals = {"pass": 0, "fail": 0, "n/a": 0}
    for path in paths:
        from fmpy import read_model_description

        md = read_model_description(str(path))
        print(f"{path}: {md.modelName} (FMI {md.fmiVersion} co-simulation, generated by "
              f"{md.generationTool or 'an unnamed tool'})", flush=True)
        wall = time.perf_counter()
        results = run_checks(path, args.steps, args.step, args.rtol, args.timeout, only, settings[path])
        counts = {"pass": 0, "fail": 0, "n/a": 0}
        for r in results:
            counts[r.status] += 1
            head, *rest = r.detail.splitlines() or [""]
            if r.status == "n/a":
                print(f"  n/a   {LABELS[r.id]} ({head})")
            else:
                print(f"  {'PASS' if r.status == 'pass' else 'FAIL'}  {LABELS[r.id]}: {head}")
            for line in rest:
                print(f"          {line}")
        print(f"  {path.name}: {counts['pass']} passed, {counts['fail']} failed, {counts['n/a']} n/a "
              f"({time.perf_counter() - wall:.1f} s)", flush=True)
        for k in totals:
            totals[k] += counts[k]
    print(f"pipe-cosim check: {len(paths)} FMU(s): {totals['pass']} passed, {totals['fail']} failed, "
          f"{totals['n/a']} n/a")
    return 1 if totals["fail"] else 0


if __name__ == "__main__":
    raise SystemExit(child_main(sys.argv[1:]))
