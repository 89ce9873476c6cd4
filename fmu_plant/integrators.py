"""Time integrators behind one interface (after scipy.integrate.OdeSolver): ``step(h, v_a)`` advances
the state by h with the actuator voltages held constant (zero-order hold) over the step.

- ``NewmarkIntegrator``: Newmark-beta, average acceleration (beta = 1/4, gamma = 1/2) as in the seed,
  second order and unconditionally stable for linear systems; the nonlinear terms are resolved by
  Newton iterations on the acceleration with an exact (complex-step) tangent that is reused while it
  keeps converging fast (docs/model.md, "Integrator").
- ``ScipyReference``: adaptive scipy ``solve_ivp`` on the first-order form, for verification.

``NewmarkIntegrator(..., backend="auto" | "numpy" | "c")``: "c" runs the same algorithm in the compiled
kernel (fmu_plant/kernel, ``KernelNewmarkIntegrator``), "numpy" in ``PipeModel``; "auto" (default, or
``$PIPE_COSIM_BACKEND``) uses the kernel when it can be built or loaded and numpy otherwise (with one
warning saying why). Both keep the same state (``get_state``/``set_state`` dicts are interchangeable).
"""
from __future__ import annotations

import copy
import ctypes
import math
import os
import warnings

import numpy as np
from scipy.integrate import solve_ivp

from .errors import DivergenceError, InputError
from .kernel import binding as _kb
from .model import PipeModel

_EPS = float(np.finfo(float).eps)
_REALS = (float, int, np.floating)


class Integrator:
    """Common interface: state (t, q, qd, qdd), ``step``, ``get_state``/``set_state`` (deep copies)."""

    def __init__(self, model: PipeModel, t0: float = 0.0, q0=None, qd0=None):
        self.model = model
        m = model.ndof
        self.t = float(t0)
        self.q = np.zeros(m) if q0 is None else np.array(q0, dtype=float)
        self.qd = np.zeros(m) if qd0 is None else np.array(qd0, dtype=float)
        self.v_a = np.zeros(model.n_channels)
        self.qdd = self._consistent_acceleration(self.v_a)

    def _consistent_acceleration(self, v_a, left: bool = False):
        """qdd with R(q, qd, qdd) = 0 at the current time (hub right limit unless ``left``)."""
        hub = self.model.hub(self.t, left)
        zero = np.zeros(self.model.ndof)
        f = self.model.residual(self.q, self.qd, zero, hub.Omega, hub.Omega_dot, v_a, hub.U, hub.U_dot, hub.F_tip)
        return np.linalg.solve(self.model.mass_matrix(self.q), -f)

    def step(self, h: float, v_a=None) -> None:
        """Advance by h with v_a held (zero volts if None); stops at jumps of Omega_dot inside the step."""
        v = self._check_step(h, v_a)
        t_end = self.t + h
        snap = 1e-9 * h  # times this close to a breakpoint are taken as the breakpoint itself
        for tb in self.model.hub_breakpoints:
            if abs(self.t - tb) <= snap:
                self.t = tb
            elif abs(t_end - tb) <= snap:
                t_end = tb
            elif self.t < tb < t_end:
                self._step(tb - self.t, v)
                self.t = tb  # land exactly on the breakpoint
        self._step(t_end - self.t, v)
        self.t = t_end

    def _step(self, h: float, v: np.ndarray) -> None:
        raise NotImplementedError

    def advance(self, t_end: float, h_max: float, v_a=None) -> None:
        """Integrate to t_end in equal sub-steps no longer than h_max (voltages held constant)."""
        span = t_end - self.t
        if not np.isfinite(span) or span < 0:
            raise InputError(f"end time {t_end!r} is before the current time {self.t!r}")
        if span == 0:
            return
        k = max(1, int(np.ceil(span / h_max - 1e-9)))
        h = span / k
        for _ in range(k):
            self.step(h, v_a)

    def _check_step(self, h, v_a):
        if not (isinstance(h, (float, int, np.floating)) and math.isfinite(h) and h > 0):
            raise InputError(f"step size h = {h!r} is not accepted; accepted: a finite number > 0 s")
        return self.model._zero_v if v_a is None else self.model.check_voltages(v_a)

    def _check_state(self):
        q = self.q
        if not math.isfinite(q @ q + self.qd @ self.qd):
            raise DivergenceError(f"state became non-finite at t = {self.t:.6g} s")
        L = self.model.params.L
        stretch, lat = self.model._tip_rows @ q  # s(L), w2(L)
        q2 = q[self.model.n:]
        ax = stretch - 0.5 * (q2 @ self.model.G_tip @ q2)  # w1(L), seed Eq. 7
        if not (abs(lat) <= L and abs(ax) <= L):
            raise DivergenceError(
                f"deflection larger than the pipe at t = {self.t:.6g} s: tip_lateral = {lat:.4g} m, "
                f"tip_axial = {ax:.4g} m, L = {L:g} m")

    _STATE = ("t", "q", "qd", "qdd", "v_a")

    def get_state(self) -> dict:
        """Deep copy of everything a continuation depends on (restoring it gives bit-identical steps)."""
        return copy.deepcopy({k: getattr(self, k) for k in self._STATE})

    def set_state(self, state: dict) -> None:
        for k, v in copy.deepcopy(state).items():
            if k not in self._STATE:
                raise InputError(f"unknown integrator state entry {k!r}; accepted: {', '.join(self._STATE)}")
            setattr(self, k, v)

    def continue_on(self, model: PipeModel) -> None:
        """Carry the current motion over to a rebuilt model (e.g. after a tunable parameter changed):
        keep t, q, qd, the held voltages and the driven inputs, and make qdd consistent with the new model."""
        model.inputs = self.model.inputs
        self.model = model
        self.qdd = self._consistent_acceleration(self.v_a)


