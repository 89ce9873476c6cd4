"""``GuardedSlave``: the pythonfmu base class of the project's FMUs.

pythonfmu's native layer turns any Python exception into fmi2Fatal and discards the Python object, so
a later call can crash the importer. Every FMI entry point here therefore catches everything, logs a
message that names the variable, the value and the accepted range with status fmi2Error, and returns
normally; the FMU's binary (``harness/packaging/native/fmi2_status_shim.c``) turns that log status into the
call's fmi2Error. After a failed step or initialisation the instance refuses further steps until
fmi2Reset or fmi2SetFMUstate; a rejected fmi2Set* leaves the previous value in place.

The FMU state (fmi2GetFMUstate) is a deep copy of everything that determines the continuation:
variable values, mode, time and the subclass's ``capture()`` (integrator or control-law internals).

Fast paths (the co-simulation's per-step calls): fmi2GetReal of Real outputs and fmi2SetReal of Real
inputs are planned once per list of value references (the master asks for the same lists every step).
A get is answered by the subclass's ``output_reader`` for that list; a set of inputs whose values all pass
``accept_inputs`` stores them at once and calls ``inputs_changed``. Anything else (another mode, a value
that would be rejected, an exception) goes through the general per-variable path, which gives the same
values and the same messages, so the fast paths change nothing observable.
"""
from __future__ import annotations

import copy
import math
from typing import Any, ClassVar, Iterable

from pythonfmu import (Boolean, DefaultExperiment, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer,
                       Real, String)
from pythonfmu.enums import Fmi2Status

from fmu_common import CODE_MARKER, VERSION
from fmu_common import state as state_codec
from fmu_common.ports import Port, PortError

#: The package this code was imported from: ``pipecosim_<tag>`` inside an FMU (harness/packaging/build.py).
CODE_PACKAGE = __name__.split(".")[0] if __name__.startswith("pipecosim_") else "project source"

_VARIABLE_CLASSES = {"Real": Real, "Integer": Integer, "Enumeration": Integer, "Boolean": Boolean, "String": String}
MAX_SUBSTEPS = 1_000_000
MAX_PLANS = 64  # value-reference lists remembered per direction (an importer uses a handful)
_UNPLANNED = object()

_NAMESPACES: list = []


def keep_namespace(namespace: dict) -> None:
    """Give an FMU entry module's namespace one more reference, once per execution of that module.

    pythonfmu 0.7.0's loader (``findClass`` in its PySlaveInstance.cpp) re-executes the entry module on
    every fmi2Instantiate and then ``Py_DECREF``s the module's namespace, which it only borrowed
    (``PyModule_GetDict``). Without a compensating reference the dict is freed after an instantiation or
    two and the next one crashes the importing process. The reference is leaked on purpose: one held by
    a Python object would be released at interpreter shutdown, one time too many (a double free).
    """
    try:
        import ctypes

        ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    except Exception:  # no C API through ctypes: hold it (safe until interpreter shutdown)
        _NAMESPACES.append(namespace)


def _step_call(current_time, step_size) -> str:
    """The fmi2DoStep call as named in messages (formatted only for a message)."""
    return f"fmi2DoStep(t = {current_time!r} s, h = {step_size!r} s)"


