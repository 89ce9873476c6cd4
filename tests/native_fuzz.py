"""Random FMI call sequences on one FMU (run as a child process by tests/test_native_fmus.py, so that a crash
is a failed test, not a dead test run): every call returns fmi2OK, or fmi2Error with a logged message; never
fmi2Fatal, never a crash. Prints one summary line.

    python tests/native_fuzz.py FMU SEED CALLS
"""
from __future__ import annotations

import ctypes
import math
import random
import sys
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks


def main(path: str, seed: int, calls: int) -> int:
    rng = random.Random(seed)
    md = read_model_description(path)
    variables = md.modelVariables
    messages = []
    logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: messages.append(status))
    cb = fmi2CallbackFunctions(logger=logger, allocateMemory=defaultCallbacks.allocateMemory,
                               freeMemory=defaultCallbacks.freeMemory)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, tmp),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fuzz")
        fmu.instantiate(callbacks=cb)
        lib, c = fmu.dll, ctypes.c_void_p(fmu.component)
        for name in ("fmi2SetReal", "fmi2GetReal", "fmi2SetInteger", "fmi2SetBoolean", "fmi2DoStep",
                     "fmi2SetupExperiment", "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
                     "fmi2Terminate", "fmi2Reset", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
                     "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate"):
            getattr(lib, name).restype = ctypes.c_int
        lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        lib.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_double,
                                            ctypes.c_int, ctypes.c_double]
        reals = [1.0, -1.0, 0.0, 1e-3, 1e9, -1e9, math.nan, math.inf, -math.inf, 1e-300, 200.0, 0.5, 2.0]
        t, states, statuses = 0.0, [], {}
        for _ in range(calls):
            op = rng.randrange(12)
            st = 0
            before = len(messages)
            if op in (0, 1):
                v = rng.choice(variables)
                vr = (ctypes.c_uint * 1)(rng.choice([v.valueReference, 99999]))
                if v.type == "Real" or op == 1:
                    x = (ctypes.c_double * 1)(rng.choice(reals))
                    st = (lib.fmi2SetReal if op == 0 else lib.fmi2GetReal)(c, vr, 1, x)
                elif v.type in ("Integer", "Enumeration"):
                    st = lib.fmi2SetInteger(c, vr, 1, (ctypes.c_int * 1)(rng.choice([0, 1, 2, 3, 4, 5, -7])))
                else:
                    st = lib.fmi2SetBoolean(c, vr, 1, (ctypes.c_int * 1)(rng.choice([0, 1])))
            elif op == 2:
                h = rng.choice([1e-3, 1e-3, 1e-3, 2e-3, 0.0, -1e-3, math.nan, 5e-4])
                tt = rng.choice([t, t, t, t + 1.0, math.nan])
                st = lib.fmi2DoStep(c, tt, h, 1)
                if st == 0:
                    t = tt + h
            elif op == 3:
                t0 = rng.choice([0.0, 0.0, 1.0, math.nan])
                st = lib.fmi2SetupExperiment(c, 0, 0.0, t0, rng.choice([0, 1]), rng.choice([0.05, 100.0, -1.0]))
                if st == 0:
                    t = t0
            elif op == 4:
                st = lib.fmi2EnterInitializationMode(c)
            elif op == 5:
                st = lib.fmi2ExitInitializationMode(c)
            elif op == 6:
                st = lib.fmi2Terminate(c) if rng.random() < 0.3 else 0
            elif op == 7:
                st = lib.fmi2Reset(c)
                t = 0.0
            elif op == 8:
                s = ctypes.c_void_p()
                st = lib.fmi2GetFMUstate(c, ctypes.byref(s))
                if st == 0:
                    states.append((s, t))
            elif op == 9 and states:
                s, ts = rng.choice(states)
                st = lib.fmi2SetFMUstate(c, s)
                if st == 0:
                    t = ts
            elif op == 10 and states:
                s, ts = rng.choice(states)
                size = ctypes.c_size_t()
                st = lib.fmi2SerializedFMUstateSize(c, s, ctypes.byref(size))
                buf = (ctypes.c_char * max(1, size.value))()
                st = st or lib.fmi2SerializeFMUstate(c, s, buf, size.value)
                if st == 0:
                    raw = bytearray(buf.raw)
                    if rng.random() < 0.5 and raw:  # corrupt or truncate
                        raw = raw[:rng.randrange(len(raw))] if rng.random() < 0.5 else \
                            raw[:10] + bytes([raw[10] ^ 1]) + raw[11:]
                    data = (ctypes.c_char * max(1, len(raw))).from_buffer_copy(bytes(raw) or b"\0")
                    out = ctypes.c_void_p()
                    st = lib.fmi2DeSerializeFMUstate(c, data, len(raw), ctypes.byref(out))
                    if st == 0:
                        states.append((out, ts))
            elif op == 11 and states:
                s, _ = states.pop(rng.randrange(len(states)))
                st = lib.fmi2FreeFMUstate(c, ctypes.byref(s))
            statuses[st] = statuses.get(st, 0) + 1
            if st not in (0, 3):
                print(f"status {st} (accepted: 0 or 3)")
                return 1
            if st == 3 and not any(s == 3 for s in messages[before:]):
                print(f"fmi2Error without a logged message (op {op})")
                return 1
        for s, _ in states:
            lib.fmi2FreeFMUstate(c, ctypes.byref(s))
        fmu.freeInstance()
    print(f"{calls} calls: {statuses.get(0, 0)} fmi2OK, {statuses.get(3, 0)} fmi2Error, no other status, no crash")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3])))
