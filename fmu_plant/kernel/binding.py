"""Building and loading the C kernel (pipe_kernel.c) and its ctypes binding.

``compile_library(out_dir)`` runs the system C compiler (``$CC``, default ``cc``) as
``cc -std=c99 -O2 -fPIC -shared pipe_kernel.c -lm``. ``library()`` returns the loaded kernel: from
``$PIPE_COSIM_KERNEL_LIBRARY`` if set, else a prebuilt library next to this module (what ``pipe-cosim
build`` bundles into the plant FMU), else from a per-user cache directory keyed by a hash of the sources
and the compiler command (built on first use). Without a compiler it returns None and
``unavailable_reason()`` says why; callers then use the numpy model, which stays the reference.

``KernelModel`` packs a ``PipeModel`` into ``pk_model`` once and offers the residual, its Jacobians,
the mass matrix and the outputs with ``PipeModel``'s signatures (used by the tests and the integrator).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import weakref
from ctypes import POINTER, c_char_p, c_double, c_int, c_long, c_size_t
from pathlib import Path

import numpy as np

from . import tensors

HERE = Path(__file__).resolve().parent
SOURCES = (HERE / "pipe_kernel.c", HERE / "pipe_kernel.h")
MAX_MODES = 20
MAX_DOF = 2 * MAX_MODES
NCH = 2
MSG_LEN = 256
PK_OK, PK_EINPUT, PK_EDIVERGED = 0, 1, 2
PROFILES = {"smooth": 0, "ramp": 1, "constant": 2}
LIBRARY_ENV = "PIPE_COSIM_KERNEL_LIBRARY"
CACHE_ENV = "PIPE_COSIM_CACHE"


class KernelUnavailable(RuntimeError):
    """The C kernel cannot be built or loaded (no compiler, compile error, bad library)."""


# -- ctypes mirrors of pipe_kernel.h ---------------------------------------------------------------------
class PkModel(ctypes.Structure):
    _fields_ = [("n", c_int), ("n_terms", c_int), ("terms", POINTER(c_int)), ("n_mono", c_int),
                ("mono", POINTER(c_int)), ("n_coef", c_int), ("coef", POINTER(c_double)),
                ("K_pea", POINTER(c_double)), ("P_tip", POINTER(c_double)), ("G_tip", POINTER(c_double)),
                ("L", c_double), ("capacitance", c_double), ("U", c_double), ("damping_beta", c_double),
                ("v_max", c_double)]


class PkInputs(ctypes.Structure):
    _fields_ = [("Omega", c_double), ("Omega_dot", c_double), ("U", c_double), ("U_dot", c_double),
                ("F_tip", c_double), ("v_a", c_double * NCH)]


class PkHub(ctypes.Structure):
    _fields_ = [("profile", c_int), ("omega", c_double), ("t_spinup", c_double)]


class PkNewmark(ctypes.Structure):
    _fields_ = [("beta", c_double), ("gamma", c_double), ("rtol", c_double), ("atol", c_double),
                ("max_iter", c_int), ("t", c_double), ("q", c_double * MAX_DOF), ("qd", c_double * MAX_DOF),
                ("qdd", c_double * MAX_DOF), ("v_a", c_double * NCH), ("has_tangent", c_int),
                ("tangent_h", c_double), ("slow_steps", c_int),
                ("damping_part", c_double * (MAX_DOF * MAX_DOF)), ("newton_iterations", c_long),
                ("tangent_updates", c_long)]


_DP = POINTER(c_double)
_SIGNATURES = {
    "pk_version": (c_int, []),
    "pk_check_model": (c_int, [POINTER(PkModel), c_char_p, c_size_t]),
    "pk_residual": (None, [POINTER(PkModel), _DP, _DP, _DP, POINTER(PkInputs), _DP]),
    "pk_jacobians": (None, [POINTER(PkModel), _DP, _DP, _DP, POINTER(PkInputs), _DP, _DP, _DP]),
    "pk_tangent": (None, [POINTER(PkModel), _DP, _DP, _DP, POINTER(PkInputs), c_double, c_double, c_double, _DP]),
    "pk_mass_matrix": (None, [POINTER(PkModel), _DP, _DP]),
    "pk_hub_torque": (c_double, [POINTER(PkModel), _DP, _DP, _DP, POINTER(PkInputs)]),
    "pk_tip_lateral": (c_double, [POINTER(PkModel), _DP]),
    "pk_tip_axial": (c_double, [POINTER(PkModel), _DP]),
    "pk_sensor_voltages": (None, [POINTER(PkModel), _DP, _DP]),
    "pk_hub_check": (c_int, [POINTER(PkHub), c_char_p, c_size_t]),
    "pk_hub_motion": (None, [POINTER(PkHub), c_double, c_int, _DP, _DP, _DP]),
    "pk_hub_breakpoints": (c_int, [POINTER(PkHub), _DP]),
    "pk_newmark_init": (None, [POINTER(PkModel), POINTER(PkNewmark), c_double, _DP, _DP]),
    "pk_consistent_acceleration": (c_int, [POINTER(PkModel), _DP, _DP, POINTER(PkInputs), _DP, c_char_p,
                                           c_size_t]),
    "pk_newmark_restart": (c_int, [POINTER(PkModel), POINTER(PkNewmark), POINTER(PkInputs), c_char_p, c_size_t]),
    "pk_newmark_substep": (c_int, [POINTER(PkModel), POINTER(PkNewmark), c_double, POINTER(PkInputs),
                                   POINTER(PkInputs), c_char_p, c_size_t]),
    "pk_newmark_step": (c_int, [POINTER(PkModel), POINTER(PkHub), POINTER(PkNewmark), c_double,
                                POINTER(PkInputs), c_char_p, c_size_t]),
    "pk_newmark_advance": (c_int, [POINTER(PkModel), POINTER(PkHub), POINTER(PkNewmark), c_double, c_double,
                                   POINTER(PkInputs), c_char_p, c_size_t]),
}


# -- building ------------------------------------------------------------------------------------------
def compiler_command() -> list[str]:
    """The C compiler command: ``$CC`` (split like a shell word list) or ``cc``."""
    return shlex.split(os.environ.get("CC", "") or "cc")


def library_name() -> str:
    if sys.platform == "win32":
        return "pipe_kernel.dll"
    return "libpipe_kernel.dylib" if sys.platform == "darwin" else "libpipe_kernel.so"


def source_hash(cc: list[str] | None = None) -> str:
    """Hash of the kernel sources, the compiler command and the platform (the cache key)."""
    h = hashlib.sha256()
    for path in SOURCES:
        try:
            h.update(path.read_bytes())
        except OSError as exc:
            raise KernelUnavailable(f"the kernel sources cannot be read: {exc}") from exc
    h.update(repr((cc or compiler_command(), sys.platform, sys.maxsize)).encode())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """Per-user cache: ``$PIPE_COSIM_CACHE``, else ``$XDG_CACHE_HOME/pipe-cosim``, else ~/.cache/pipe-cosim."""
    base = os.environ.get(CACHE_ENV)
    if base:
        return Path(base)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "pipe-cosim"


def compile_library(out_dir: str | os.PathLike | None = None, cc: list[str] | None = None) -> Path:
    """Compile the kernel into ``out_dir`` (default: the cache directory, keyed by ``source_hash``).

    Returns the library path (reused if it already exists in the cache). Raises ``KernelUnavailable``
    with the reason if no compiler exists or compiling fails.
    """
    cc = list(cc) if cc else compiler_command()
    if not SOURCES[0].is_file():
        raise KernelUnavailable(f"the kernel sources are not at {SOURCES[0]}")
    if out_dir is None:
        target_dir = cache_dir() / f"kernel-{source_hash(cc)}"
        target = target_dir / library_name()
        if target.is_file():
            return target
    else:
        target_dir = Path(out_dir)
        target = target_dir / library_name()
    exe = shutil.which(cc[0])
    if exe is None:
        raise KernelUnavailable(f"no C compiler: {cc[0]!r} not found (set CC to a C compiler to build the kernel)")
    target_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".build-", suffix=target.suffix, dir=target_dir)
    os.close(fd)
    cmd = [*cc, "-std=c99", "-O2", "-fPIC", "-shared", "-o", tmp, str(SOURCES[0]), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if proc.returncode != 0:
            raise KernelUnavailable(f"compiling the kernel failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
        os.replace(tmp, target)  # atomic: concurrent builders never see a half-written library
    except (OSError, subprocess.SubprocessError) as exc:
        raise KernelUnavailable(f"compiling the kernel failed ({' '.join(cmd)}): {exc}") from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def load_library(path: str | os.PathLike) -> ctypes.CDLL:
    """Load a built kernel and declare its functions; ``KernelUnavailable`` if it is not a kernel."""
    try:
        lib = ctypes.CDLL(str(path))
        for name, (res, args) in _SIGNATURES.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
    except (OSError, AttributeError) as exc:
        raise KernelUnavailable(f"cannot load the kernel library {path}: {exc}") from exc
    if lib.pk_version() != 1:
        raise KernelUnavailable(f"kernel library {path} has version {lib.pk_version()}, expected 1")
    return lib


_lock = threading.Lock()
_state: dict = {"lib": None, "error": None, "tried": False}


def library() -> ctypes.CDLL | None:
    """The kernel for this process (loaded once): ``$PIPE_COSIM_KERNEL_LIBRARY``, else compiled and cached.
    None if unavailable; ``unavailable_reason()`` says why."""
    if _state["tried"]:
        return _state["lib"]
    with _lock:
        if not _state["tried"]:
            errors = []
            explicit = os.environ.get(LIBRARY_ENV)
            bundled = HERE / library_name()
            candidates = [explicit] if explicit else ([bundled] if bundled.is_file() else [])
            for path in candidates:
                try:
                    _state["lib"] = load_library(path)
                    break
                except KernelUnavailable as exc:
                    errors.append(str(exc))
            if _state["lib"] is None and not explicit:
                try:
                    _state["lib"] = load_library(compile_library())
                except (KernelUnavailable, OSError) as exc:  # OSError: e.g. an unwritable cache directory
                    errors.append(str(exc))
            _state["error"] = "; ".join(errors) if _state["lib"] is None else None
            _state["tried"] = True
    return _state["lib"]


def preload_bundled() -> None:
    """Load a library bundled next to this module now. Inside an FMU this module is imported when the first
    instance is made, while its extraction folder exists; an importer may delete that folder when the instance
    is freed while the module stays imported for the next instance (same package name), which would then find
    neither the library nor the sources."""
    if not _state["tried"] and not os.environ.get(LIBRARY_ENV) and (HERE / library_name()).is_file():
        library()


def unavailable_reason() -> str | None:
    """Why ``library()`` returned None (None if it is loaded or was not tried)."""
    return _state["error"]


def reset() -> None:
    """Forget the loaded kernel (the next ``library()`` looks again; for tests)."""
    with _lock:
        _state.update(lib=None, error=None, tried=False)


# -- model data -----------------------------------------------------------------------------------------
def _ptr(a: np.ndarray, ctype):
    return a.ctypes.data_as(POINTER(ctype))


class KernelModel:
    """A ``PipeModel`` packed for the kernel: ``pk_model`` plus the arrays it points to (kept alive)."""

    def __init__(self, model, lib: ctypes.CDLL):
        if model.n > MAX_MODES:
            raise KernelUnavailable(f"n = {model.n} modes exceed the kernel's limit of {MAX_MODES}")
        self.lib = lib  # no reference to the model: kernel_model caches by a weak key
        self.data = d = tensors.kernel_data(model)
        self._arrays = (np.ascontiguousarray(d.terms, np.int32), np.ascontiguousarray(d.mono, np.int32),
                        np.ascontiguousarray(d.coef, float), d.K_pea, d.P_tip, d.G_tip)
        terms, mono, coef, K_pea, P_tip, G_tip = self._arrays
        self.struct = PkModel(d.n, len(terms), _ptr(terms, c_int), len(mono), _ptr(mono, c_int), coef.size,
                              _ptr(coef, c_double), _ptr(K_pea, c_double), _ptr(P_tip, c_double),
                              _ptr(G_tip, c_double), d.L, d.capacitance, d.U, d.damping_beta, d.v_max)
        self.ref = ctypes.byref(self.struct)
        # pk_newmark_step without argtypes, from a second handle of the same library: the integrator passes
        # ready-made ctypes objects of the declared types, so no per-argument conversion runs
        self.fast_step = ctypes.CDLL(lib._name).pk_newmark_step
        self.fast_step.restype = c_int
        msg = ctypes.create_string_buffer(MSG_LEN)
        if lib.pk_check_model(self.ref, msg, MSG_LEN) != PK_OK:
            raise KernelUnavailable(msg.value.decode())
        self.ndof = 2 * d.n
        p = model.params
        # a driven hub ("input") is stepped with pk_newmark_substep; the profile is then unused
        self.hub = PkHub(PROFILES.get(p.spinup_profile, PROFILES["constant"]), p.omega, p.t_spinup)
        self.hub_ref = ctypes.byref(self.hub)
        self._buf = np.zeros((3, MAX_DOF))
        self._bp = tuple(_ptr(self._buf[k], c_double) for k in range(3))
        self._out = np.zeros(MAX_DOF)
        self._out_p = _ptr(self._out, c_double)
        self._inp = PkInputs()
        self._inp_ref = ctypes.byref(self._inp)

    def inputs(self, Omega, Omega_dot, v_a=None, U=None, U_dot=0.0, F_tip=0.0) -> PkInputs:
        v = (0.0, 0.0) if v_a is None else tuple(float(x) for x in v_a)
        return PkInputs(Omega, Omega_dot, self.data.U if U is None else U, U_dot, F_tip, (c_double * NCH)(*v))

    # -- the PipeModel signatures. Arguments are copied into staging buffers whose pointers are made once
    # (a ctypes pointer per call costs more than the C work), so one KernelModel serves one thread at a time.
    def _stage(self, q, qd=None, qdd=None, Omega=0.0, Omega_dot=0.0, v_a=None, U=None, U_dot=0.0, F_tip=0.0):
        m = self.ndof
        self._buf[0, :m] = q
        if qd is not None:
            self._buf[1, :m] = qd
            self._buf[2, :m] = qdd
        inp = self._inp
        inp.Omega, inp.Omega_dot, inp.U, inp.U_dot, inp.F_tip = (
            Omega, Omega_dot, self.data.U if U is None else U, U_dot, F_tip)
        if v_a is None:
            inp.v_a[0] = inp.v_a[1] = 0.0
        else:
            inp.v_a[0], inp.v_a[1] = v_a
        return self._bp

    def residual(self, q, qd, qdd, Omega, Omega_dot, v_a=None, U=None, U_dot=0.0, F_tip=0.0) -> np.ndarray:
        pq, pqd, pqdd = self._stage(q, qd, qdd, Omega, Omega_dot, v_a, U, U_dot, F_tip)
        self.lib.pk_residual(self.ref, pq, pqd, pqdd, self._inp_ref, self._out_p)
        return self._out[:self.ndof].copy()

    def jacobians(self, q, qd, qdd, Omega, Omega_dot, v_a=None, U=None, U_dot=0.0, F_tip=0.0):
        pq, pqd, pqdd = self._stage(q, qd, qdd, Omega, Omega_dot, v_a, U, U_dot, F_tip)
        J = [np.empty((self.ndof, self.ndof)) for _ in range(3)]
        self.lib.pk_jacobians(self.ref, pq, pqd, pqdd, self._inp_ref, *[_ptr(j, c_double) for j in J])
        return tuple(J)

    def newmark_tangent(self, q, qd, qdd, Omega, Omega_dot, v_a, beta_h2, gamma_h, U=None, U_dot=0.0, F_tip=0.0):
        pq, pqd, pqdd = self._stage(q, qd, qdd, Omega, Omega_dot, v_a, U, U_dot, F_tip)
        T = np.empty((self.ndof, self.ndof))
        self.lib.pk_tangent(self.ref, pq, pqd, pqdd, self._inp_ref, beta_h2, gamma_h, 1.0, _ptr(T, c_double))
        return T

    def mass_matrix(self, q) -> np.ndarray:
        M = np.empty((self.ndof, self.ndof))
        self.lib.pk_mass_matrix(self.ref, self._stage(q)[0], _ptr(M, c_double))
        return M

    def hub_torque(self, q, qd, qdd, Omega, Omega_dot, U=None, U_dot=0.0, F_tip=0.0) -> float:
        pq, pqd, pqdd = self._stage(q, qd, qdd, Omega, Omega_dot, None, U, U_dot, F_tip)
        return self.lib.pk_hub_torque(self.ref, pq, pqd, pqdd, self._inp_ref)

    def tip_lateral(self, q) -> float:
        return self.lib.pk_tip_lateral(self.ref, self._stage(q)[0])

    def tip_axial(self, q) -> float:
        return self.lib.pk_tip_axial(self.ref, self._stage(q)[0])

    def sensor_voltages(self, q) -> np.ndarray:
        self.lib.pk_sensor_voltages(self.ref, self._stage(q)[0], self._out_p)
        return self._out[:NCH].copy()

    def hub_motion(self, t: float, left: bool = False) -> tuple[float, float, float]:
        th, om, omd = c_double(), c_double(), c_double()
        self.lib.pk_hub_motion(self.hub_ref, t, int(left), ctypes.byref(th), ctypes.byref(om), ctypes.byref(omd))
        return th.value, om.value, omd.value


_models: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def kernel_model(model, lib: ctypes.CDLL | None = None) -> KernelModel:
    """The packed kernel model of ``model`` (built once per PipeModel and library)."""
    lib = lib or library()
    if lib is None:
        raise KernelUnavailable(unavailable_reason() or "the kernel library is not loaded")
    km = _models.get(model)
    if km is None or km.lib is not lib:
        km = _models[model] = KernelModel(model, lib)
    return km