class NewmarkIntegrator(Integrator):
    """Newmark average-acceleration method with Newton iterations on the nonlinear terms.

    Each step solves R(q_pred + beta h^2 a, qd_pred + gamma h a, a) = 0 for the end-of-step
    acceleration a by Newton's method. The tangent dR/da = M(q) + gamma h C + beta h^2 K is
    M(q_pred) (exact, cheap, recomputed every step) plus the part gamma h C + beta h^2 K taken from an
    exact complex-step tangent that is refreshed when h changes, when the iteration contracts slowly,
    and after a few steps have needed a third iteration (the tangent ages as the hub speeds up). A
    step is accepted when the estimated remaining displacement error theta/(1 - theta) |dq_k| of the
    k-th correction (theta = |dq_k| / |dq_(k-1)|, k >= 2) is below ``atol * L + rtol * |q_(n+1) - q_n|``
    (Euclidean norms, atol = 1e-13, rtol = 1e-9: a small fraction of the step's own increment, far below
    the truncation error), or when the correction is at the round-off level of q (steady states).
    """

    backend = "numpy"

    def __new__(cls, model=None, *args, backend: str = "auto", **kwargs):
        if cls is NewmarkIntegrator and resolve_backend(backend, model) == "c":
            return super().__new__(KernelNewmarkIntegrator)
        return super().__new__(cls)

    def __init__(self, model, t0=0.0, q0=None, qd0=None, beta=0.25, gamma=0.5,
                 rtol=1e-10, atol=1e-15, max_iter=25, backend="auto"):
        super().__init__(model, t0, q0, qd0)
        self.beta, self.gamma = beta, gamma
        self.rtol = rtol
        self.atol = atol * model.params.L
        self.max_iter = max_iter
        self._damping_part = None  # gamma h C + beta h^2 K of the last exact tangent
        self._tangent_h = None
        self._slow_steps = 0  # steps that needed three or more iterations since the last refresh
        self._STATE = Integrator._STATE + ("_damping_part", "_tangent_h", "_slow_steps")
        self.newton_iterations = 0  # totals, for diagnostics
        self.tangent_updates = 0

    def continue_on(self, model: PipeModel) -> None:
        super().continue_on(model)
        self._damping_part = None  # the tangent belongs to the old model

    def _refresh_tangent(self, q, qd, a, hub, v, h):
        T = self.model.newmark_tangent(q, qd, a, hub.Omega, hub.Omega_dot, v, self.beta * h * h, self.gamma * h,
                                       hub.U, hub.U_dot, hub.F_tip)
        self._damping_part = T - self.model.mass_matrix(q)
        self._tangent_h = h
        self.tangent_updates += 1

    def _restart_if_inputs_jumped(self, v):
        """Keep qdd consistent with the forcing at the step start (second order with jumping inputs).

        The residual is linear in v_a and qdd, so a voltage jump dv changes the consistent acceleration
        by exactly -M(q)^-1 K_pea dv. At a jump of Omega_dot or another driven input (``model.hub_breakpoints``)
        the acceleration is recomputed.
        """
        model = self.model
        if self.t in model.hub_breakpoints:
            self.qdd = self._consistent_acceleration(v)
        elif (v != self.v_a).any():
            self.qdd = self.qdd - np.linalg.solve(model.mass_matrix(self.q), model.K_pea @ (v - self.v_a))
        self.v_a = v

    def _step(self, h, v):
        model = self.model
        self._restart_if_inputs_jumped(v)
        t1 = self.t + h
        hub = model.hub(t1, left=True)
        bh2, gh = self.beta * h * h, self.gamma * h
        q_pred = self.q + h * self.qd + (0.5 - self.beta) * h * h * self.qdd
        qd_pred = self.qd + (1.0 - self.gamma) * h * self.qdd
        a = self.qdd.copy()
        if self._damping_part is None or abs(h - self._tangent_h) > 1e-9 * h:  # not on round-off changes
            self._refresh_tangent(q_pred + bh2 * a, qd_pred + gh * a, a, hub, v, h)
        tangent_inv = np.linalg.inv(model.mass_matrix(q_pred + bh2 * a) + self._damping_part)
        prev = None  # size of the previous displacement correction in this step
        refreshed = False
        for iteration in range(1, self.max_iter + 1):
            q1 = q_pred + bh2 * a
            r = model.residual(q1, qd_pred + gh * a, a, hub.Omega, hub.Omega_dot, v, hub.U, hub.U_dot, hub.F_tip)
            da = tangent_inv @ r
            a = a - da
            self.newton_iterations += 1
            dq = bh2 * math.sqrt(da @ da)
            if not math.isfinite(dq):
                raise DivergenceError(f"Newton iteration produced a non-finite state in the step to t = {t1:.6g} s")
            inc = q1 - self.q
            tol = self.atol + self.rtol * math.sqrt(inc @ inc)
            # below the round-off of q itself no iteration can do better (steady states)
            if dq <= max(1e-3 * tol, 64 * _EPS * math.sqrt(q1 @ q1)):
                break
            if prev is not None:
                theta = dq / prev
                if theta < 0.5 and theta / (1.0 - theta) * dq <= tol:
                    break
                if theta > 1e-2 and not refreshed:  # slow: exact tangent at the current iterate
                    self._refresh_tangent(q_pred + bh2 * a, qd_pred + gh * a, a, hub, v, h)
                    tangent_inv = np.linalg.inv(model.mass_matrix(q_pred + bh2 * a) + self._damping_part)
                    refreshed, dq = True, None
            prev = dq
        else:
            raise DivergenceError(f"Newton iterations did not converge in the step to t = {t1:.6g} s "
                                  f"(last correction {dq:.3g} m, tolerance {tol:.3g} m)")
        if iteration >= 3:  # the C, K part of the tangent has aged (hub speed, deflection): refresh soon
            self._slow_steps += 1
            if self._slow_steps >= 8:
                self._damping_part, self._slow_steps = None, 0
        self.t = t1
        self.q = q_pred + bh2 * a
        self.qd = qd_pred + gh * a
        self.qdd = a
        self._check_state()


