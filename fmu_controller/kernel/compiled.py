"""The control laws evaluated by the compiled C of the native controllers (issue 10, section 3).

``CompiledFeedforwardLaw``, ``CompiledSeedLaw`` and ``CompiledPDLaw`` are the numpy laws
(``fmu_controller.robust.FeedforwardAdaptiveRobustLaw``, ``fmu_controller.laws.AdaptiveRobustLaw``,
``PDLaw``) whose ``output`` and ``advance`` call the C ports of those laws (``binding``): the constructor,
every check of arguments and inputs (the same errors naming the same variables), ``reset``, ``get_state`` and
``set_state`` are the numpy law's own code; the law's state (t, t0, xi, mu_hat, eps, q_s_prev, v_qs_prev,
t_prev) lives in the C core struct and reads as copies through properties, so states are interchangeable
with the numpy law's. Voltages agree with the numpy law to round-off (the 6 x 6 solve is Gaussian elimination
instead of LAPACK's; tests/test_compiled_laws.py).

``make_law(cls, *args, backend="auto", **kwargs)`` builds the compiled law for a numpy law class when the
library for the law's n is available and ``backend`` (default ``$PIPE_COSIM_LAW_BACKEND``, else "auto")
allows it, else the numpy law, with a warning saying why (once per reason) when "auto" falls back.
"""
from __future__ import annotations

import ctypes
import functools
import os
import warnings
from ctypes import byref, c_double, c_int, c_void_p

import numpy as np

from ..laws import AdaptiveRobustLaw, ControlLawError, PDLaw, _actuator_matrix, _reject
from ..robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel
from . import binding as _b

__all__ = ["CompiledLaw", "CompiledFeedforwardLaw", "CompiledSeedLaw", "CompiledPDLaw", "make_law", "resolve_backend",
           "BACKENDS", "BACKEND_ENV"]

BACKENDS = ("auto", "numpy", "c")
BACKEND_ENV = "PIPE_COSIM_LAW_BACKEND"
_warned: set = set()


@functools.lru_cache(maxsize=None)
def _core_type(ndof: int):
    """ctypes mirror of adaptive_robust.c's Core (law = seed fields, then feedforward.h's FFState)."""
    class FFState(ctypes.Structure):
        _fields_ = [("t", c_double), ("t0", c_double), ("t_prev", c_double), ("xi", c_double),
                    ("mu_hat", c_double * 3), ("eps", c_double), ("has_prev", c_int),
                    ("q_s_prev", c_double * ndof), ("v_qs_prev", c_double * _b.N_CHANNELS)]

    class Core(ctypes.Structure):
        _fields_ = [("t", c_double), ("t0", c_double), ("mu_hat", c_double * 3), ("eps", c_double),
                    ("ff", FFState)]
    return Core


def _scalar(name):
    def get(self):
        return getattr(self._state, name)

    def set_(self, value):
        setattr(self._state, name, float(value))
    return property(get, set_, doc=f"{name} (in the C core)")


def _vector(name):
    def get(self):
        return np.array(getattr(self._state, name))

    def set_(self, value):
        getattr(self._state, name)[:] = np.asarray(value, dtype=float).tolist()
    return property(get, set_, doc=f"{name} (a copy of the C core's array; assign to change it)")


