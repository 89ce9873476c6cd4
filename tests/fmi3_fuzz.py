"""Random FMI 3.0 call sequences on one FMU (run as a child process by tests/test_fmi3_fmus.py, so that a crash is
a failed test, not a dead test run): every call returns fmi3OK, or fmi3Error with a logged message; never
fmi3Fatal, never a crash. Arrays with the wrong nValues, unknown value references of every type, NULL arrays,
structural parameters in every mode, corrupted and truncated state bytes. Prints one summary line.

    python tests/fmi3_fuzz.py FMU SEED CALLS
"""
from __future__ import annotations

import ctypes
import math
import random
import sys
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave

C = {"Float64": ctypes.c_double, "Int32": ctypes.c_int32, "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64,
     "Boolean": ctypes.c_bool}


def main(path: str, seed: int, calls: int) -> int:
    rng = random.Random(seed)
    md = read_model_description(path)
    variables = [v for v in md.modelVariables if v.type != "String"]
    sizes = {}
    by_vr = {v.valueReference: v for v in md.modelVariables}
    for v in variables:
        n = 1
        for d in v.dimensions:
            n *= int(d.start) if d.start is not None else int(by_vr[d.valueReference].start)
        sizes[v.valueReference] = n
    messages = []
    with tempfile.TemporaryDirectory() as tmp:
        fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=extract(path, tmp),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fuzz")
        fmu.instantiate(logMessage=lambda env, status, cat, msg: messages.append(status))
        lib, c = fmu.dll, ctypes.c_void_p(fmu.component)
        for name in ("fmi3DoStep", "fmi3EnterInitializationMode", "fmi3ExitInitializationMode", "fmi3Terminate",
                     "fmi3Reset", "fmi3EnterConfigurationMode", "fmi3ExitConfigurationMode", "fmi3GetFMUState",
                     "fmi3SetFMUState", "fmi3FreeFMUState", "fmi3SerializedFMUStateSize", "fmi3SerializeFMUState",
                     "fmi3DeserializeFMUState", *[f"fmi3{g}{t}" for g in ("Get", "Set") for t in C]):
            getattr(lib, name).restype = ctypes.c_int
        b = ctypes.c_bool
        lib.fmi3DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, b, ctypes.c_void_p,
                                   ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        lib.fmi3EnterInitializationMode.argtypes = [ctypes.c_void_p, b, ctypes.c_double, ctypes.c_double, b,
                                                    ctypes.c_double]
        reals = [1.0, -1.0, 0.0, 1e-3, 1e9, -1e9, math.nan, math.inf, -math.inf, 1e-300, 200.0, 0.5, 2.0, 3.0, 4.0]
        flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        refs = [ctypes.byref(f) for f in flags]
        t, states, statuses = 0.0, [], {}
        for _ in range(calls):
            op = rng.randrange(13)
            st = 0
            before = len(messages)
            if op in (0, 1):
                v = rng.choice(variables)
                ftype = "Int64" if v.type == "Enumeration" else v.type
                if rng.random() < 0.15:
                    ftype = rng.choice(list(C))  # a reference of another type
                vr = rng.choice([v.valueReference, 99999])
                n = sizes.get(vr, 1) + rng.choice([0, 0, 0, 0, 1, -1])
                values = (C[ftype] * max(n, 1))(*[rng.choice(reals) if ftype == "Float64" else
                                                  int(rng.choice([0, 1, 2, 3, 4, 5])) for _ in range(max(n, 1))])
                vrs = (ctypes.c_uint * 1)(vr) if rng.random() > 0.05 else None
                st = getattr(lib, f"fmi3{'Set' if op == 0 else 'Get'}{ftype}")(c, vrs, 1, values, max(n, 0))
            elif op == 2:
                h = rng.choice([1e-3, 1e-3, 1e-3, 2e-3, 0.0, -1e-3, math.nan, 5e-4])
                tt = rng.choice([t, t, t, t + 1.0, math.nan])
                st = lib.fmi3DoStep(c, tt, h, True, *refs)
                if st == 0:
                    t = tt + h
            elif op == 3:
                t0 = rng.choice([0.0, 0.0, 1.0, math.nan])
                st = lib.fmi3EnterInitializationMode(c, False, 0.0, t0, rng.choice([False, True]),
                                                     rng.choice([0.05, 100.0, -1.0]))
                if st == 0:
                    t = t0
            elif op == 4:
                st = lib.fmi3ExitInitializationMode(c)
            elif op == 5:
                st = lib.fmi3Terminate(c) if rng.random() < 0.3 else 0
            elif op == 6:
                st = lib.fmi3Reset(c)
                t = 0.0
            elif op == 7:
                st = (lib.fmi3EnterConfigurationMode if rng.random() < 0.5 else lib.fmi3ExitConfigurationMode)(c)
            elif op == 8:
                s = ctypes.c_void_p()
                st = lib.fmi3GetFMUState(c, ctypes.byref(s))
                if st == 0:
                    states.append((s, t))
            elif op == 9 and states:
                s, ts = rng.choice(states)
                st = lib.fmi3SetFMUState(c, s)
                if st == 0:
                    t = ts
            elif op == 10 and states:
                s, ts = rng.choice(states)
                size = ctypes.c_size_t()
                st = lib.fmi3SerializedFMUStateSize(c, s, ctypes.byref(size))
                buf = (ctypes.c_uint8 * max(1, size.value))()
                st = st or lib.fmi3SerializeFMUState(c, s, buf, size.value)
                if st == 0:
                    raw = bytearray(bytes(buf))
                    if rng.random() < 0.5 and raw:  # corrupt or truncate
                        raw = raw[:rng.randrange(len(raw))] if rng.random() < 0.5 else \
                            raw[:10] + bytes([raw[10] ^ 1]) + raw[11:]
                    data = (ctypes.c_uint8 * max(1, len(raw))).from_buffer_copy(bytes(raw) or b"\0")
                    out = ctypes.c_void_p()
                    st = lib.fmi3DeserializeFMUState(c, data, len(raw), ctypes.byref(out))
                    if st == 0:
                        states.append((out, ts))
            elif op == 11 and states:
                s, _ = states.pop(rng.randrange(len(states)))
                st = lib.fmi3FreeFMUState(c, ctypes.byref(s))
            elif op == 12:
                st = lib.fmi3GetFloat64(c, None, 0, None, 0)  # nothing asked: fmi3OK
            statuses[st] = statuses.get(st, 0) + 1
            if st not in (0, 3):
                print(f"status {st} (accepted: 0 or 3)")
                return 1
            if st == 3 and not any(s == 3 for s in messages[before:]):
                print(f"fmi3Error without a logged message (op {op})")
                return 1
        for s, _ in states:
            lib.fmi3FreeFMUState(c, ctypes.byref(s))
        fmu.freeInstance()
    print(f"{calls} calls: {statuses.get(0, 0)} fmi3OK, {statuses.get(3, 0)} fmi3Error, no other status, no crash")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3])))
