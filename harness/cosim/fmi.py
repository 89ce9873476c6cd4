"""One FMU instance through FMPy's low-level ``fmpy.fmi2.FMU2Slave``.

As in FMPy's ``fmi2.py``, every FMI call goes through one method, ``FMUInstance.call``, which checks
the returned status: anything but fmi2OK (Warning, Discard, Error, Fatal) raises ``FMUCallError``
with the instance name, the FMI function, the simulation time and the FMU's log messages. The
methods above it (``set_values``, ``do_step``, the buffered ``get_into``/``set_from``) are small
Pythonic helpers; the hot path of the master uses preallocated ctypes buffers and ``bind``, the same
checked call with its arguments bound once.

FMI functions are called through FMPy's ctypes function objects (argument types as FMPy declares them)
without FMPy's Python wrapper around each, which only logs calls (FMPy's ``fmiCallLogger``, then used
as is) and turns a status above fmi2Warning into an exception; the status is checked here instead.
"""
from __future__ import annotations

import atexit
import ctypes
import multiprocessing.util
import os
import shutil
import tempfile
from collections import OrderedDict
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, defaultCallbacks, fmi2Boolean, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2Integer, fmi2Real, fmi2True, fmi2ValueReference)

from harness.errors import FMUCallError, HarnessError

#: FMI type of a variable -> (ctypes element type, raw get function, raw set function)
_RAW = {"Real": (fmi2Real, "fmi2GetReal", "fmi2SetReal"),
        "Integer": (fmi2Integer, "fmi2GetInteger", "fmi2SetInteger"),
        "Enumeration": (fmi2Integer, "fmi2GetInteger", "fmi2SetInteger"),
        "Boolean": (fmi2Boolean, "fmi2GetBoolean", "fmi2SetBoolean")}
MAX_KEPT_MESSAGES = 50
#: FMU files whose extracted folders this process keeps for the next instance (a sweep runs thousands)
MAX_POOLED_FMUS = 16
_DESCRIPTIONS: OrderedDict = OrderedDict()  # file key -> (model description, variables)
_FREE_FOLDERS: OrderedDict = OrderedDict()  # file key -> [extracted folders no instance uses]


def _file_key(path: Path) -> tuple:
    """Identifies one version of an FMU file: a file rebuilt in place (os.replace) gets another key."""
    st = path.stat()
    return str(path.resolve()), st.st_ino, st.st_mtime_ns, st.st_size


def model_description(path: str | Path):
    """FMPy's model description of an FMU file, parsed once per process and file version (``_file_key``)."""
    path = Path(path)
    key = _file_key(path)
    if key not in _DESCRIPTIONS:
        md = read_model_description(str(path))
        _DESCRIPTIONS[key] = (md, read_variables(md) if md.fmiVersion == "2.0" else None)
        while len(_DESCRIPTIONS) > 4 * MAX_POOLED_FMUS:
            _DESCRIPTIONS.popitem(last=False)
    _DESCRIPTIONS.move_to_end(key)
    return _DESCRIPTIONS[key]


def _native(md) -> bool:
    """A native C FMU of this project (``pipe-cosim build --native``): its binary keeps no state outside the
    instance and writes nothing into its folder, so one extracted folder serves one instance after another. The
    Python FMUs (pythonfmu) keep their own folder per instance, as before."""
    return "build --native" in (md.generationTool or "")


def _take_folder(key) -> str | None:
    folders = _FREE_FOLDERS.get(key)
    return folders.pop() if folders else None


def _give_folder(key, folder: str) -> None:
    _FREE_FOLDERS.setdefault(key, []).append(folder)
    _FREE_FOLDERS.move_to_end(key)
    while len(_FREE_FOLDERS) > MAX_POOLED_FMUS:
        for old in _FREE_FOLDERS.popitem(last=False)[1]:
            shutil.rmtree(old, ignore_errors=True)


def _remove_pooled_folders() -> None:
    """At exit: the kept folders go (registered with atexit, and with multiprocessing's exit hooks for worker
    processes that leave through os._exit, e.g. forked ones)."""
    for folders in _FREE_FOLDERS.values():
        for folder in folders:
            shutil.rmtree(folder, ignore_errors=True)
    _FREE_FOLDERS.clear()