class _Compiled:
    """The C evaluation shared by the compiled laws: a block of doubles (``binding.Layout``) and a core."""

    _law_index = _b.LAW_FEEDFORWARD_OR_SEED

    def _open(self, ndof: int, library=None):
        """``_attach`` the given library, or the one for ndof / 2 modes (LawLibraryUnavailable if there is none)."""
        lib = library or _b.library(ndof // 2)
        if lib is None:
            raise _b.LawLibraryUnavailable(_b.unavailable_reason(ndof // 2) or "the law library is not loaded")
        self._attach(lib, ndof)

    def _attach(self, lib: "_b.LawLibrary", ndof: int):
        """Before the numpy constructor runs (its reset sets the state through the properties)."""
        self._lib = lib
        self._lay = lay = lib.layout
        if lay.ndof != ndof:
            raise ControlLawError(f"the law library is for {lay.ndof} coordinates, the law has {ndof}")
        self._block = np.zeros(lay.size)
        size = lib.core_size[self._law_index]
        core_type = _core_type(ndof)
        if self._law_index == _b.LAW_FEEDFORWARD_OR_SEED and ctypes.sizeof(core_type) != size:
            raise _b.LawLibraryUnavailable(f"the law library's core has {size} bytes, its mirror "
                                           f"{ctypes.sizeof(core_type)}: the library does not match this binding")
        self._core = core_type() if self._law_index == _b.LAW_FEEDFORWARD_OR_SEED else ctypes.create_string_buffer(
            max(size, 1))
        self._msg = ctypes.create_string_buffer(_b.MSG_LEN)
        self._t_arg, self._h_arg = c_double(), c_double()
        p_block = c_void_p(self._block.ctypes.data)
        k = c_int(self._law_index)
        self._out_args = (k, byref(self._core), p_block, self._msg)
        self._step_args = (k, byref(self._core), p_block, self._t_arg, self._h_arg, self._msg)
        self._va = lay.slots["v_a"]
        self._m = ndof

    def _put(self, name, value):
        self._block[self._lay.slots[name]] = np.ravel(np.asarray(value, dtype=float))

    def _stage(self, q, qd, hub=()):
        b, m = self._block, self._m
        b[:m] = q
        b[m:2 * m] = qd
        if hub:
            b[2 * m], b[2 * m + 1] = hub

    def _c_output(self):
        if self._lib.outputs(*self._out_args):
            raise np.linalg.LinAlgError(self._msg.value.decode(errors="replace"))
        return self._block[self._va].copy()

    def _c_advance(self, t_new: float, dt: float):
        self._t_arg.value, self._h_arg.value = self.t, dt
        if self._lib.step(*self._step_args):
            raise np.linalg.LinAlgError(self._msg.value.decode(errors="replace"))
        t_new = float(t_new)
        if self._state.t != t_new:  # t + (t_new - t) rounded off t_new (only when t_new > 2 t > 0)
            self._state.t = t_new


    # -- the FMU's path (fmu_controller/fmu.py): inputs already checked finite by the FMU, in the block's order
    def stage(self, values) -> None:
        """Put checked inputs [q1, q2, q1_dot, q2_dot(, Omega, Omega_dot)] (floats) into the block."""
        self._block[:len(values)] = values

    def staged_output(self) -> list:
        """``output`` for the staged inputs, as a list of floats."""
        if self._lib.outputs(*self._out_args):
            raise np.linalg.LinAlgError(self._msg.value.decode(errors="replace"))
        return self._block[self._va].tolist()

    def staged_advance(self, t_new: float) -> None:
        """``advance`` for the staged inputs."""
        self._c_advance(t_new, self._step_length(t_new))


class CompiledFeedforwardLaw(_Compiled, FeedforwardAdaptiveRobustLaw):
    """``FeedforwardAdaptiveRobustLaw`` evaluated by fmu_controller/native/feedforward.h (module docstring)."""

    def __init__(self, model, *args, library=None, **kwargs):
        if not isinstance(model, QuasiStaticModel):  # the numpy law's check, before the library is chosen
            _reject("model", model, "a QuasiStaticModel (fmu_controller.robust.nominal_quasi_static)")
        m = model.K_pea.shape[0]
        self._open(m, library)
        self._state = self._core.ff
        super().__init__(model, *args, **kwargs)
        for name, value in (("law", 1.0), ("feedforward", self.feedforward), ("v_max", self.v_max), ("U", 0.0),
                            ("piezo_stiffness", 0.0), ("slew", self.slew), ("k_I", self.k_I), ("k_leak", self.k_leak),
                            ("eps_min", self.eps_min), ("v_fb_max", self.v_fb_max), ("epsilon0", self.epsilon0),
                            ("K_epsilon", self.K_epsilon), ("K_D_dev", self.K_D), ("Lambda_dev", self.Lambda),
                            ("gamma", self.gamma), ("mu0", self.mu0), ("mu_max", self.mu_max),
                            ("QS_KPEA", self.model.K_pea), ("QS_TIP", self.model.tip), ("QS_PINV", self.K_pinv)):
            self._put(name, value)
        K = np.zeros((3, 4, m, m))
        K[0] = self.model.K  # the U^1 and U^2 coefficients stay 0 (binding docstring)
        P = np.zeros((3, 4, m))
        P[0] = self.model.P
        self._put("QS_K", K)
        self._put("QS_P", P)

    t, t0, t_prev, xi, eps = (_scalar(n) for n in ("t", "t0", "t_prev", "xi", "eps"))
    mu_hat, v_qs_prev = _vector("mu_hat"), _vector("v_qs_prev")

    @property
    def q_s_prev(self):
        """None before the first step, else a copy of q_s of the last step."""
        return np.array(self._state.q_s_prev) if self._state.has_prev else None

    @q_s_prev.setter
    def q_s_prev(self, value):
        self._state.has_prev = int(value is not None)
        self._state.q_s_prev[:] = [0.0] * self._m if value is None else np.asarray(value, dtype=float).tolist()

    def output(self, q, qd, Omega=0.0, Omega_dot=0.0) -> np.ndarray:
        q, qd, _ = self._inputs(q, qd)
        self._stage(q, qd, self._hub(Omega, Omega_dot))
        return self._c_output()

    def advance(self, t_new: float, q, qd, Omega=0.0, Omega_dot=0.0) -> None:
        dt = self._step_length(t_new)
        q, qd, _ = self._inputs(q, qd)
        self._stage(q, qd, self._hub(Omega, Omega_dot))
        self._c_advance(t_new, dt)


class CompiledSeedLaw(_Compiled, AdaptiveRobustLaw):
    """``AdaptiveRobustLaw`` (the seed's law) evaluated by fmu_controller/native/adaptive_robust.c (law = seed)."""

    def __init__(self, K_pea, *args, library=None, **kwargs):
        m = _actuator_matrix(K_pea).shape[0]  # the numpy law's check, before the library is chosen
        self._open(m, library)
        self._state = self._core
        super().__init__(K_pea, *args, **kwargs)
        for name, value in (("law", 2.0), ("v_max", self.v_max), ("piezo_stiffness", 0.0), ("K_D", self.K_D),
                            ("Lambda", self.Lambda), ("gamma", self.gamma), ("mu0", self.mu0),
                            ("epsilon0", self.epsilon0), ("K_epsilon", self.K_epsilon), ("K_PINV", self.K_pinv)):
            self._put(name, value)

    t, t0, eps = (_scalar(n) for n in ("t", "t0", "eps"))
    mu_hat = _vector("mu_hat")

    def output(self, q, qd) -> np.ndarray:
        q, qd, _ = self._inputs(q, qd)
        self._stage(q, qd)
        return self._c_output()

    def advance(self, t_new: float, q, qd) -> None:
        dt = self._step_length(t_new)
        q, qd, _ = self._inputs(q, qd)
        self._stage(q, qd)
        self._c_advance(t_new, dt)


class CompiledPDLaw(_Compiled, PDLaw):
    """``PDLaw`` evaluated by fmu_controller/native/pd.c (no internal state besides the time)."""

    _law_index = _b.LAW_PD

    def __init__(self, K_pea, *args, library=None, **kwargs):
        m = _actuator_matrix(K_pea).shape[0]  # the numpy law's check, before the library is chosen
        self._open(m, library)
        super().__init__(K_pea, *args, **kwargs)
        for name, value in (("v_max", self.v_max), ("piezo_stiffness", 0.0), ("kp", self.kp), ("kd", self.kd),
                            ("K_PINV", self.K_pinv)):
            self._put(name, value)

    def output(self, q, qd) -> np.ndarray:
        q, qd, _ = self._inputs(q, qd)
        self._stage(q, qd)
        return self._c_output()

    def staged_advance(self, t_new: float) -> None:
        self._step_length(t_new)  # no state but the time (PDLaw's advance is ControlLaw's)
        self.t = float(t_new)


CompiledLaw = _Compiled  # the common base: ``isinstance(law, CompiledLaw)`` tells a compiled law
COMPILED = {FeedforwardAdaptiveRobustLaw: CompiledFeedforwardLaw, AdaptiveRobustLaw: CompiledSeedLaw,
            PDLaw: CompiledPDLaw}


def resolve_backend(backend: str = "auto") -> str:
    """"auto", "numpy" or "c" after ``$PIPE_COSIM_LAW_BACKEND`` (read when ``backend`` is "auto")."""
    if backend not in BACKENDS:
        raise ControlLawError(f"backend {backend!r} is not accepted; accepted: one of {', '.join(BACKENDS)}")
    if backend == "auto":
        backend = os.environ.get(BACKEND_ENV, "auto") or "auto"
        if backend not in BACKENDS:
            raise ControlLawError(f"${BACKEND_ENV} = {backend!r} is not accepted; accepted: one of "
                                  f"{', '.join(BACKENDS)}")
    return backend


def make_law(cls, *args, backend: str = "auto", n_modes: int | None = None, **kwargs):
    """``cls(*args, **kwargs)`` evaluated in C when possible (module docstring); ``n_modes``: the law's n (the
    library to load), else taken from the first argument's actuator matrix."""
    backend = resolve_backend(backend)
    compiled = COMPILED.get(cls)
    if backend == "numpy" or compiled is None:
        return cls(*args, **kwargs)
    if n_modes is None:
        first = args[0] if args else kwargs.get("model", kwargs.get("K_pea"))
        if not isinstance(first, QuasiStaticModel):
            first = _actuator_matrix(first) if cls is not FeedforwardAdaptiveRobustLaw else None
        if first is None:  # not a nominal model: the numpy law's constructor names the argument
            return cls(*args, **kwargs)
        n_modes = (first.K_pea if isinstance(first, QuasiStaticModel) else first).shape[0] // 2
    lib = _b.library(n_modes)
    if lib is None:
        reason = _b.unavailable_reason(n_modes) or "the law library is not loaded"
        if backend == "c":
            raise _b.LawLibraryUnavailable(reason)
        if reason not in _warned:
            _warned.add(reason)
            warnings.warn(f"compiled control laws unavailable, using the numpy laws (slower): {reason}",
                          RuntimeWarning, stacklevel=2)
        return cls(*args, **kwargs)
    return compiled(*args, library=lib, **kwargs)
