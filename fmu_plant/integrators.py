"""Time integrators behind one interface (after scipy.integrate.OdeSolver): ``step(h, v_a)`` advances
the state by h with the actuator voltages held constant (zero-order hold) over the step.

- ``NewmarkIntegrator``: Newmark-beta, average acceleration (beta = 1/4, gamma = 1/2) as in the seed,
  second order and unconditionally stable for linear systems; the nonlinear terms are resolved by
  Newton iterations on the acceleration with an exact (complex-step) tangent that is reused while it
  keeps converging fast (docs/model.md, "Integrator").
- ``ScipyReference``: adaptive scipy ``solve_ivp`` on the first-order form, for verification.
"""
from __future__ import annotations

import copy
import math

import numpy as np
from scipy.integrate import solve_ivp

from .errors import DivergenceError, InputError
from .model import PipeModel

_EPS = float(np.finfo(float).eps)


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

    def __init__(self, model, t0=0.0, q0=None, qd0=None, beta=0.25, gamma=0.5,
                 rtol=1e-10, atol=1e-15, max_iter=25):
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


INTEGRATORS = {"newmark": NewmarkIntegrator, "scipy": ScipyReference}
