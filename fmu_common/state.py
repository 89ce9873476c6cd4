"""Bytes form of an FMU state (fmi2SerializeFMUstate / fmi2DeSerializeFMUstate).

Layout: ``MAGIC``, the FMU's GUID, a newline, then UTF-8 JSON. numpy arrays are stored as their raw
bytes (base64) with dtype and shape, Python floats as JSON numbers (``repr`` round-trips exactly), so
a decoded state is bit-identical to the encoded one. The FMI status shim checks the MAGIC + GUID
prefix before pythonfmu sees the bytes; ``decode`` never raises (pythonfmu would turn an exception
into fmi2Fatal): a bad payload becomes ``{"invalid": reason}``, which ``fmi2SetFMUstate`` rejects.
"""
from __future__ import annotations

import base64
import json

import numpy as np

MAGIC = b"pipe-cosim FMU state v1\n"  # same bytes as STATE_MAGIC in harness/packaging/native/fmi2_status_shim.c
FORMAT = 1


def _default(obj):
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"__ndarray__": base64.b64encode(a.tobytes()).decode("ascii"), "dtype": a.dtype.str,
                "shape": list(a.shape)}
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot serialize {type(obj).__name__} in an FMU state")


def _hook(d):
    if "__ndarray__" in d:
        raw = base64.b64decode(d["__ndarray__"])
        return np.frombuffer(raw, dtype=np.dtype(d["dtype"])).reshape(d["shape"]).copy()
    return d


def encode(state: dict) -> bytes:
    guid = str(state.get("guid", ""))
    return MAGIC + guid.encode("utf-8") + b"\n" + json.dumps(state, default=_default).encode("utf-8")


def decode(data: bytes) -> dict:
    try:
        data = bytes(data)
        if not data.startswith(MAGIC):
            return {"invalid": "the bytes do not start with the pipe-cosim state header"}
        head, sep, payload = data[len(MAGIC):].partition(b"\n")
        if not sep:
            return {"invalid": "the state header is truncated"}
        state = json.loads(payload.decode("utf-8"), object_hook=_hook)
        if not isinstance(state, dict) or state.get("format") != FORMAT:
            return {"invalid": f"unknown state format (accepted: format {FORMAT})"}
        if state.get("guid") != head.decode("utf-8"):
            return {"invalid": "the GUID in the state header and in the state differ"}
        return state
    except Exception as exc:  # never raise into pythonfmu
        return {"invalid": f"the state could not be decoded ({type(exc).__name__}: {exc})"}
