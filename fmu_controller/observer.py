"""Sensor-based controller (issue 12, sections 2 and 3): a Kalman filter on the controller's own nominal model,
augmented with disturbance states for the model error, estimates the state from the sensor layers' voltages, and
the default law acts on the estimate.

Inputs per communication step: the sensor voltages ``v_s`` (N channels, V) and the hub's ``Omega``,
``Omega_dot``; nothing from the plant's generalised coordinates. The filter carries its own model (a
``PipeModel`` of the nominal parameters in its own basis, default ``auto``), so this controller does not
depend on the plant's basis or its number of modes: any plant that gives the sensor voltages of the same
layers can be controlled.

Nominal model, linearised about q = 0 (exact in the hub motion, as ``robust.QuasiStaticModel``), with three
disturbance states d = [delta_rho, delta_m, kappa], constant relative errors of the model's uncertain
parameters (fluid density, tip mass, elastic stiffness)::

    M qdd + C(Om) qd + K(Om, Omd) q = P(Om, Omd) - K_pea v_a + B(Om, Omd, q_s) d,   C(Om) = C0 + Om C1
    B d = delta_rho P_rho(Om, Omd) + delta_m P_m(Om, Omd) - kappa K_el q_s
    P_x = x dP/dx (the hub load's change per relative change of x = rho_fluid, m_tip; P is linear in both, so a
          central difference of the nominal model is exact to round-off): the fluid's Coriolis, centrifugal and Euler loads,
          the tip mass's centrifugal and Euler loads; four hub terms each, like P
    K_el = K0 at U = 0 (the elastic stiffness: EI and EA), q_s = the default law's quasi-static state of the step
    v_s = H q,  H = K_pea^T / C_p                 (seed Eq. 15, open-circuit layers)

Why these: the plant's uncertain parameters change the hub loads and the stiffness; a filter without
disturbance states attributes such a constant mismatch to whatever its gain favours, and the integral action
then drives the *estimated* tip to zero, not the real one (EI -10 % in seed-appendix: the estimate 51 % of the
lag off, docs/control.md). The two layers give one bending and one axial signal. Parametrised by the physical
parameters, the disturbances tie the axial signal (centrifugal: fluid and tip mass) to the lateral load
(Coriolis: fluid), which in the seed layout is what makes the fluid density visible: there 90 % of the
bending signal is the actuator's own curvature, so from the bending signal alone a load error and a
stiffness error look alike (generic load-scale states gave 12 % of the lag left for rho_fluid +20 %; these
give 1 %). kappa acts on q_s, a smooth, known regressor: on the estimate q, the sensor noise that the feedback
puts into both the regressor and the measurement biased kappa (1 % noise: -0.1 within 2 s on the nominal plant).

Discretisation: one Newmark step (average acceleration) of length h with v_a, B d and the hub held, the
integrator the plant uses, so the nominal filter model is the plant's own discrete map when the parameters
agree. Kalman filter on z = [q, qd, d] (m + m + 3), per step::

    update at t_k:   K_k = P^- H'^T (H' P^- H'^T + R)^-1,  z = z^- + K_k (v_s - H' z^-),  P = (I - K_k H') P^-
                     d projected on [-D_RANGE, D_RANGE] (100 %, 100 %, 50 %: larger errors are not modelled)
    law:             v_a = law.output(q, qd, Om, Omd)        (the default law, fmu_controller/robust.py)
    predict:         [q, qd]^- = F [q, qd] + G (P - K_pea v_a) + G B(q) d,  d^- = d
                     P^- = Fa P Fa^T + G Q G^T,  Fa = [[F, G B], [0, I]]

with H' = [H, 0, 0]. Assumed noise and model error (parameters): sensor noise of standard deviation
sqrt(sigma_s^2 + (sigma_rel v_s)^2) on each channel, white at the communication step (defaults sigma_s =
1e-3 V, sigma_rel = 0.01: 1 % of the signal; the layers read ~1 V with stiff layers, ~2 kV open-circuit in
seed-appendix); process noise ``sigma_f`` (N, standard deviation of an unmodelled generalised force per
coordinate, white, held over a step; default 1 N, which makes the filter follow the sensors closely); the
disturbances constant (no process noise) with prior standard deviations ``sigma_rho_fluid`` (default 0.2),
``sigma_m_tip`` (0.5) and ``sigma_stiffness`` (kappa, 0.1), independent, zero mean; all three 0 give the plain
filter on [q, qd]. A plant whose other parameters are off (damping, geometry, the piezo data) is not in this
model: its mismatch goes to these three. The initial state is the rest, z = 0, with covariance
``P0 = diag(sigma_q0^2, ..., (sigma_q0 / 0.1 s)^2, sigma_rho_fluid^2, sigma_m_tip^2, sigma_stiffness^2)`` (default sigma_q0 =
1e-8 m: the pipe starts at rest).

State: the law's state, z (4n + 3), P (4n + 3 square), the hub values of the last step. The time-varying filter
costs a handful of (4n + 3 square) products per step.
"""
from __future__ import annotations

