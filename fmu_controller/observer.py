"""Sensor-based controller (issue 12, section 2): a Kalman filter on the controller's own nominal model
estimates the state from the sensor layers' voltages, and the default law acts on the estimate.

Inputs per communication step: the sensor voltages ``v_s`` (N channels, V) and the hub's ``Omega``,
``Omega_dot``; nothing from the plant's generalised coordinates. The filter carries its own model (a
``PipeModel`` of the nominal parameters in its own basis, default ``auto``), so this controller does not
depend on the plant's basis or its number of modes: any plant that gives the sensor voltages of the same
layers can be controlled.

Nominal model, linearised about q = 0 (exact in the hub motion, as ``robust.QuasiStaticModel``)::

    M qdd + C(Om) qd + K(Om, Omd) q = P(Om, Omd) - K_pea v_a,    C(Om) = C0 + Om C1
    v_s = H q,  H = K_pea^T / C_p                                (seed Eq. 15, open-circuit layers)

Discretisation: one Newmark step (average acceleration) of length h with v_a and the hub held, the
integrator the plant uses, so the nominal filter model is the plant's own discrete map when the parameters
agree. Kalman filter on x = [q, qd] (2n + 2n), per step::

    update at t_k:   K_k = P^- H'^T (H' P^- H'^T + R)^-1,  x = x^- + K_k (v_s - H' x^-),  P = (I - K_k H') P^-
    law:             v_a = law.output(q, qd, Om, Omd)        (the default law, fmu_controller/robust.py)
    predict:         x^- = F x + G (P - K_pea v_a),  P^- = F P F^T + G Q G^T

with H' = [H, 0]. Assumed noise (parameters): sensor noise of standard deviation
sqrt(sigma_s^2 + (sigma_rel v_s)^2) on each channel, white at the communication step (defaults sigma_s =
1e-3 V, sigma_rel = 0.01: 1 % of the signal; the layers read ~1 V with stiff layers, ~2 kV open-circuit in
seed-appendix); process noise ``sigma_f`` (N, standard deviation of an unmodelled generalised force per
coordinate, white, held over a step; default 1 N, which makes the filter follow the sensors closely). The
initial state is the rest, x = 0, with covariance ``P0 = diag(sigma_q0^2, ..., (sigma_q0 / 0.1 s)^2)`` (default sigma_q0 = 1e-8 m: the
pipe starts at rest).

State: the law's state, x (4n), P (4n x 4n), the hub values of the last step. The time-varying filter costs
a handful of (4n x 4n) products per step.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from .laws import ControlLaw, _positive_scalar, _reject
from .robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel

__all__ = ["NominalDynamics", "SensorBasedLaw"]


class NominalDynamics:
    """M, C(Om) = C0 + Om C1, K(Om, Omd), P(Om, Omd), K_pea, H of a nominal ``PipeModel`` (module docstring)."""

    def __init__(self, model):
        m = model.ndof
        z = np.zeros(m)
        self.quasi_static = QuasiStaticModel.from_model(model)
        self.M = model.mass_matrix(z)
        C0 = model.jacobians(z, z, z, 0.0, 0.0)[1]
        C1 = model.jacobians(z, z, z, 1.0, 0.0)[1] - C0
        self.C = (C0, C1)
        if not model.capacitance:
            _reject("model", "a plant without a piezo patch", "a model with sensing layers (capacitance > 0)")
        self.H = model.K_pea.T / model.capacitance
        self.m = m
        self.basis, self.n = model.basis, model.n

    def step_map(self, Om, Omd, h):
        """(F, G): x1 = F x0 + G f for one Newmark step with the generalised force f held (x = [q, qd])."""
        qs = self.quasi_static
        K = qs.K[0] + Om * qs.K[1] + Om * Om * qs.K[2] + Omd * qs.K[3]
        C = self.C[0] + Om * self.C[1]
        M, m = self.M, self.m
        Mi = np.linalg.inv(M)
        T = np.linalg.inv(M + 0.5 * h * C + 0.25 * h * h * K)
        I = np.eye(m)
        # a0 = Mi (f - C v0 - K x0); a1 = T (f - C (v0 + h/2 a0) - K (x0 + h v0 + h^2/4 a0))
        A0x, A0v, A0f = -Mi @ K, -Mi @ C, Mi
        E = C * (0.5 * h) + K * (0.25 * h * h)
        A1x = T @ (-K - E @ A0x)
        A1v = T @ (-C - K * h - E @ A0v)
        A1f = T @ (I - E @ A0f)
        F = np.block([[I + 0.25 * h * h * (A0x + A1x), h * I + 0.25 * h * h * (A0v + A1v)],
                      [0.5 * h * (A0x + A1x), I + 0.5 * h * (A0v + A1v)]])
        G = np.vstack([0.25 * h * h * (A0f + A1f), 0.5 * h * (A0f + A1f)])
        return F, G

    def load(self, Om, Omd):
        qs = self.quasi_static
        return qs.P[0] + Om * qs.P[1] + Om * Om * qs.P[2] + Omd * qs.P[3]


class SensorBasedLaw(ControlLaw):
    """The default law on the Kalman estimate from ``v_s`` (module docstring).

    ``output(v_s, Omega, Omega_dot)``, ``advance(t_new, v_s, Omega, Omega_dot)`` (``needs_sensors = True``).
    ``law``: a ``FeedforwardAdaptiveRobustLaw`` built on the same nominal model (its gains are for the
    observer model's basis, not the plant's).
    """

    needs_sensors = True

    def __init__(self, dynamics: NominalDynamics, law: FeedforwardAdaptiveRobustLaw, sigma_s=1e-3, sigma_rel=0.01,
                 sigma_f=1.0, sigma_q0=1e-8, h=1e-3):
        if not isinstance(dynamics, NominalDynamics):
            _reject("dynamics", dynamics, "a NominalDynamics")
        if not isinstance(law, FeedforwardAdaptiveRobustLaw) or law.ndof != dynamics.m:
            _reject("law", law, f"a FeedforwardAdaptiveRobustLaw on the same {dynamics.m} coordinates")
        super().__init__(law.n_channels, None)
        self.dyn, self.law = dynamics, law
        self.v_max = law.v_max
        self.sigma_s = _positive_scalar("sigma_s", sigma_s)
        self.sigma_rel = _positive_scalar("sigma_rel", sigma_rel, allow_zero=True)
        self.sigma_f = _positive_scalar("sigma_f", sigma_f, allow_zero=True)
        self.sigma_q0 = _positive_scalar("sigma_q0", sigma_q0)
        self.h = _positive_scalar("h", h)
        self.Hx = np.hstack([dynamics.H, np.zeros_like(dynamics.H)])
        self.reset(0.0)

    def reset(self, t0: float = 0.0) -> None:
        super().reset(t0)
        m = self.dyn.m
        self.law.reset(t0)
        self.x_pred = np.zeros(2 * m)
        self.P_pred = np.diag(np.r_[np.full(m, self.sigma_q0**2), np.full(m, (self.sigma_q0 / 0.1) ** 2)])
        self._post = None  # (key, x, P) of the update at the current time

    def _sensors(self, v_s, Omega, Omega_dot):
        v_s = np.asarray(v_s, dtype=float)
        if v_s.shape != (self.n_channels,) or not np.all(np.isfinite(v_s)):
            _reject("v_s", v_s, f"a vector of {self.n_channels} finite sensor voltages")
        for name, x in (("Omega", Omega), ("Omega_dot", Omega_dot)):
            if isinstance(x, bool) or not math.isfinite(float(x)):
                _reject(name, x, "a finite number")
        return v_s, float(Omega), float(Omega_dot)

    def _update(self, v_s):
        key = (v_s.tobytes(), self.t)
        if self._post is not None and self._post[0] == key:
            return self._post[1], self._post[2]
        Hx, P = self.Hx, self.P_pred
        S = Hx @ P @ Hx.T + np.diag(self.sigma_s**2 + (self.sigma_rel * v_s) ** 2)  # R of this measurement
        K = np.linalg.solve(S, Hx @ P).T
        x = self.x_pred + K @ (v_s - Hx @ self.x_pred)
        P = P - K @ Hx @ P
        self._post = (key, x, 0.5 * (P + P.T))
        return x, self._post[2]

    def estimate(self, v_s, Omega=0.0, Omega_dot=0.0):
        """(q, qd) estimated at the current time from the sensor voltages of that time."""
        v_s, _, _ = self._sensors(v_s, Omega, Omega_dot)
        x, _ = self._update(v_s)
        m = self.dyn.m
        return x[:m], x[m:]

    def output(self, v_s, Omega=0.0, Omega_dot=0.0) -> np.ndarray:
        v_s, Om, Omd = self._sensors(v_s, Omega, Omega_dot)
        x, _ = self._update(v_s)
        m = self.dyn.m
        return self.law.output(x[:m], x[m:], Om, Omd)

    def advance(self, t_new: float, v_s, Omega=0.0, Omega_dot=0.0) -> None:
        dt = self._step_length(t_new)
        v_s, Om, Omd = self._sensors(v_s, Omega, Omega_dot)
        x, P = self._update(v_s)
        m = self.dyn.m
        v = self.law.output(x[:m], x[m:], Om, Omd)
        self.law.advance(t_new, x[:m], x[m:], Om, Omd)
        if dt > 0.0:
            F, G = self.dyn.step_map(Om, Omd, dt)
            self.x_pred = F @ x + G @ (self.dyn.load(Om, Omd) - self.dyn.quasi_static.K_pea @ v)
            GQ = G * self.sigma_f**2
            self.P_pred = F @ P @ F.T + GQ @ G.T
        self.t = float(t_new)
        self._post = None

    def get_state(self) -> dict:
        return copy.deepcopy({"t": self.t, "t0": self.t0, "law": self.law.get_state(), "x_pred": self.x_pred,
                              "P_pred": self.P_pred})

    def set_state(self, state: dict) -> None:
        s = copy.deepcopy(dict(state))
        self.law.set_state(s["law"])
        self.t, self.t0 = float(s["t"]), float(s["t0"])
        self.x_pred, self.P_pred = np.array(s["x_pred"], float), np.array(s["P_pred"], float)
        self._post = None
