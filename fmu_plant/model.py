"""Discrete equations of motion of the rotating fluid-conveying pipe with piezo layers.

The equations are derived in docs/model.md from the seed's energies (Eqs. 2-13) with Lagrange's
equation (Eq. 1). In the rotating frame (i along the undeformed pipe, j in the plane of rotation) a
point at arc coordinate x sits at

    p(x) = (r_hub + x + w1, w2),   w1 = s - 1/2 int_0^x w2'^2      (seed Eq. 7)

with s = phi1 . q1 and w2 = phi2 . q2 (seed Eq. 14). The residual

    R(q, qd, qdd; Omega, Omega_dot, v_a) = M(q) qdd + f(q, qd; Omega, Omega_dot) + K_pea v_a

vanishes along a motion. It is assembled from Gauss-Legendre sums over precomputed shape-function
tables, with no Python loop over quadrature points:

- inertia of pipe, fluid mass, piezo layers and tip mass: sum mu J^T a_abs (d'Alembert form of the
  Lagrange equations for the kinetic energy of seed Eq. 6 with the velocity of Eq. 4);
- the fluid's relative-velocity terms of seed Eq. 5 (Coriolis, centrifugal, the quartic U^2 w2'^4 term);
- conservative follower work W_c of seed Eq. 12;
- the discharge work of seed Eq. 13, with the end's absolute velocity (default) or the relative one;
- elastic energy of seed Eqs. 8 and 10 (piezo stiffness switchable), electromechanical coupling of
  each layer as its own voltage channel (seed Eqs. 15-17).

Every term is a polynomial in (q, qd, qdd), so complex-step differentiation gives exact Jacobians.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import basis as _basis
from .errors import InputError
from .hub import hub_breakpoints, hub_motion
from .parameters import PlantParameters


class HubState(NamedTuple):
    theta: float  # hub angle (rad)
    Omega: float  # hub speed (rad/s)
    Omega_dot: float  # hub acceleration (rad/s^2)


def _section(p: PlantParameters, xi: np.ndarray, xa: float, xb: float):
    """Mass per length, EA and EI at the points xi = x / L: the bare pipe with fluid, plus the two layers'
    mass (and, with piezo_stiffness, their stiffness) strictly inside the patch (xa, xb)."""
    on_patch = (xi > xa) & (xi < xb) if p.has_piezo else np.zeros(xi.shape, dtype=bool)
    mu = np.full(xi.shape, p.pipe_mass_per_length + p.fluid_mass_per_length)
    mu[on_patch] += p.piezo_mass_per_length
    EA = np.full(xi.shape, p.EA)
    EI = np.full(xi.shape, p.EI)
    if p.piezo_stiffness:
        EA[on_patch] += p.piezo_EA
        EI[on_patch] += p.piezo_EI
    return mu, EA, EI


def _structure(p: PlantParameters, xa: float, xb: float) -> _basis.Structure:
    """The non-rotating, flow-free stepped cantilever the ``patch`` basis takes its modes from."""
    edges = sorted({0.0, 1.0, *([b for b in (xa, xb) if 0.0 < b < 1.0] if p.has_piezo else [])})
    mu, _, EI = _section(p, 0.5 * (np.array(edges[:-1]) + np.array(edges[1:])), xa, xb)
    return _basis.Structure(tuple(edges), tuple(EI), tuple(mu), p.m_tip / p.L, (xa, xb) if p.has_piezo else None)


class PipeModel:
    """Pure numerical plant model: parameters and mode count in, residual/mass/outputs out (numpy only).

    Generalised coordinates: q = [q1 (stretch s, n), q2 (lateral w2, n)], metres.
    Voltage channels: two per patch, channel 0 is the layer on the +j side, channel 1 the -j side.
    """

    N_CHANNELS = 2

    def __init__(self, params: PlantParameters | None = None, n_modes: int = 3, basis: str = "auto"):
        if params is None:
            params = PlantParameters()
        if not isinstance(n_modes, (int, np.integer)) or isinstance(n_modes, bool) or not 1 <= n_modes <= 20:
            raise InputError(f"n_modes = {n_modes!r} is not accepted; accepted: an integer in [1, 20]")
        self.params = p = params
        self.n = n = int(n_modes)
        self.ndof = 2 * n
        self.n_channels = self.N_CHANNELS
        L = p.L
        xa = p.piezo_x0 / L
        xb = (p.piezo_x0 + p.piezo_length) / L
        breaks = [xa, xb] if p.has_piezo else []
        structure = _structure(p, xa, xb) if _basis.resolve_basis(basis) == "patch" else None
        self.basis, funcs = _basis.trial_functions(n, basis, structure)
        self._funcs = funcs

        # -- quadrature on [0, L], split at the patch edges so that piecewise data are integrated exactly
        # (for the piecewise patch basis, of degree n + PATCH_EXTRA_DEGREE, up to its quartic terms)
        per_segment = 2 * n + 6
        if self.basis == "patch":
            per_segment = max(per_segment, 2 * (n + _basis.PATCH_EXTRA_DEGREE) - 1)
        xi, wxi = _basis.gauss_segments(breaks, per_segment)
        x = L * xi
        w = L * wxi
        self.x_quad, self.w_quad = x, w
        mu, EA, EI = _section(p, xi, xa, xb)

        # -- shape-function tables (x-derivatives: d/dx = (1/L) d/dxi)
        P = _basis.evaluate(funcs, xi)  # same functions for s (phi1) and w2 (phi2), seed Eq. 43
        D = _basis.evaluate(funcs, xi, 1) / L
        DD = _basis.evaluate(funcs, xi, 2) / L**2
        G = _basis.slope_gram_running(funcs, xi) / L  # int_0^x phi' phi'^T dx
        one = np.array([1.0])
        PL = _basis.evaluate(funcs, one)[0]
        DL = _basis.evaluate(funcs, one, 1)[0] / L
        GL = _basis.slope_gram_running(funcs, one)[0] / L
        self.P, self.D, self.DD, self.G = P, D, DD, G
        self.P_tip, self.D_tip, self.G_tip = PL, DL, GL

        # -- inertia points: the quadrature points plus the tip mass as a point at x = L (last row)
        self.K = len(x)
        self._Pin = np.vstack([P, PL])
        self._Gin = np.concatenate([G, GL[None]], axis=0)
        self._Xin = p.r_hub + np.append(x, L)
        self._mu_in = np.append(mu * w, p.m_tip)
        self._Mw = p.fluid_mass_per_length * w
        self._Gin2 = self._Gin.reshape(-1, n)  # 2-D view for fast matrix products
        self._muPin = self._Pin * self._mu_in[:, None]
        self._M_rigid = self._muPin.T @ self._Pin  # sum mu phi phi^T (pipe, fluid, piezo, tip)
        self._b_rx = self._muPin.T @ self._Xin  # sum mu phi (r + x)
        self._K_cf = np.einsum("k,k,kab->ab", self._mu_in, self._Xin, self._Gin)  # sum mu (r + x) G
        self._P_Mw = self.P.T @ self._Mw  # int M_f phi
        self._PinT = np.ascontiguousarray(self._Pin.T)
        self._PT = np.ascontiguousarray(self.P.T)
        self._DT = np.ascontiguousarray(self.D.T)
        self.mass_per_length = mu

        # -- linear elastic stiffness (seed Eqs. 8, 10)
        K11 = (D * (EA * w)[:, None]).T @ D
        K22 = (DD * (EI * w)[:, None]).T @ DD
        self.K_elastic = np.block([[K11, np.zeros((n, n))], [np.zeros((n, n)), K22]])
        self._K_damp = p.damping_beta * self.K_elastic
        self._has_damping = p.damping_beta != 0.0

        # -- electromechanical coupling, seed Eqs. 15-17, one column per layer (channel)
        self.K_pea = np.zeros((2 * n, self.N_CHANNELS))
        if p.has_piezo:
            Pa, Pb = _basis.evaluate(funcs, np.array([xa, xb]))
            Da, Db = _basis.evaluate(funcs, np.array([xa, xb]), 1) / L
            for c, sign in enumerate((+1.0, -1.0)):
                z = sign * p.piezo_lever_arm
                self.K_pea[:n, c] = -p.piezo_e31 * p.piezo_width * (Pb - Pa)  # axial: layer strain s'
                self.K_pea[n:, c] = p.piezo_e31 * p.piezo_width * z * (Db - Da)  # bending: -z w2''
            self.capacitance = p.piezo_capacitance
        else:
            self.capacitance = 0.0

        self._U = p.U
        self._MU = p.fluid_mass_per_length * p.U
        self._absolute_end = p.end_velocity == "absolute"
        self._zero_v = np.zeros(self.N_CHANNELS)
        self._tip_rows = np.zeros((2, 2 * n))  # (s(L), w2(L)) = _tip_rows @ q
        self._tip_rows[0, :n] = PL
        self._tip_rows[1, n:] = PL
        self._v_limit = p.v_max * (1 + 1e-12)
        self._breakpoints = hub_breakpoints(p.t_spinup, p.spinup_profile)

    # ------------------------------------------------------------------------------------------
    def hub(self, t: float, left: bool = False) -> HubState:
        """Hub state at t (right limit at a jump of Omega_dot, left limit with ``left=True``)."""
        p = self.params
        return HubState(*hub_motion(t, p.omega, p.t_spinup, p.spinup_profile, left))

    @property
    def hub_breakpoints(self) -> tuple[float, ...]:
        """Times at which Omega_dot jumps (integrators stop and restart there)."""
        return self._breakpoints

    def residual(self, q, qd, qdd, Omega, Omega_dot, v_a=None):
        """Generalised force imbalance R (2n,) of the equations of motion; zero along a motion.

        This is the hot path of every integrator step, so the field values it needs are formed by two
        matrix products: phi-weighted (linear) and G-weighted (the s-w2 coupling of seed Eq. 7). With
        S the rotation by 90 degrees and p = (r + x + w1, w2) the position (docs/model.md section 4):

        - a_abs = J qdd + Jdot qd + 2 Om S J qd + Omd S p - Om^2 p,  force sum mu J^T a_abs;
        - v_B = J qd + Om S p (seed Eq. 4), the absolute pipe velocity used by the fluid terms.
        """
        n, K = self.n, self.K
        dot = np.dot  # a little faster than @ on these small arrays
        Om, Omd = Omega, Omega_dot
        Om2 = Om * Om
        q1, q2, q1d, q2d, q1dd, q2dd = q[:n], q[n:], qd[:n], qd[n:], qdd[:n], qdd[n:]
        GQ = dot(self._Gin2, np.array((q2, q2d)).T).reshape(K + 1, n, 2)  # int_0^x phi' phi'^T (q2, q2d)
        Gq = GQ[:, :, 0]
        # columns: a_x, a_y (without the r + x parts, added below as constants) and v_Bx, v_By
        Om_q2, Om_q1 = Om * q2, Om * q1
        lin = np.array((q1dd - 2.0 * Om * q2d - Omd * q2 - Om * Om_q1, q2dd + 2.0 * Om * q1d + Omd * q1 - Om * Om_q2,
                        q1d - Om_q2, q2d + Om_q1)).T
        geo = np.array((0.5 * Om * Om_q2 - q2dd, -2.0 * Om * q2d - 0.5 * Omd * q2, -q2d, -0.5 * Om_q2)).T
        Y = dot(self._Pin, lin) + dot(Gq, geo)  # (K+1, 4)
        mu = self._mu_in
        max_ = mu * (Y[:, 0] - dot(GQ[:, :, 1], q2d))
        FF = dot(self._PinT, np.array((max_, mu * Y[:, 1])).T)
        # constant-position parts: -Om^2 (r + x) in a_x, Omd (r + x) in a_y; the former through -(G q2)^T
        # gives the centrifugal stiffening Om^2 K_cf q2 (K_cf = sum mu (r + x) G)
        F1 = FF[:, 0] - Om2 * self._b_rx
        F2 = FF[:, 1] + Omd * self._b_rx - dot(max_, Gq) + Om2 * dot(self._K_cf, q2)

        if self._MU != 0.0:
            U, MU, Mw = self._U, self._MU, self._Mw
            d, dd = dot(self.D, np.array((q2, q2d)).T).T  # w2', d/dt w2' at the pipe points
            vBx = Y[:K, 2]
            vBy = Y[:K, 3] + Om * self._Xin[:K]
            d2 = d * d
            a1 = Mw * (d * (dd + Om))
            # fluid relative-velocity terms of T_f (seed Eq. 5), its quartic U^2 term and W_c (Eq. 12)
            PF = dot(self._PT, np.array((a1, Mw * (dd - (0.5 * Om) * d2))).T)
            F1 = F1 - U * PF[:, 0]
            F2 = F2 + U * (dot(a1, Gq[:K]) + PF[:, 1] + Om * self._P_Mw) + dot(self._DT,
                Mw * (U * (d * vBx - vBy) - (U * U) * (d + 0.5 * d2 * d)))
            # discharge at the free end (seed Eq. 13): -M U (v_end + U w2') . delta p(L)
            dL = dot(self.D_tip, q2)
            if self._absolute_end:
                end_x = MU * Y[K, 2]
                F1 = F1 + end_x * self.P_tip
                F2 = F2 + (MU * (Y[K, 3] + Om * self._Xin[K] + U * dL)) * self.P_tip - end_x * Gq[K]
            else:
                F2 = F2 + (MU * (dot(self.P_tip, q2d) + U * dL)) * self.P_tip

        F = np.concatenate((F1, F2)) + dot(self.K_elastic, q)
        if self._has_damping:
            F = F + dot(self._K_damp, qd)
        if v_a is not None:
            F = F + dot(self.K_pea, v_a)
        return F

    # ------------------------------------------------------------------------------------------
    def mass_matrix(self, q) -> np.ndarray:
        """M(q) = sum mu J^T J (the residual is linear in qdd with this matrix)."""
        n = self.n
        Gq = (self._Gin2 @ q[n:]).reshape(self.K + 1, n)
        B = Gq * self._mu_in[:, None]
        out = np.empty((2 * n, 2 * n), dtype=np.result_type(q, float))
        out[:n, :n] = self._M_rigid
        out[:n, n:] = -self._muPin.T @ Gq
        out[n:, :n] = out[:n, n:].T
        out[n:, n:] = self._M_rigid + B.T @ Gq
        return out

    def jacobians(self, q, qd, qdd, Omega, Omega_dot, v_a=None):
        """Exact (dR/dq, dR/dqd, dR/dqdd) by complex-step differentiation (R is polynomial)."""
        h = 1e-30
        m = self.ndof
        out = []
        for which in range(3):
            J = np.empty((m, m))
            for j in range(m):
                args = [np.asarray(q, complex), np.asarray(qd, complex), np.asarray(qdd, complex)]
                args[which] = args[which].copy()
                args[which][j] += 1j * h
                J[:, j] = self.residual(*args, Omega, Omega_dot, v_a).imag / h
            out.append(J)
        return tuple(out)

    def newmark_tangent(self, q, qd, qdd, Omega, Omega_dot, v_a, beta_h2, gamma_h):
        """dR/da for q = q_pred + beta h^2 a, qd = qd_pred + gamma h a (one complex residual per column)."""
        h = 1e-30
        m = self.ndof
        T = np.empty((m, m))
        q = np.asarray(q, complex)
        qd = np.asarray(qd, complex)
        qdd = np.asarray(qdd, complex)
        for j in range(m):
            e = np.zeros(m, complex)
            e[j] = 1j * h
            T[:, j] = self.residual(q + beta_h2 * e, qd + gamma_h * e, qdd + e, Omega, Omega_dot, v_a).imag / h
        return T

    # ------------------------------------------------------------------------------------------
    def tip_lateral(self, q) -> float:
        """w2(L) (m)."""
        return float(self.P_tip @ q[self.n:])

    def tip_axial(self, q) -> float:
        """w1(L) = s(L) - 1/2 int_0^L w2'^2 (m), seed Eq. 7."""
        n = self.n
        q2 = q[n:]
        return float(self.P_tip @ q[:n] - 0.5 * (q2 @ self.G_tip @ q2))

    def sensor_voltages(self, q) -> np.ndarray:
        """Open-circuit voltage of each layer, v_s = K_pes^T q / C_p (seed Eq. 15, K_pes = K_pea)."""
        if self.capacitance == 0.0:
            return np.zeros(self.N_CHANNELS)
        return self.K_pea.T @ q / self.capacitance

    def lateral_shape(self, q, x) -> np.ndarray:
        """w2 at the given positions x (m)."""
        return _basis.evaluate(self._funcs, np.asarray(x, float) / self.params.L) @ q[self.n:]

    def jacobi_integral(self, q, qd, Omega) -> float:
        """Rotating-frame energy T2 - T0 + V; conserved for U = 0, constant Omega, no damping/control."""
        n = self.n
        Pin, Gin, mu = self._Pin, self._Gin, self._mu_in
        q2, q2d = q[n:], qd[n:]
        Gq = Gin @ q2
        vx = Pin @ qd[:n] - Gq @ q2d
        vy = Pin @ q2d
        X = self._Xin + Pin @ q[:n] - 0.5 * (Gq @ q2)
        w = Pin @ q2
        T2 = 0.5 * mu @ (vx * vx + vy * vy)
        T0 = 0.5 * Omega**2 * (mu @ (X * X + w * w))
        V = 0.5 * q @ self.K_elastic @ q
        return float(T2 - T0 + V)

    def check_voltages(self, v_a) -> np.ndarray:
        v = np.asarray(v_a, dtype=float).reshape(-1)
        if v.shape == (self.N_CHANNELS,) and math.isfinite(v @ v) and np.abs(v).max() <= self._v_limit:
            return v  # fast path: the common, valid case
        if v.shape != (self.N_CHANNELS,):
            raise InputError(f"v_a has {v.size} entries; accepted: {self.N_CHANNELS} (one per layer)")
        if not np.all(np.isfinite(v)):
            bad = int(np.flatnonzero(~np.isfinite(v))[0])
            raise InputError(f"v_a[{bad + 1}] = {v[bad]!r} is not accepted; accepted: a finite voltage in "
                             f"[-v_max, v_max] = [{-self.params.v_max:g}, {self.params.v_max:g}] V")
        over = np.flatnonzero(np.abs(v) > self._v_limit)
        if over.size:
            k = int(over[0])
            raise InputError(f"v_a[{k + 1}] = {v[k]:g} V is not accepted; accepted: [-v_max, v_max] = "
                             f"[{-self.params.v_max:g}, {self.params.v_max:g}] V")
        return v