class ScipyReference(Integrator):
    """Adaptive reference integrator (scipy ``solve_ivp``) on y = [q, qd] behind the same interface."""

    def __init__(self, model, t0=0.0, q0=None, qd0=None, method="DOP853", rtol=1e-11, atol=1e-14):
        super().__init__(model, t0, q0, qd0)
        self.method, self.rtol, self.atol = method, rtol, atol

    def _rhs(self, t, y, v):
        m = self.model.ndof
        q, qd = y[:m], y[m:]
        hub = self.model.hub(t, left=t > self._t_start)  # inside (t_start, t_end]: left limit
        f = self.model.residual(q, qd, np.zeros(m), hub.Omega, hub.Omega_dot, v, hub.U, hub.U_dot, hub.F_tip)
        return np.concatenate([qd, np.linalg.solve(self.model.mass_matrix(q), -f)])

    def _step(self, h, v):
        y0 = np.concatenate([self.q, self.qd])
        self._t_start = self.t
        sol = solve_ivp(self._rhs, (self.t, self.t + h), y0, method=self.method, rtol=self.rtol,
                        atol=self.atol * self.model.params.L, args=(v,))
        if not sol.success:
            raise DivergenceError(f"reference integrator failed at t = {self.t:.6g} s: {sol.message}")
        m = self.model.ndof
        self.t = self.t + h
        self.q, self.qd = sol.y[:m, -1].copy(), sol.y[m:, -1].copy()
        self.v_a = v
        self.qdd = self._consistent_acceleration(v, left=True)
        self._check_state()