class GuardedSlave(Fmi2Slave):
    """pythonfmu slave over a ``Port`` list. Subclasses provide ``define_ports``, ``initialize``,
    ``step``, ``output_value``, ``capture``/``restore`` and optionally ``check_value``/``value_changed``.
    """

    #: Set by the generated entry module of each FMU (harness/packaging/build.py): the model description's GUID.
    fmu_guid: ClassVar[str] = ""
    #: Errors with a message for the user (PortError, ParameterError, ...): reported as fmi2Error, never raised.
    expected_errors: ClassVar[tuple[type[Exception], ...]] = (ValueError,)
    author = "pipe-cosim developers"
    license = "MIT"
    version = VERSION
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        if self.fmu_guid:
            self.guid = self.fmu_guid
        self._values: dict[str, Any] = {}
        self._by_vr: dict[int, Port] = {}
        self.ports: list[Port] = list(self.define_ports()) + [Port(
            "fmu_code", "String", "local", "constant", initial="exact", start=f"{CODE_MARKER} [{CODE_PACKAGE}]",
            description="Identifies the FMU's bundled code: code marker and the unique package it was imported from",
            group="Build")]
        self.port = {p.name: p for p in self.ports}
        for p in self.ports:
            self._register(p)
        self._mode = "instantiated"  # -> initialization -> stepping -> terminated
        self._failed: str | None = None
        self._start_time = 0.0
        self._stop_time: float | None = None  # stopTime of fmi2SetupExperiment, when the importer defined one
        self._time = 0.0
        self._get_plans: dict[tuple, Any] = {}  # vr list -> output_reader(...) or None
        self._set_plans: dict[tuple, Any] = {}  # vr list -> input names or None

    # -- to be provided by subclasses ----------------------------------------------------------------
    def define_ports(self) -> Iterable[Port]:
        raise NotImplementedError

    def initialize(self, start_time: float) -> None:
        """Build the numerical core from the current values (fmi2ExitInitializationMode)."""
        raise NotImplementedError

    def step(self, t: float, h: float) -> None:
        """Advance the core from t to t + h with the inputs held constant."""
        raise NotImplementedError

    def output_value(self, port: Port):
        raise NotImplementedError

    def capture(self) -> Any:
        """Deep copy of the core's state (JSON-able: numbers, strings, lists, dicts, numpy arrays)."""
        raise NotImplementedError

    def restore(self, core: Any) -> None:
        """Rebuild the core from the current values and ``capture()`` output."""
        raise NotImplementedError

    def check_value(self, port: Port, value):
        """The accepted value of a set, or PortError/ParameterError naming the variable and the range."""
        return port.check(value)

    def value_changed(self, port: Port, old) -> None:
        """Hook after a value was stored; raise a ValueError to reject it (the old value is restored)."""

    #: True if ``accept_inputs`` and ``inputs_changed`` stand for ``check_value`` and ``value_changed`` on
    #: Real inputs, so that a whole fmi2SetReal of inputs can be stored at once.
    fast_inputs: ClassVar[bool] = False

    def accept_inputs(self, names: list[str], values: list[float]) -> bool:
        """True if every value (a float) would pass ``check_value`` unchanged; False sends the call through
        the general path, which names the bad value. Default: every value finite (ports without a range)."""
        return math.isfinite(sum(values))  # a finite sum: no inf or nan among the values

    def inputs_changed(self, names: list[str], values: list[float]) -> None:
        """Hook after the fast path stored these input values (``value_changed`` for inputs)."""

    def output_reader(self, ports: list[Port]):
        """Optional fast path of fmi2GetReal for these Real outputs: a callable without arguments returning
        their values (a list of floats, the same as ``output_value`` gives), or None when the general path
        must answer this time (e.g. before initialisation). None: no fast path for this list."""
        return None

    # -- registration and messages ------------------------------------------------------------------
    def _register(self, port: Port) -> None:
        cls = _VARIABLE_CLASSES[port.type]
        initial = Fmi2Initial[port.initial] if port.initial else None
        var = cls(port.name, causality=Fmi2Causality[port.causality], variability=Fmi2Variability[port.variability],
                  initial=initial, description=port.description, getter=lambda p=port: self._read(p))
        self.register_variable(var, nested=False)
        port.value_reference = var.value_reference
        self._by_vr[var.value_reference] = port
        if port.causality != "output":
            self._values[port.name] = port.start

    def _error(self, message: str) -> None:
        self.log(message, Fmi2Status.error)

    def _fail(self, message: str) -> None:
        self._failed = message
        self._error(message)

    def _internal(self, call: str, exc: BaseException) -> str:
        return f"{call}: internal error ({type(exc).__name__}: {exc})"

    # -- values ------------------------------------------------------------------------------------
    def _read(self, port: Port):
        if port.causality == "output":
            return self.output_value(port)
        return self._values[port.name]

    def _plan(self, plans: dict, key: tuple, make):
        if len(plans) >= MAX_PLANS:
            plans.clear()
        try:
            plan = make(key)
        except Exception:  # no plan: the general path answers (and reports)
            plan = None
        plans[key] = plan
        return plan

    def _plan_get(self, vrs: tuple):
        """A reader for Real outputs, optionally followed by other Real variables (as a recorder asks)."""
        ports = [self._by_vr.get(vr) for vr in vrs]
        if not ports or any(p is None or p.fmi_type != "Real" for p in ports):
            return None
        n_out = sum(p.causality == "output" for p in ports)
        if n_out == 0 or any(p.causality == "output" for p in ports[n_out:]):
            return None
        read_outputs = self.output_reader(ports[:n_out])
        if read_outputs is None or n_out == len(ports):
            return read_outputs
        names = [p.name for p in ports[n_out:]]

        def read():
            out = read_outputs()
            if out is not None:
                values = self._values
                out += [float(values[name]) for name in names]
            return out
        return read

    def _plan_set(self, vrs: tuple):
        ports = [self._by_vr.get(vr) for vr in vrs]
        if not ports or any(p is None or p.fmi_type != "Real" or p.causality != "input" or p.variability == "constant"
                            or p.low is not None or p.high is not None for p in ports):
            return None
        return [p.name for p in ports]

    def _get(self, fmi_type: str, vrs) -> list:
        fallback = {"Real": math.nan, "Integer": 0, "Boolean": False, "String": ""}[fmi_type]
        convert = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[fmi_type]
        out = []
        for vr in vrs:
            try:
                port = self._by_vr.get(vr)
                if port is None or port.fmi_type != fmi_type:
                    self._error(f"fmi2Get{fmi_type}: no {fmi_type} variable has valueReference {vr}")
                    out.append(fallback)
                    continue
                out.append(convert(self._read(port)))
            except self.expected_errors as exc:
                self._error(f"fmi2Get{fmi_type}: {exc}")
                out.append(fallback)
            except Exception as exc:
                self._error(self._internal(f"fmi2Get{fmi_type}", exc))
                out.append(fallback)
        return out

    def _not_settable(self, port: Port) -> str | None:
        if port.causality not in ("input", "parameter") or port.variability == "constant":
            return f"variable {port.name!r} has causality {port.causality!r} and cannot be set"
        if self._mode == "terminated":
            return f"variable {port.name!r} cannot be set after fmi2Terminate"
        if port.variability == "fixed" and self._mode == "stepping":
            return (f"parameter {port.name!r} is fixed (variability 'fixed'); it can only be set before "
                    f"fmi2ExitInitializationMode (tunable parameters can be changed between steps)")
        return None

    def _set(self, fmi_type: str, vrs, values) -> None:
        call = f"fmi2Set{fmi_type}"
        for vr, value in zip(vrs, values):
            port = None
            try:
                port = self._by_vr.get(vr)
                if port is None or port.fmi_type != fmi_type:
                    self._error(f"{call}: no {fmi_type} variable has valueReference {vr}")
                    continue
                why = self._not_settable(port)
                if why:
                    self._error(f"{call}: {why}")
                    continue
                new = self.check_value(port, value)
                old = self._values[port.name]
                self._values[port.name] = new
                try:
                    self.value_changed(port, old)
                except BaseException:
                    self._values[port.name] = old
                    raise
            except self.expected_errors as exc:
                self._error(f"{call}: {exc}")
            except Exception as exc:
                self._error(self._internal(f"{call} of {port.name if port else vr!r}", exc))

    def get_real(self, vrs):
        key = tuple(vrs)
        reader = self._get_plans.get(key, _UNPLANNED)
        if reader is _UNPLANNED:
            reader = self._plan(self._get_plans, key, self._plan_get)
        if reader is not None:
            try:
                out = reader()
            except Exception:  # the general path answers and reports
                out = None
            if out is not None:
                return out
        return self._get("Real", vrs)

    def get_integer(self, vrs):
        return self._get("Integer", vrs)

    def get_boolean(self, vrs):
        return self._get("Boolean", vrs)

    def get_string(self, vrs):
        return self._get("String", vrs)

    def set_real(self, vrs, values):
        if self.fast_inputs and self._mode != "terminated":
            key = tuple(vrs)
            names = self._set_plans.get(key, _UNPLANNED)
            if names is _UNPLANNED:
                names = self._plan(self._set_plans, key, self._plan_set)
            if names is not None:
                try:
                    xs = list(map(float, values))
                    ok = len(xs) == len(names) and self.accept_inputs(names, xs)
                except Exception:
                    ok = False
                if ok:
                    try:
                        self._values.update(zip(names, xs))
                        self.inputs_changed(names, xs)
                    except Exception as exc:
                        self._error(self._internal("fmi2SetReal", exc))
                    return
        self._set("Real", vrs, values)

    def set_integer(self, vrs, values):
        self._set("Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set("String", vrs, values)

    # -- life cycle ---------------------------------------------------------------------------------
    def _guarded(self, call: str, action) -> None:
        try:
            action()
        except self.expected_errors as exc:
            self._fail(f"{call}: {exc}")
        except Exception as exc:
            self._fail(self._internal(call, exc))

    def _refused_in_mode(self, call: str, accepted: str, *modes: str) -> bool:
        """Log fmi2Error and return True unless the instance is in one of ``modes`` (FMI 2.0 state machine)."""
        if self._mode in modes:
            return False
        self._error(f"{call}: refused in mode {self._mode!r}; accepted: {accepted}")
        return True

    def setup_experiment(self, start_time=0.0, stop_time=None, *args, **kwargs):
        """``stop_time`` is None unless the importer defined one (stopTimeDefined); then no step may end past
        it (FMI 2.0.4 section 2.1.6: "the FMU has to return fmi2Error")."""
        if self._refused_in_mode("fmi2SetupExperiment", "after fmi2Instantiate or fmi2Reset, before "
                                 "fmi2EnterInitializationMode", "instantiated"):
            return

        def action():
            t0 = float(start_time)
            if not math.isfinite(t0):
                raise PortError(f"startTime = {t0!r} is not accepted; accepted: a finite time in s")
            t1 = None if stop_time is None else float(stop_time)
            if t1 is not None and not (math.isfinite(t1) and t1 >= t0):
                raise PortError(f"stopTime = {t1!r} s is not accepted; accepted: a finite time >= startTime = "
                                f"{t0!r} s")
            self._start_time = self._time = t0
            self._stop_time = t1
        self._guarded("fmi2SetupExperiment", action)

    def enter_initialization_mode(self, *args, **kwargs):
        if self._refused_in_mode("fmi2EnterInitializationMode", "once, after fmi2Instantiate or fmi2Reset",
                                 "instantiated"):
            return
        self._mode = "initialization"

    def exit_initialization_mode(self, *args, **kwargs):
        if self._refused_in_mode("fmi2ExitInitializationMode", "after fmi2EnterInitializationMode",
                                 "initialization"):
            return

        def action():
            self.initialize(self._start_time)
            self._time = self._start_time
            self._mode = "stepping"
            self._failed = None
        self._guarded("fmi2ExitInitializationMode", action)

    def terminate(self, *args, **kwargs):
        self._mode = "terminated"

    def _refused(self, t: float, h: float) -> str | None:
        """Why fmi2DoStep(t, h) cannot be done now, or None."""
        if self._failed is not None:
            return (f"refused, the FMU stopped after an error ({self._failed}); "
                    "call fmi2Reset or restore a saved state with fmi2SetFMUstate")
        if self._mode != "stepping":
            return f"refused in mode {self._mode!r}; accepted: after fmi2ExitInitializationMode"
        if not (math.isfinite(h) and h > 0):
            return f"communicationStepSize = {h!r} s is not accepted; accepted: a finite number > 0 s"
        if not (math.isfinite(t) and abs(t - self._time) <= 1e-9 * max(1.0, abs(t), abs(self._time))):
            return (f"currentCommunicationPoint = {t!r} s is not accepted; accepted: the FMU's "
                    f"time {self._time!r} s (the end of the previous step or of a restored state)")
        stop = self._stop_time
        if stop is not None and t + h > stop + 1e-9 * max(1.0, abs(stop)):
            return (f"the step would end at {t + h!r} s, past stopTime = {stop!r} s of fmi2SetupExperiment; "
                    f"accepted: steps that end at or before stopTime")
        return None

    def do_step(self, current_time, step_size, *args, **kwargs) -> bool:
        try:
            t, h = float(current_time), float(step_size)
            why = self._refused(t, h)
            if why is None:
                self.step(t, h)
                self._time = t + h
                return True
        except self.expected_errors as exc:
            self._fail(f"{_step_call(current_time, step_size)}: {exc}")
        except Exception as exc:
            self._fail(self._internal(_step_call(current_time, step_size), exc))
        else:
            self._error(f"{_step_call(current_time, step_size)}: {why}")
        return False

    # -- FMU state ----------------------------------------------------------------------------------
    def _get_fmu_state(self):
        try:
            return copy.deepcopy({
                "format": state_codec.FORMAT, "guid": str(self.guid), "model": self.modelName, "mode": self._mode,
                "start_time": self._start_time, "stop_time": self._stop_time, "time": self._time,
                "failed": self._failed,
                "values": self._values, "core": self.capture() if self._mode in ("stepping", "terminated") else None,
            })
        except Exception as exc:
            self._error(self._internal("fmi2GetFMUstate", exc))
            return {"invalid": "fmi2GetFMUstate failed"}

    def _set_fmu_state(self, state):
        call = "fmi2SetFMUstate"
        try:
            if not isinstance(state, dict) or "invalid" in state:
                reason = state.get("invalid") if isinstance(state, dict) else f"a {type(state).__name__}"
                self._error(f"{call}: the state is not accepted ({reason}); accepted: a state from "
                            "fmi2GetFMUstate or fmi2DeSerializeFMUstate of this FMU")
                return
            if state.get("guid") != str(self.guid):
                self._error(f"{call}: the state belongs to another FMU (guid {state.get('guid')}); accepted: a state "
                            f"of this FMU (guid {self.guid})")
                return
            s = copy.deepcopy(state)
            if set(s["values"]) != set(self._values):
                self._error(f"{call}: the state's variables do not match this FMU's; accepted: a state of this FMU")
                return
        except Exception as exc:
            self._error(self._internal(call, exc))
            return
        try:
            self._values = s["values"]
            self._mode, self._start_time, self._time = s["mode"], s["start_time"], s["time"]
            self._stop_time = s.get("stop_time")
            self._failed = s["failed"]
            self.restore(s["core"])
        except self.expected_errors as exc:
            self._fail(f"{call}: {exc}")
        except Exception as exc:
            self._fail(self._internal(call, exc))

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        try:
            return state_codec.encode(state)
        except Exception as exc:  # never raise into pythonfmu; the shim rejects the bytes on deserialisation
            return f"unserializable state: {exc}".encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data):
        return state_codec.decode(data)
