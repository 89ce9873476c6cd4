"""The shipped default control law: the seed's adaptive-robust law on top of a quasi-static feedforward,
with integral action, anti-windup, a voltage budget and bounded adaptation (issue 12, section 1).

Inputs per communication step (held over the step): the plant's generalised coordinates ``q``, ``qd``
(2n each, in the basis of the controller's nominal model, which must be the plant's) and the hub's
``Omega`` (rad/s), ``Omega_dot`` (rad/s^2). Output: the actuator voltages ``v_a`` (N channels).
Sign convention as in ``fmu_controller.laws``: the plant is ``M qdd + f + K_pea v_a = 0``.

Nominal quasi-static model (``QuasiStaticModel``; the controller's own ``PipeModel``, linearised about
q = 0; R is polynomial in the hub motion, of degree 2 in Omega and 1 in Omega_dot with no product, so the
four-term forms below are exact for the linearised model)::

    K(Om, Omd) = K0 + Om K1 + Om^2 K2 + Omd K3     stiffness: elastic, centrifugal, flow, Euler (dR/dq at 0)
    P(Om, Omd) = P0 + Om P1 + Om^2 P2 + Omd P3     static load, P = -R(0, 0, 0; Om, Omd)
    K q = P - K_pea v                              static equilibrium under held voltages v
    q_P = K^-1 P,  Q_v = K^-1 K_pea                (one 2n x 2n solve with N + 1 right-hand sides)
    y_P = t^T q_P                                  passive quasi-static tip deflection (t: tip row of q2)
    b   = Q_v^T t                                  static tip deflection per volt, y = y_P - b^T v
    u   = b / (b^T b)                              least-norm voltage direction that moves the tip (V/m)

The law (per step; ``sat_c(x)`` clips channel-wise to [-c, c])::

    v_qs  = u (y_P + xi)                           feedforward of the hub motion + integral action,
            limited to v_qs,prev +- slew h         slew-rate limit (a fast ramp to v_max excites the first mode)
    q_s   = q_P - Q_v sat_vmax(v_qs)               quasi-static state under that voltage
    qd_s  = (q_s - q_s,prev) / h                   its rate (backward difference over the last step)
    e     = [q - q_s, qd - qd_s],  sigma = (qd - qd_s) + Lambda (q - q_s)     (seed Eq. 22, corrected)
    S     = [1, |e|, |e|^2],  beta = S mu_hat,  u0 = -(beta^2 / (eps + beta |sigma|)) sigma  (Eqs. 25-29)
    v_fb  = sat_vfb(pinv(K_pea) (K_D sigma - u0))  the seed's feedback, on the deviation from q_s
    v_a   = sat_(v_max - |v_fb|)(v_qs) + v_fb      voltage budget: damping first, the rest to the
                                                   quasi-static part (|v_a| <= v_max by construction)

States and their equations (exact for inputs held over a step)::

    xi'     = k_I y,  y = t^T q (measured tip deflection); frozen while v_qs is clipped by the budget or the
              slew limit and k_I y would increase |y_P + xi| (conditional integration: the anti-windup)
    mu_hat' = gamma S |sigma| - k_leak (mu_hat - mu0), then projected on [0, mu_max] (bounded adaptation:
              leakage and projection; the seed's Eq. 28 has neither)
    eps     = max(eps_min, epsilon0 exp(-K_epsilon (t - t0)))
    q_s,prev (2n): q_s of the last step (for qd_s); v_qs,prev (N): the slew-limited v_qs of the last step

Why these pieces: the two layers cannot drive all 2n coordinates to zero, but they can cancel the tip's
quasi-static lag along u wherever |v_qs| <= v_max, which proportional feedback alone never does (it
leaves a steady error; the integral removes it, including the nominal model's error). The feedback acts
on the deviation from the quasi-static state, so its voltage is the damping voltage and has zero mean;
giving it priority keeps damping authority when the quasi-static demand saturates, at the cost of the
mean |v_fb| (which decays with the oscillation). With ``k_I = 0``, ``feedforward = 0`` and
q_s = 0 the law is the seed's (``fmu_controller.laws.AdaptiveRobustLaw`` keeps that one exactly).

Parameters: the seed law's K_D, Lambda (2n), gamma (3), epsilon0, K_epsilon, mu0 (3); new: k_I (1/s),
feedforward (0 or 1: switch of the y_P term), v_fb_max (V, cap of the feedback voltage per channel),
k_leak (1/s), mu_max (3), eps_min (W), slew (V/s). C port: per step one 6 x 6 solve with 3 right-hand sides, a 2 x 6
pseudo-inverse product and a handful of dot products; the matrices K0..K3 (2n x 2n), P0..P3 (2n),
K_pea (2n x N), pinv(K_pea) (N x 2n) and t (2n) are constants of the nominal model.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from .laws import ControlLaw, _actuator_matrix, _diag_gain, _positive_scalar, _reject

__all__ = ["QuasiStaticModel", "FeedforwardAdaptiveRobustLaw", "nominal_quasi_static"]


class QuasiStaticModel:
    """K(Om, Omd), P(Om, Omd), K_pea and the tip row of the controller's nominal plant (module docstring)."""

    def __init__(self, K, P, K_pea, tip):
        self.K = np.array(K, dtype=float)  # (4, m, m): K0, K1 (Om), K2 (Om^2), K3 (Omd)
        self.P = np.array(P, dtype=float)  # (4, m)
        self.K_pea = _actuator_matrix(K_pea)
        self.tip = np.array(tip, dtype=float)  # (m,): y = tip @ q
        m = self.K_pea.shape[0]
        if self.K.shape != (4, m, m) or self.P.shape != (4, m) or self.tip.shape != (m,) or \
                not (np.all(np.isfinite(self.K)) and np.all(np.isfinite(self.P)) and np.all(np.isfinite(self.tip))):
            _reject("QuasiStaticModel", f"arrays of shapes {self.K.shape}, {self.P.shape}, {self.tip.shape}",
                    f"finite arrays of shapes (4, {m}, {m}), (4, {m}), ({m},)")
        self._rhs = np.empty((m, 1 + self.K_pea.shape[1]))
        self._rhs[:, 1:] = self.K_pea

    @classmethod
    def from_model(cls, model) -> "QuasiStaticModel":
        """Linearise a ``fmu_plant.model.PipeModel`` about q = 0 (exact Jacobians) at four hub states."""
        m = model.ndof
        z = np.zeros(m)

        def KP(Om, Omd):
            return model.jacobians(z, z, z, Om, Omd)[0], -model.residual(z, z, z, Om, Omd)

        (K00, P00), (Kp, Pp), (Km, Pm), (Kd, Pd) = KP(0.0, 0.0), KP(1.0, 0.0), KP(-1.0, 0.0), KP(0.0, 1.0)
        K = [K00, 0.5 * (Kp - Km), 0.5 * (Kp + Km) - K00, Kd - K00]
        P = [P00, 0.5 * (Pp - Pm), 0.5 * (Pp + Pm) - P00, Pd - P00]
        tip = np.zeros(m)
        tip[model.n:] = model.P_tip
        return cls(K, P, model.K_pea, tip)

    def solve(self, Omega, Omega_dot):
        """(q_P, Q_v, y_P, b): quasi-static state without voltage, its change per volt, tip values."""
        Om, Omd = Omega, Omega_dot
        K = self.K[0] + Om * self.K[1] + (Om * Om) * self.K[2] + Omd * self.K[3]
        rhs = self._rhs
        rhs[:, 0] = self.P[0] + Om * self.P[1] + (Om * Om) * self.P[2] + Omd * self.P[3]
        X = _solve(K, rhs)
        q_P, Q_v = X[:, 0], X[:, 1:]
        return q_P, Q_v, float(self.tip @ q_P), self.tip @ Q_v

    def as_dict(self) -> dict:
        return {"K": self.K.tolist(), "P": self.P.tolist(), "K_pea": self.K_pea.tolist(), "tip": self.tip.tolist()}