BACKENDS = ("auto", "numpy", "c")
BACKEND_ENV = "PIPE_COSIM_BACKEND"
_warned: set = set()


def resolve_backend(backend: str, model: PipeModel | None = None) -> str:
    """"numpy" or "c" for a requested backend (module docstring); "c" raises if the kernel is unavailable."""
    if backend not in BACKENDS:
        raise InputError(f"backend {backend!r} is not accepted; accepted: one of {', '.join(BACKENDS)}")
    if backend == "auto":
        backend = os.environ.get(BACKEND_ENV, "auto") or "auto"
        if backend not in BACKENDS:
            raise InputError(f"${BACKEND_ENV} = {backend!r} is not accepted; accepted: one of {', '.join(BACKENDS)}")
        if backend == "auto":
            if _kb.library() is None:
                reason = _kb.unavailable_reason()
                if reason not in _warned:
                    _warned.add(reason)
                    warnings.warn(f"pipe kernel unavailable, using the numpy model (slower): {reason}",
                                  RuntimeWarning, stacklevel=3)
                return "numpy"
            if model is not None and model.n > _kb.MAX_MODES:
                return "numpy"
            return "c"
    if backend == "c" and _kb.library() is None:
        raise _kb.KernelUnavailable(_kb.unavailable_reason() or "the kernel library is not loaded")
    return backend


