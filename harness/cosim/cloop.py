"""The master's Jacobi loop in C (``cosim_loop.c``) for native FMUs: the calls of ``MasterAlgorithm._run_raw``
without the Python/ctypes overhead of each (about a third of a native pair's step).

``library()`` compiles ``cosim_loop.c`` once per machine with the system C compiler (``$CC``, else ``cc``/``gcc``;
``-O2 -std=c99 -ffp-contract=off``) into the per-user cache (``$PIPE_COSIM_CACHE``, else
``$XDG_CACHE_HOME/pipe-cosim``, else ``~/.cache/pipe-cosim``), keyed by a hash of the source and the command, and
loads it; None without a compiler (the Python loop runs; ``unavailable()`` says why). ``run`` is used by the
master only when every FMU is a native C FMU of this project (no Python runs inside a step) and nothing needs a
Python call per step (no progress bar, no time tables).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import shutil
import subprocess
import uuid
from ctypes import POINTER, c_double, c_int, c_long, c_size_t, c_void_p
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "cosim_loop.c"
FLAGS = ("-O2", "-std=c99", "-ffp-contract=off", "-fPIC", "-shared")
_STATE: dict = {}  # "lib": the loaded library or None, "why": the reason there is none


class PcCall(ctypes.Structure):
    _fields_ = [("fn", c_void_p), ("component", c_void_p), ("vr", c_void_p), ("nvr", c_size_t),
                ("values", c_void_p)]


def _cache_dir() -> Path:
    base = os.environ.get("PIPE_COSIM_CACHE")
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pipe-cosim"


def library():
    """The loaded loop library, or None (``unavailable()``: why)."""
    if "lib" in _STATE:
        return _STATE["lib"]
    _STATE["lib"], _STATE["why"] = None, ""
    cc = shlex.split(os.environ.get("CC", "")) or [shutil.which("cc") or shutil.which("gcc") or ""]
    if not cc[0] or not shutil.which(cc[0]):
        _STATE["why"] = "no C compiler (cc, gcc, $CC) for the C master loop"
        return None
    key = hashlib.sha256(SOURCE.read_bytes() + "\0".join([*cc, *FLAGS]).encode()).hexdigest()[:16]
    target = _cache_dir() / f"cosim-loop-{key}.so"
    try:
        if not target.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            part = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part")
            proc = subprocess.run([*cc, *FLAGS, str(SOURCE), "-o", str(part)], capture_output=True, text=True)
            if proc.returncode != 0:
                _STATE["why"] = f"compiling {SOURCE.name} failed: {proc.stderr.strip()[:500]}"
                part.unlink(missing_ok=True)
                return None
            os.replace(part, target)
        lib = ctypes.CDLL(str(target))
    except OSError as exc:
        _STATE["why"] = f"the C master loop cannot be built or loaded ({exc})"
        return None
    lib.pc_run.restype = c_int
    lib.pc_run.argtypes = [POINTER(PcCall), c_size_t, POINTER(PcCall), c_size_t, POINTER(PcCall), c_size_t,
                           POINTER(c_size_t), c_void_p, c_size_t, POINTER(c_size_t), c_double, c_double, c_long,
                           c_long, POINTER(c_long), POINTER(c_long)]
    _STATE["lib"] = lib
    return lib


def unavailable() -> str:
    return _STATE.get("why", "")


def _call(fn, args) -> PcCall:
    """A PcCall of a ctypes FMI function and its (component, vr array, n, values array) arguments."""
    component, vrs, n, values = args
    comp = component.value if isinstance(component, c_void_p) else component
    return PcCall(ctypes.cast(fn, c_void_p).value, comp, ctypes.addressof(vrs), n, ctypes.addressof(values))


def run(lib, exchange, steps, recorder, t0: float, h: float, n_steps: int, every: int):
    """Run the loop; returns None, or (status, kind, index, k) of the failed call: kind "exchange", "step" or
    "record" with its index in that list."""
    ex = (PcCall * max(len(exchange), 1))(*[_call(fn, args) for fn, args, _, _ in exchange])
    st = (PcCall * len(steps))(*[PcCall(ctypes.cast(fn, c_void_p).value,
                                        comp.value if isinstance(comp, c_void_p) else comp, None, 0, None)
                                 for fn, comp, _ in steps])
    records, offsets, data, row_len = [], [], None, 0
    n_rows = c_size_t(0)
    if recorder is not None:
        sources = recorder.raw_sources()
        recorder.reserve(n_steps // every + 2)
        records = [_call(fn, args) for fn, args, _, _ in sources]
        offsets = [start for _, _, _, start in sources]
        data, row_len = recorder.row_pointer(), recorder.row_length
        n_rows.value = recorder.rows
    rec = (PcCall * max(len(records), 1))(*records)
    off = (c_size_t * max(len(offsets), 1))(*offsets)
    failed_step, failed_call = c_long(-1), c_long(-1)
    status = lib.pc_run(ex, len(exchange), st, len(steps), rec, len(records), off, data, row_len,
                        ctypes.byref(n_rows), t0, h, n_steps, every, ctypes.byref(failed_step),
                        ctypes.byref(failed_call))
    if recorder is not None:
        recorder.rows = n_rows.value
    if not status:
        return None
    i = failed_call.value
    if i < len(exchange):
        return status, "exchange", i, failed_step.value
    if i < len(exchange) + len(steps):
        return status, "step", i - len(exchange), failed_step.value
    return status, "record", i - len(exchange) - len(steps), failed_step.value