def nominal_quasi_static(params, n_modes: int = 3, basis: str = "auto") -> QuasiStaticModel:
    """The quasi-static model of the controller's nominal plant ``PipeModel(params, n_modes, basis)``."""
    from fmu_plant.model import PipeModel  # the nominal model only; fmu_controller imports no harness

    return QuasiStaticModel.from_model(PipeModel(params, n_modes, basis))


try:  # the LAPACK gufunc that np.linalg.solve calls (the same dgesv, the same result) without its ~8 us wrapper
    from numpy.linalg import _umath_linalg as _lapack

    _gesv = _lapack.solve
except (ImportError, AttributeError):  # another numpy layout: the public function
    _gesv = None


def _solve(K, rhs):
    """np.linalg.solve(K, rhs) for float64 K (m x m) and rhs (m x k): its value; a singular K raises its error."""
    if _gesv is not None:
        with np.errstate(invalid="ignore"):
            X = _gesv(K, rhs, signature="dd->d")
        if np.isfinite(X).all():
            return X
    return np.linalg.solve(K, rhs)


def _clip(x, lo, hi):
    """np.clip(x, lo, hi) for float arrays, the same values (max then min, NaN kept) at a third of its call cost."""
    return np.minimum(np.maximum(x, lo), hi)


def _switch(name, value):
    if isinstance(value, bool) or value in (0, 1, 0.0, 1.0):
        return float(bool(value))
    _reject(name, value, "0 (off) or 1 (on)")