class KernelNewmarkIntegrator(NewmarkIntegrator):
    """``NewmarkIntegrator`` run by the compiled kernel (pk_newmark_step): the same algorithm, predictor,
    tangent refresh rules, acceptance test, restarts and messages, so trajectories agree with the numpy
    backend to round-off. The state lives in a ``pk_newmark`` struct; q, qd, qdd, v_a read as copies."""

    backend = "c"

    def __init__(self, model, t0=0.0, q0=None, qd0=None, beta=0.25, gamma=0.5,
                 rtol=1e-10, atol=1e-15, max_iter=25, backend="c"):
        self._s = _kb.PkNewmark()
        self._sref = ctypes.byref(self._s)
        self._msg = ctypes.create_string_buffer(_kb.MSG_LEN)
        self._flow = _kb.PkInputs()
        self._flow_ref = ctypes.byref(self._flow)
        self._attach(model)
        m = model.ndof
        q0 = np.zeros(m) if q0 is None else np.array(q0, dtype=float)
        qd0 = np.zeros(m) if qd0 is None else np.array(qd0, dtype=float)
        if q0.shape != (m,) or qd0.shape != (m,):
            raise InputError(f"q0 and qd0 must have {m} entries; got {q0.size} and {qd0.size}")
        lib = self._lib
        lib.pk_newmark_init(self._km.ref, self._sref, float(t0), q0.ctypes.data_as(_kb._DP),
                            qd0.ctypes.data_as(_kb._DP))
        s = self._s
        s.beta, s.gamma, s.rtol, s.atol, s.max_iter = beta, gamma, rtol, atol * model.params.L, max_iter
        self._restart()
        self._STATE = Integrator._STATE + ("_damping_part", "_tangent_h", "_slow_steps")

    def _attach(self, model: PipeModel) -> None:
        self.model = model
        self._km = km = _kb.kernel_model(model)
        self._lib = km.lib
        self._c_substep = km.lib.pk_newmark_substep
        # the hot call without ctypes' per-argument conversions: prebuilt argument objects, h written in place
        self._c_step = km.fast_step
        self._h = ctypes.c_double(0.0)
        self._args = (km.ref, km.hub_ref, self._sref, self._h, self._flow_ref, self._msg, ctypes.c_size_t(_kb.MSG_LEN))
        self._seg = None
        n = model.ndof
        self._views = {k: np.ctypeslib.as_array(getattr(self._s, k))[:n] for k in ("q", "qd", "qdd")}
        self._views["v_a"] = np.ctypeslib.as_array(self._s.v_a)
        self._dp = np.ctypeslib.as_array(self._s.damping_part)[:n * n].reshape(n, n)

    def _restart(self) -> None:
        """qdd consistent with the model at t (hub right limit) and the held voltages; tangent dropped."""
        km, s = self._km, self._s
        inp = self._inputs(self.model.hub(s.t), s.v_a)
        self._check(self._lib.pk_newmark_restart(km.ref, self._sref, ctypes.byref(inp), self._msg, _kb.MSG_LEN))

    @staticmethod
    def _inputs(hub, v_a) -> "_kb.PkInputs":
        return _kb.PkInputs(hub.Omega, hub.Omega_dot, hub.U, hub.U_dot, hub.F_tip, (ctypes.c_double * 2)(*v_a))

    def _check(self, rc: int, v=None) -> None:
        if rc == _kb.PK_OK:
            return
        text = self._msg.value.decode()
        if rc == _kb.PK_EINPUT:
            if v is not None:
                self.model.check_voltages(v)  # the numpy model's own message
            raise InputError(text)
        raise DivergenceError(text)

    # -- state as attributes (copies) -------------------------------------------------------------------
    t = property(lambda self: self._s.t, lambda self, v: setattr(self._s, "t", float(v)))
    q = property(lambda self: self._views["q"].copy(), lambda self, v: self._set("q", v))
    qd = property(lambda self: self._views["qd"].copy(), lambda self, v: self._set("qd", v))
    qdd = property(lambda self: self._views["qdd"].copy(), lambda self, v: self._set("qdd", v))
    v_a = property(lambda self: self._views["v_a"].copy(), lambda self, v: self._set("v_a", v))
    kernel_model = property(lambda self: self._km, doc="the packed model (fmu_plant.kernel.binding.KernelModel)")
    newton_iterations = property(lambda self: self._s.newton_iterations)
    tangent_updates = property(lambda self: self._s.tangent_updates)
    beta = property(lambda self: self._s.beta)
    gamma = property(lambda self: self._s.gamma)
    rtol = property(lambda self: self._s.rtol)
    atol = property(lambda self: self._s.atol)
    max_iter = property(lambda self: self._s.max_iter)

    def _set(self, name, value) -> None:
        view = self._views[name]
        value = np.asarray(value, dtype=float)
        if value.shape != view.shape:
            raise InputError(f"{name} must have {view.size} entries; got {value.size}")
        view[:] = value

    def get_state(self) -> dict:
        s = self._s
        return {"t": s.t, "q": self.q, "qd": self.qd, "qdd": self.qdd, "v_a": self.v_a,
                "_damping_part": self._dp.copy() if s.has_tangent else None,
                "_tangent_h": s.tangent_h if s.tangent_h != 0.0 else None, "_slow_steps": s.slow_steps}

    def set_state(self, state: dict) -> None:
        s = self._s
        for k, v in state.items():
            if k not in self._STATE:
                raise InputError(f"unknown integrator state entry {k!r}; accepted: {', '.join(self._STATE)}")
            if k == "_damping_part":
                s.has_tangent = v is not None
                if v is not None:
                    self._dp[:] = v
            elif k == "_tangent_h":
                s.tangent_h = 0.0 if v is None else float(v)
            elif k == "_slow_steps":
                s.slow_steps = int(v)
            else:
                setattr(self, k, v)

    def continue_on(self, model: PipeModel) -> None:
        model.inputs = self.model.inputs  # keep the driven inputs, as Integrator.continue_on
        self._attach(model)
        self._restart()

    # -- stepping ------------------------------------------------------------------------------------------
    def step(self, h: float, v_a=None) -> None:
        if not (isinstance(h, _REALS) and 0 < h < math.inf):
            raise InputError(f"step size h = {h!r} is not accepted; accepted: a finite number > 0 s")
        flow = self._flow
        fv = flow.v_a
        if v_a is None:
            fv[0] = fv[1] = 0.0
        else:
            v = v_a if isinstance(v_a, np.ndarray) and v_a.shape == (2,) else np.asarray(v_a, float).reshape(-1)
            if v.shape != (2,):
                self.model.check_voltages(v)  # raises with the entry count
            fv[0], fv[1] = v[0], v[1]
        model = self.model
        seg = model.inputs
        if model._hub_input or model._flow_input or seg.jumped:
            self._driven_step(h, model.check_voltages(np.array(fv)))
            return
        # prescribed hub and flow: the whole Integrator.step (breakpoints included) in C
        if seg is not self._seg:  # what PipeModel.hub returns then: U of the parameters, U_dot = 0, F_tip held
            flow.U, flow.U_dot, flow.F_tip = model._U, 0.0, seg.F_tip
            self._seg = seg
        self._h.value = h
        rc = self._c_step(*self._args)
        if rc:
            self._check(rc, None if v_a is None else v)

    def _driven_step(self, h: float, v) -> None:
        """Integrator.step with the hub and flow from ``PipeModel.hub`` (driven inputs, their breakpoints)."""
        model = self.model
        t_end = self.t + h
        snap = 1e-9 * h
        for tb in model.hub_breakpoints:
            if abs(self.t - tb) <= snap:
                self.t = tb
            elif abs(t_end - tb) <= snap:
                t_end = tb
            elif self.t < tb < t_end:
                self._substep(tb - self.t, v)
                self.t = tb
        self._substep(t_end - self.t, v)
        self.t = t_end

    def _substep(self, h: float, v) -> None:
        model, t = self.model, self.t
        start = ctypes.byref(self._inputs(model.hub(t), v)) if t in model.hub_breakpoints else None
        end = self._inputs(model.hub(t + h, left=True), v)
        rc = self._c_substep(self._km.ref, self._sref, h, start, ctypes.byref(end), self._msg, _kb.MSG_LEN)
        self._check(rc)

    def advance(self, t_end: float, h_max: float, v_a=None) -> None:
        span = t_end - self.t
        if not np.isfinite(span) or span < 0:
            raise InputError(f"end time {t_end!r} is before the current time {self.t!r}")
        if span == 0:
            return
        if not (isinstance(h_max, (float, int, np.floating)) and math.isfinite(h_max) and h_max > 0):
            return super().advance(t_end, h_max, v_a)  # the numpy path's errors
        k = max(1, int(np.ceil(span / h_max - 1e-9)))
        h = span / k
        for _ in range(k):
            self.step(h, v_a)

    def _step(self, h, v):
        raise NotImplementedError("the kernel integrator steps in C (pk_newmark_step)")


INTEGRATORS = {"newmark": NewmarkIntegrator, "scipy": ScipyReference}