atexit.register(_remove_pooled_folders)
multiprocessing.util.Finalize(None, _remove_pooled_folders, exitpriority=0)


@dataclass(frozen=True)
class Variable:
    name: str
    type: str  # Real, Integer, Enumeration, Boolean, String
    causality: str
    variability: str
    value_reference: int
    unit: str | None
    start: object
    items: tuple[str, ...] = ()  # enumeration item names (value k is items[k - 1])
    feedthrough: tuple[str, ...] | None = None  # outputs: inputs it depends on directly (None = all)


def read_variables(md) -> dict[str, Variable]:
    deps = {}
    for u in md.outputs:
        deps[u.variable.name] = None if u.dependencies is None else tuple(d.name for d in u.dependencies)
    out = {}
    for v in md.modelVariables:
        items = tuple(i.name for i in v.declaredType.items) if v.type == "Enumeration" and v.declaredType else ()
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        out[v.name] = Variable(v.name, v.type, v.causality, v.variability, v.valueReference, unit, v.start,
                               items, deps.get(v.name, None) if v.causality == "output" else ())
    return out


class FMUInstance:
    """An instantiated co-simulation FMU with its variables by name and its log messages."""

    #: The API's terminate and free functions (``close``); FMU3Instance names FMI 3.0's.
    _TERMINATE, _FREE = "fmi2Terminate", "fmi2FreeInstance"

    def __init__(self, path: str | Path, name: str, logging: bool = True):
        self.path = Path(path)
        self.name = name
        self.time: float | None = None  # simulation time for error messages (None before the first step)
        if not self.path.is_file():
            raise HarnessError(f"FMU '{name}': file {self.path} not found")
        try:
            self.md, variables = model_description(self.path)
        except Exception as exc:
            raise HarnessError(f"FMU '{name}': {self.path} is not a readable FMU ({exc})") from None
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise HarnessError(f"FMU '{name}': {self.path} is not an FMI 2.0 co-simulation FMU "
                               f"(fmiVersion {self.md.fmiVersion})")
        self.model_name = self.md.modelName
        self.variables = dict(variables)
        self.messages: list[str] = []
        self._raw: dict = {}  # FMU2Slave's raw fmi2* methods by name
        # the folder the FMU is unzipped into: its own (a native FMU's: one this process extracted before and no
        # other instance uses now, see _native; given back by close)
        self._pool_key = _file_key(self.path) if _native(self.md) else None
        unzipdir = _take_folder(self._pool_key) if self._pool_key else None
        self._tmp = unzipdir or tempfile.mkdtemp(prefix=f"pipe-cosim-{name}-")
        self.fmu = None
        try:
            if unzipdir is None:
                unzipdir = extract(str(self.path), unzipdir=self._tmp)
            self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipdir,
                                 modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as exc:
            shutil.rmtree(self._tmp, ignore_errors=True)
            raise HarnessError(f"FMU '{name}': cannot load {self.path} ({exc})") from None
        self._step = None  # bound fmi2DoStep (do_step)
        self._callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._log)  # keep a reference: the FMU calls it
        self._callbacks.logger = self._logger
        self._callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self._callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            self.fmu.instantiate(loggingOn=logging, callbacks=self._callbacks)
        except Exception:
            pass
        if not self.fmu.component:
            self._release()
            raise FMUCallError(name, "fmi2Instantiate", None, None, self.take_messages())
        self._state = "instantiated"

    # -- the one place where FMI calls are made and checked ----------------------------------------------
    def _function(self, function: str):
        """The callable for ``function(component, ...)``: FMPy's ctypes function, or FMPy's method."""
        raw = self._raw.get(function)
        if raw is None:
            functions = getattr(self.fmu, "_functions", None)  # FMPy's name -> ctypes function (0.3.x)
            if isinstance(functions, dict) and function in functions and self.fmu.fmiCallLogger is None:
                raw = functions[function]
            else:
                raw = getattr(self.fmu, function)
            self._raw[function] = raw
        return raw

    def call(self, function: str, *args) -> int:
        """Call the raw FMI function ``function(component, *args)``; non-OK status raises FMUCallError."""
        try:
            status = self._function(function)(self.fmu.component, *args)
        except FMICallException as exc:
            status = exc.status
        except Exception as exc:  # a ctypes/argument problem: still name the FMU and the call
            self._broken(function, exc)
        if status:
            self._failed(function, status)
        return status

    def bind(self, function: str, *args):
        """A callable doing ``call(function, *args, *more)`` for its arguments ``more`` (often none), with
        ``args`` bound once: for the master's and the recorder's per-step calls."""
        if self.fmu is None:  # closed: call() reports it
            return partial(self.call, function, *args)
        fast = partial(self._function(function), self.fmu.component, *args)

        def bound(*more):
            if self.fmu is None:  # closed: call() reports it
                return self.call(function, *args, *more)
            try:
                status = fast(*more)
            except FMICallException as exc:
                status = exc.status
            except Exception as exc:
                self._broken(function, exc)
            if status:
                self._failed(function, status)
            return status
        return bound

    def raw(self, function: str, *args):
        """(ctypes function, its whole argument tuple) of ``function(component, *args)`` for a caller that calls it
        itself and passes a nonzero status to ``failed`` (the master's per-step loop: no Python frame between it
        and the FMU); None when this instance has no plain ctypes function for it (FMPy's call logger is on, or
        another FMPy version), so the caller uses ``bind``."""
        if self.fmu is None or type(self) is not FMUInstance or any(
                getattr(FMUInstance, n) is not f for n, f in _PLAIN_METHODS.items()):  # e.g. a test's do_step
            return None
        fn = self._function(function)
        if not isinstance(fn, ctypes._CFuncPtr):
            return None
        return fn, (self.fmu.component, *args)

    def failed(self, function: str, status: int, time: float | None):
        """The FMUCallError of a nonzero status of ``function`` called through ``raw`` at ``time``."""
        self.time = time
        self._failed(function, status)

    def _failed(self, function: str, status: int):
        raise FMUCallError(self.name, function, self.time, status, self.take_messages())

    def _broken(self, function: str, exc: Exception):
        raise FMUCallError(self.name, f"{function} ({type(exc).__name__}: {exc})", self.time, None,
                           self.take_messages()) from None

    def _log(self, env, instance_name, status, category, message):
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        cat = category.decode("utf-8", "replace") if isinstance(category, bytes) else str(category)
        self.messages.append(f"[{cat or 'log'}, status {status}] {text}")
        del self.messages[:-MAX_KEPT_MESSAGES]

    def take_messages(self) -> list[str]:
        out, self.messages = self.messages, []
        return out

    # -- variables --------------------------------------------------------------------------------------
    def variable(self, name: str) -> Variable:
        try:
            return self.variables[name]
        except KeyError:
            raise HarnessError(f"FMU '{self.name}' ({self.model_name}) has no variable {name!r}") from None

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]

    def convert(self, name: str, value):
        """A user-given value (str or Python value) as the variable's type; HarnessError if it does not fit."""
        v = self.variable(name)
        try:
            if v.type == "Real":
                return float(value)
            if v.type == "Boolean":
                if isinstance(value, str):
                    low = value.strip().lower()
                    if low in ("true", "1", "yes", "on"):
                        return True
                    if low in ("false", "0", "no", "off"):
                        return False
                    raise ValueError(value)
                if value in (0, 1):
                    return bool(value)
                raise ValueError(value)
            if v.type == "Enumeration":
                if isinstance(value, str) and value in v.items:
                    return v.items.index(value) + 1
                k = int(value)
                if v.items and not 1 <= k <= len(v.items):
                    raise ValueError(value)
                return k
            if v.type == "Integer":
                if isinstance(value, float) and not value.is_integer():
                    raise ValueError(value)
                return int(value)
            return str(value)
        except (TypeError, ValueError):
            accepted = {"Real": "a number", "Boolean": "true or false", "Integer": "an integer",
                        "Enumeration": "one of " + ", ".join(f"{i} ({k})" for k, i in enumerate(v.items, 1))}
            raise HarnessError(f"value {value!r} for {self.name}.{name} is not accepted; accepted: "
                               f"{accepted.get(v.type, 'a string')}") from None

    def set_values(self, values: dict) -> None:
        for name, value in values.items():
            v = self.variable(name)
            value = self.convert(name, value)
            vr = (fmi2ValueReference * 1)(v.value_reference)
            if v.type == "String":
                self.call("fmi2SetString", vr, 1, (ctypes.c_char_p * 1)(value.encode("utf-8")))
            else:
                ctype, _, setter = _RAW[v.type]
                self.call(setter, vr, 1, (ctype * 1)(value))

    def get_value(self, name: str):
        v = self.variable(name)
        vr = (fmi2ValueReference * 1)(v.value_reference)
        if v.type == "String":
            buf = (ctypes.c_char_p * 1)()
            self.call("fmi2GetString", vr, 1, buf)
            return buf[0].decode("utf-8")
        ctype, getter, _ = _RAW[v.type]
        buf = (ctype * 1)()
        self.call(getter, vr, 1, buf)
        return {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}[v.type](buf[0])

    def buffer(self, names, fmi_type: str = "Real"):
        """(value references, values) ctypes arrays for fast repeated get/set of ``names``."""
        ctype = _RAW[fmi_type][0]
        vrs = (fmi2ValueReference * len(names))(*[self.variable(n).value_reference for n in names])
        return vrs, (ctype * len(names))()

    def get_into(self, vrs, values, fmi_type: str = "Real") -> None:
        self.call(_RAW[fmi_type][1], vrs, len(vrs), values)

    def set_from(self, vrs, values, fmi_type: str = "Real") -> None:
        self.call(_RAW[fmi_type][2], vrs, len(vrs), values)

    def getter(self, vrs, values, fmi_type: str = "Real"):
        """A no-argument callable doing ``get_into(vrs, values)`` (bound once, for the master's hot loop)."""
        return self.bind(_RAW[fmi_type][1], vrs, len(vrs), values)

    def setter(self, vrs, values, fmi_type: str = "Real"):
        return self.bind(_RAW[fmi_type][2], vrs, len(vrs), values)

    # -- life cycle -------------------------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self.call("fmi2SetupExperiment", 0, 0.0, float(start_time), 0 if stop_time is None else 1,
                  0.0 if stop_time is None else float(stop_time))

    def enter_initialization_mode(self) -> None:
        self.call("fmi2EnterInitializationMode")
        self._state = "initialization"

    def exit_initialization_mode(self) -> None:
        self.call("fmi2ExitInitializationMode")
        self._state = "stepping"

    def do_step(self, t: float, h: float) -> None:
        self.time = t
        if self._step is None:
            self._step = self.bind("fmi2DoStep")
        self._step(t, h, fmi2True)
        self.time = t + h

    def close(self) -> None:
        """Terminate (if stepping) and free the instance; never raises."""
        self._step = None  # bound to the component freed below
        if self.fmu is None:
            return
        try:
            if self.fmu.component and self._state == "stepping":
                getattr(self.fmu, self._TERMINATE)(self.fmu.component)
        except Exception:
            pass
        try:
            if self.fmu.component:
                getattr(self.fmu, self._FREE)(self.fmu.component)
        except Exception:
            pass
        self._release()

    def _release(self) -> None:
        try:
            self.fmu.freeLibrary()
        except Exception:
            pass
        self.fmu = None
        key = getattr(self, "_pool_key", None)
        if key is not None and os.path.isdir(self._tmp):
            _give_folder(key, self._tmp)
        else:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: The methods the master's raw loop stands in for: if one is replaced (a test wraps do_step), ``raw`` gives None
#: and the master calls them
_PLAIN_METHODS = {n: FMUInstance.__dict__[n] for n in ("do_step", "bind", "call", "getter", "setter")}