class FeedforwardAdaptiveRobustLaw(ControlLaw):
    """The default law (module docstring): quasi-static feedforward + integral + the seed's feedback.

    ``output(q, qd, Omega, Omega_dot)`` and ``advance(t_new, q, qd, Omega, Omega_dot)``; the hub motion is
    an input (``needs_hub = True``). State: t, t0, xi, mu_hat (3), eps, q_s_prev (2n), v_qs_prev (N) and
    t_prev, the time of q_s_prev.
    """

    needs_hub = True

    def __init__(self, model: QuasiStaticModel, v_max=200.0, K_D=1.0, Lambda=1.0, gamma=0.0, epsilon0=0.5,
                 K_epsilon=0.05, mu0=(0.0, 0.0, 0.0), k_I=10.0, feedforward=1, v_fb_max=None, k_leak=0.1,
                 mu_max=(0.03, 0.0, 0.0), eps_min=1e-3, slew=math.inf):
        if not isinstance(model, QuasiStaticModel):
            _reject("model", model, "a QuasiStaticModel (fmu_controller.robust.nominal_quasi_static)")
        self.model = model
        K = model.K_pea
        super().__init__(K.shape[1], K.shape[0])
        m = self.ndof
        self.K_pinv = np.linalg.pinv(K)
        self.v_max = _positive_scalar("v_max", v_max)
        self.K_D = _diag_gain("K_D", K_D, m)
        self.Lambda = _diag_gain("Lambda", Lambda, m)
        self.gamma = _diag_gain("gamma", gamma, 3, allow_zero=True)
        self.epsilon0 = _positive_scalar("epsilon0", epsilon0)
        self.K_epsilon = _positive_scalar("K_epsilon", K_epsilon, allow_zero=True)
        self.mu0 = _diag_gain("mu0", mu0, 3, allow_zero=True, allow_scalar=False)
        self.k_I = _positive_scalar("k_I", k_I, allow_zero=True)
        self.feedforward = _switch("feedforward", feedforward)
        self.v_fb_max = self.v_max if v_fb_max is None else _positive_scalar("v_fb_max", v_fb_max, allow_zero=True)
        if self.v_fb_max > self.v_max:
            _reject("v_fb_max", v_fb_max, f"a finite number in [0, v_max = {self.v_max:g}] V")
        self.k_leak = _positive_scalar("k_leak", k_leak, allow_zero=True)
        self.mu_max = _diag_gain("mu_max", mu_max, 3, allow_zero=True, allow_scalar=False)
        for k in np.flatnonzero(self.mu0 > self.mu_max)[:1]:  # the native FMUs say the same (feedforward.h)
            _reject(f"mu0[{k + 1}]", float(self.mu0[k]), f"at most mu_max[{k + 1}] = {float(self.mu_max[k])!r} (the "
                    "projection bound of the adaptation)")
        self.eps_min = _positive_scalar("eps_min", eps_min, allow_zero=True)
        self.slew = math.inf if slew == math.inf else _positive_scalar("slew", slew)  # V/s; inf: no limit
        self._cache = None
        self.reset(0.0)

    def reset(self, t0: float = 0.0) -> None:
        super().reset(t0)
        self.xi = 0.0
        self.mu_hat = self.mu0.copy()
        self.eps = max(self.eps_min, self.epsilon0)
        self.q_s_prev = None
        self.v_qs_prev = np.zeros(self.n_channels)
        self.t_prev = self.t
        self._cache = None

    # -- the law ----------------------------------------------------------------------------------
    def _hub(self, Omega, Omega_dot):
        for name, x in (("Omega", Omega), ("Omega_dot", Omega_dot)):
            if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)) or not math.isfinite(x):
                _reject(name, x, "a finite number")
        return float(Omega), float(Omega_dot)

    def _evaluate(self, q, qd, Omega, Omega_dot):
        """Everything of one step: (v_a, sigma, |sigma|, S, y, y_P + xi, budget-clipped flag, q_s)."""
        key = (q.tobytes(), qd.tobytes(), Omega, Omega_dot, self.t, self.xi)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        vm = self.v_max
        q_P, Q_v, y_P, b = self.model.solve(Omega, Omega_dot)
        bb = float(b @ b)
        u = b / bb if bb > 0.0 else np.zeros_like(b)
        v_qs = u * (self.feedforward * y_P + self.xi)
        dt = self.t - self.t_prev
        slewed = False
        if self.slew < math.inf and self.q_s_prev is not None:  # slew-rate limit of the quasi-static voltage
            step = self.slew * dt
            lo, hi = self.v_qs_prev - step, self.v_qs_prev + step
            slewed = bool((v_qs < lo).any() or (v_qs > hi).any())
            v_qs = _clip(v_qs, lo, hi)
        v_qs_sat = _clip(v_qs, -vm, vm)
        q_s = q_P - Q_v @ v_qs_sat
        qd_s = (q_s - self.q_s_prev) / dt if (self.q_s_prev is not None and dt > 0.0) else np.zeros_like(q_s)
        dq, dqd = q - q_s, qd - qd_s
        sigma = dqd + self.Lambda * dq
        ns = math.sqrt(float(sigma @ sigma))
        e2 = float(dq @ dq + dqd @ dqd)
        S = (1.0, math.sqrt(e2), e2)
        mu = self.mu_hat
        beta = mu[0] + mu[1] * S[1] + mu[2] * S[2]
        den = self.eps + beta * ns
        g = self.K_D * sigma
        if den > 0.0 and beta > 0.0:
            g = g + (beta * beta / den) * sigma  # - u0 (Eq. 25)
        v_fb = _clip(self.K_pinv @ g, -self.v_fb_max, self.v_fb_max)
        room = vm - np.abs(v_fb)
        clipped = slewed or bool((np.abs(v_qs) > room).any())
        v_applied = _clip(v_qs, -room, room)
        v = v_applied + v_fb
        y = float(self.model.tip @ q)
        out = (v, sigma, ns, S, y, self.feedforward * y_P + self.xi, clipped, q_s, v_qs_sat)
        self._cache = (key, out)
        return out

    def output(self, q, qd, Omega=0.0, Omega_dot=0.0) -> np.ndarray:
        q, qd, _ = self._inputs(q, qd)
        return self._evaluate(q, qd, *self._hub(Omega, Omega_dot))[0].copy()

    def advance(self, t_new: float, q, qd, Omega=0.0, Omega_dot=0.0) -> None:
        dt = self._step_length(t_new)
        q, qd, _ = self._inputs(q, qd)
        v, sigma, ns, S, y, level, clipped, q_s, v_qs = self._evaluate(q, qd, *self._hub(Omega, Omega_dot))
        if dt > 0.0:
            dxi = self.k_I * y * dt
            if not (clipped and dxi * level > 0.0):  # conditional integration (anti-windup)
                self.xi += dxi
            rate = self.gamma * np.array(S) * ns
            kl = self.k_leak
            if kl > 0.0:
                target = self.mu0 + rate / kl
                self.mu_hat = target + (self.mu_hat - target) * math.exp(-kl * dt)
            else:
                self.mu_hat = self.mu_hat + rate * dt
            np.clip(self.mu_hat, 0.0, self.mu_max, out=self.mu_hat)
            self.q_s_prev, self.v_qs_prev, self.t_prev = q_s.copy(), v_qs.copy(), self.t
        self.t = float(t_new)
        self.eps = max(self.eps_min, self.epsilon0 * math.exp(-self.K_epsilon * (self.t - self.t0)))
        self._cache = None

    # -- state ------------------------------------------------------------------------------------
    def get_state(self) -> dict:
        return copy.deepcopy({"t": self.t, "t0": self.t0, "xi": self.xi, "mu_hat": self.mu_hat, "eps": self.eps,
                              "q_s_prev": self.q_s_prev, "v_qs_prev": self.v_qs_prev, "t_prev": self.t_prev})

    def set_state(self, state: dict) -> None:
        s = copy.deepcopy(dict(state))
        mu = np.array(s["mu_hat"], dtype=float)
        if mu.shape != (3,) or not np.all(np.isfinite(mu)):
            _reject("state['mu_hat']", s["mu_hat"], "a vector of 3 finite numbers")
        qp = s["q_s_prev"]
        if qp is not None:
            qp = np.array(qp, dtype=float)
            if qp.shape != (self.ndof,) or not np.all(np.isfinite(qp)):
                _reject("state['q_s_prev']", s["q_s_prev"], f"None or a vector of {self.ndof} finite numbers")
        self.t, self.t0, self.t_prev = float(s["t"]), float(s["t0"]), float(s["t_prev"])
        vp = np.array(s["v_qs_prev"], dtype=float)
        if vp.shape != (self.n_channels,) or not np.all(np.isfinite(vp)):
            _reject("state['v_qs_prev']", s["v_qs_prev"], f"a vector of {self.n_channels} finite numbers")
        self.xi, self.mu_hat, self.eps, self.q_s_prev, self.v_qs_prev = float(s["xi"]), mu, float(s["eps"]), qp, vp
        self._cache = None