import copy
import math

import numpy as np

from .laws import ControlLaw, _positive_scalar, _reject
from .robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel

__all__ = ["NominalDynamics", "SensorBasedLaw"]

UNCERTAIN = ("rho_fluid", "m_tip")  # the parameters whose relative errors are disturbance states, with kappa
N_DIST = len(UNCERTAIN) + 1
D_RANGE = np.array([1.0, 1.0, 0.5])  # each estimate is projected on [-D_RANGE, D_RANGE] after the update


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
        # the elastic (structural) stiffness: K at rest without flow (the U^0 term of K0)
        self.K_el = QuasiStaticModel.from_model(type(model)(model.params.replace(U=0.0), model.n, model.basis)).K[0]
        # dP / (relative change of each uncertain parameter), the four hub terms (4, m) each (P is linear in them)
        self.P_par = np.array([self._load_sensitivity(model, name) for name in UNCERTAIN])

    @staticmethod
    def _load_sensitivity(model, name):
        p = model.params
        x = getattr(p, name)
        if x == 0.0:
            return np.zeros((4, model.ndof))
        P = [QuasiStaticModel.from_model(type(model)(p.replace(**{name: x * f}), model.n, model.basis)).P
             for f in (1.01, 0.99)]
        return (P[0] - P[1]) / 0.02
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

    def static_state(self, Om, Omd, f):
        """q with K(Om, Omd) q = f: the nominal static state under the generalised force f."""
        qs = self.quasi_static
        return np.linalg.solve(qs.K[0] + Om * qs.K[1] + Om * Om * qs.K[2] + Omd * qs.K[3], f)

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
                 sigma_f=1.0, sigma_q0=1e-8, h=1e-3, sigma_rho_fluid=0.2, sigma_m_tip=0.5, sigma_stiffness=0.1):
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
        self.sigma_rho_fluid = _positive_scalar("sigma_rho_fluid", sigma_rho_fluid, allow_zero=True)
        self.sigma_m_tip = _positive_scalar("sigma_m_tip", sigma_m_tip, allow_zero=True)
        self.sigma_stiffness = _positive_scalar("sigma_stiffness", sigma_stiffness, allow_zero=True)
        m = dynamics.m
        self.Hx = np.hstack([dynamics.H, np.zeros_like(dynamics.H), np.zeros((dynamics.H.shape[0], N_DIST))])
        self.reset(0.0)

    def reset(self, t0: float = 0.0) -> None:
        super().reset(t0)
        m = self.dyn.m
        self.law.reset(t0)
        self.x_pred = np.zeros(2 * m + N_DIST)
        self.P_pred = np.diag(np.r_[np.full(m, self.sigma_q0**2), np.full(m, (self.sigma_q0 / 0.1) ** 2),
                                    self.sigma_rho_fluid**2, self.sigma_m_tip**2, self.sigma_stiffness**2])
        self._post = None  # (key, x, P) of the update at the current time

    def disturbance(self, v_s, Omega=0.0, Omega_dot=0.0):
        """(delta_rho_fluid, delta_m_tip, kappa): the estimated relative model errors (module docstring)."""
        v_s, _, _ = self._sensors(v_s, Omega, Omega_dot)
        return self._update(v_s)[0][2 * self.dyn.m:].copy()

    def _disturbance_map(self, Om, Omd, q_s):
        """B (m x 4): the generalised force B d of the disturbance states (module docstring; q_s: the nominal
        static state under the applied voltage)."""
        Pp = self.dyn.P_par
        cols = [Pp[k, 0] + Om * Pp[k, 1] + (Om * Om) * Pp[k, 2] + Omd * Pp[k, 3] for k in range(len(UNCERTAIN))]
        return np.column_stack(cols + [-(self.dyn.K_el @ q_s)])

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
        n2 = 2 * self.dyn.m
        x[n2:] = np.minimum(np.maximum(x[n2:], -D_RANGE), D_RANGE)  # projection on the modelled range of the errors
        P = P - K @ Hx @ P
        self._post = (key, x, 0.5 * (P + P.T))
        return x, self._post[2]

    def estimate(self, v_s, Omega=0.0, Omega_dot=0.0):
        """(q, qd) estimated at the current time from the sensor voltages of that time."""
        v_s, _, _ = self._sensors(v_s, Omega, Omega_dot)
        x, _ = self._update(v_s)
        m = self.dyn.m
        return x[:m], x[m:2 * m]

    def output(self, v_s, Omega=0.0, Omega_dot=0.0) -> np.ndarray:
        v_s, Om, Omd = self._sensors(v_s, Omega, Omega_dot)
        x, _ = self._update(v_s)
        m = self.dyn.m
        return self.law.output(x[:m], x[m:2 * m], Om, Omd)

    def advance(self, t_new: float, v_s, Omega=0.0, Omega_dot=0.0) -> None:
        dt = self._step_length(t_new)
        v_s, Om, Omd = self._sensors(v_s, Omega, Omega_dot)
        x, P = self._update(v_s)
        m = self.dyn.m
        v = self.law.output(x[:m], x[m:2 * m], Om, Omd)
        self.law.advance(t_new, x[:m], x[m:2 * m], Om, Omd)
        self._predict(x, P, Om, Omd, v, dt, self.law.q_s_prev)  # the law's quasi-static state (module docstring)
        self.t = float(t_new)
        self._post = None

    def observe(self, t_new: float, v_s, Omega, Omega_dot, v_a) -> None:
        """The filter alone: update with ``v_s`` and predict to ``t_new`` with the voltages ``v_a`` held (not
        the law's; the law's state does not move). For studies of the estimator under a known input."""
        dt = self._step_length(t_new)
        v_s, Om, Omd = self._sensors(v_s, Omega, Omega_dot)
        v_a = np.asarray(v_a, dtype=float)
        if v_a.shape != (self.n_channels,) or not np.all(np.isfinite(v_a)):
            _reject("v_a", v_a, f"a vector of {self.n_channels} finite voltages")
        x, P = self._update(v_s)
        self._predict(x, P, Om, Omd, v_a, dt)
        self.t = float(t_new)
        self._post = None

    def _predict(self, x, P, Om, Omd, v, dt, q_s=None):
        """x^-, P^- of the next step from the update (x, P) with v_a = v and the hub held over dt; q_s: the
        quasi-static state the stiffness error acts on (default: the nominal static state under v)."""
        if dt <= 0.0:
            return
        F, G = self.dyn.step_map(Om, Omd, dt)
        m = self.dyn.m
        n2 = 2 * m
        d = x[n2:]
        f = self.dyn.load(Om, Omd) - self.dyn.quasi_static.K_pea @ v
        if q_s is None:
            q_s = self.dyn.static_state(Om, Omd, f)
        GB = G @ self._disturbance_map(Om, Omd, q_s)
        self.x_pred = np.r_[F @ x[:n2] + G @ f + GB @ d, d]
        Fa = np.block([[F, GB], [np.zeros((N_DIST, n2)), np.eye(N_DIST)]])
        self.P_pred = Fa @ P @ Fa.T
        self.P_pred[:n2, :n2] += (G * self.sigma_f**2) @ G.T

    def get_state(self) -> dict:
        return copy.deepcopy({"t": self.t, "t0": self.t0, "law": self.law.get_state(), "x_pred": self.x_pred,
                              "P_pred": self.P_pred})

    def set_state(self, state: dict) -> None:
        s = copy.deepcopy(dict(state))
        self.law.set_state(s["law"])
        self.t, self.t0 = float(s["t"]), float(s["t0"])
        self.x_pred, self.P_pred = np.array(s["x_pred"], float), np.array(s["P_pred"], float)
        self._post = None
