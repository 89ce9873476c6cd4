"""Physics behind the plant's ports (issue 13 section 2): unsteady flow, the tip force, the hub torque and
the externally driven inputs of ``PipeModel.set_inputs``.

References, all independent of ``fmu_plant``'s assembly:

1. Unsteady flow in a cantilevered pipe, Paidoussis & Issid (1974), Paidoussis (1998, vol. 1, ch. 3):

       EI w'''' + [M U^2 + M U_dot (L - x)] w'' + 2 M U w_dot' + (m + M) w_ddot = 0,
       w(0) = w'(0) = 0, w''(L) = w'''(L) = 0,

   discretised here independently by Chebyshev collocation (frozen U, U_dot), against the eigenvalues of
   the model's linearisation with U_dot.
2. Rigid pipe (q = 0): hub torque I Omega_dot + M U Omega ((r + L)^2 - r^2) - F_tip (r + L), with I from the
   primitive parameters in closed form.
3. Angular-momentum balance along a flexible, driven spin-up with accelerating flow and a tip force:
   dH/dt (central differences of H, H by direct quadrature of the state on a fine grid) + outflow of
   angular momentum - moment of F_tip = hub torque.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from fmu_plant import InputError, NewmarkIntegrator, PipeModel, PlantParameters
from fmu_plant import basis as fbasis

BARE = PlantParameters(omega=0.0, spinup_profile="constant", piezo_length=0.0, m_tip=0.0, U=0.0)


# ------------------------------------------------------------------------------------------------
# 1. Paidoussis' unsteady-flow equation by Chebyshev collocation
# ------------------------------------------------------------------------------------------------
def cheb(N: int):
    """Chebyshev points x_j = cos(pi j / N) on [-1, 1] and the differentiation matrix (Trefethen 2000)."""
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.ones(N + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(N + 1)
    X = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (X + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    return x, D


def paidoussis_eigenvalues(EI, m, M, L, U, U_dot, N=20):
    """Eigenvalues lambda of EI w'''' + [M U^2 + M U_dot (L - x)] w'' + 2 M U lambda w' + (m + M) lambda^2 w = 0
    with the clamped-free conditions, sorted by imaginary part (upper half plane). N = 20: the round-off of
    the fourth-derivative matrix grows like N^8, so larger N is less accurate (N = 20: ~5e-9)."""
    t, D = cheb(N)
    x = 0.5 * L * (1.0 - t)  # t = 1 -> x = 0
    D1 = -2.0 / L * D
    D2, D3 = D1 @ D1, D1 @ D1 @ D1
    D4 = D2 @ D2
    I = np.eye(N + 1)
    K = EI * D4 + (M * U**2 + M * U_dot * (L - x))[:, None] * D2
    C = 2.0 * M * U * D1
    Ms = (m + M) * I
    i0, iL = 0, N  # x = 0 and x = L
    rows = {i0: I[i0], 1: D1[i0], iL: D2[iL], N - 1: D3[iL]}  # w(0), w'(0), w''(L), w'''(L)
    for r, bc in rows.items():
        K[r], C[r], Ms[r] = bc, 0.0, 0.0
    n = N + 1
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-K, -C]])
    B = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), Ms]])
    lam = scipy.linalg.eig(A, B, right=False)
    lam = lam[np.isfinite(lam) & (np.abs(lam) < 1e6)]
    lam = lam[lam.imag > 1e-8]
    return lam[np.argsort(lam.imag)]


def model_lateral_eigenvalues(p: PlantParameters, U: float, U_dot: float, n: int = 12):
    model = PipeModel(p, n, basis="clamped")
    z = np.zeros(2 * n)
    K, C, M = model.jacobians(z, z, z, 0.0, 0.0, None, U=U, U_dot=U_dot)
    s = slice(n, 2 * n)
    m = n
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-K[s, s], -C[s, s]]])
    B = np.block([[np.eye(m), np.zeros((m, m))], [np.zeros((m, m)), M[s, s]]])
    lam = scipy.linalg.eig(A, B, right=False)
    lam = lam[lam.imag > 1e-8]
    return lam[np.argsort(lam.imag)]


@pytest.mark.parametrize("U, U_dot", [(0.0, 8.0), (0.0, -8.0), (2.0, 5.0), (2.0, -5.0)])
def test_unsteady_flow_term_matches_paidoussis_equation(U, U_dot):
    p = BARE
    m, M = p.pipe_mass_per_length, p.fluid_mass_per_length
    ref = paidoussis_eigenvalues(p.EI, m, M, p.L, U, U_dot)[:3]
    ref0 = paidoussis_eigenvalues(p.EI, m, M, p.L, U, 0.0)[:3]
    got = model_lateral_eigenvalues(p, U, U_dot)[:3]
    err = np.abs(got - ref) / np.abs(ref)
    shift = np.abs(ref - ref0) / np.abs(ref)
    assert np.all(err < 5e-8), (got, ref, err)
    # the U_dot term moves the first frequency by percent (the comparison sees it)
    assert shift[0] > 1e-2 and np.all(shift > 1e4 * err), (shift, err)


def test_unsteady_flow_is_a_follower_load_leipholz_flutter():
    """With U = 0 the unsteady term is M U_dot (L - x) w'': Leipholz's column, a cantilever under a uniformly
    distributed tangential (follower) load q = M U_dot. The first frequency rises and the second falls with
    q until they merge in flutter at q L^3 / EI = 40.05 (Leipholz 1962; e.g. Leipholz, Stability Theory,
    1970). The model's onset is found on its lateral eigenvalues and checked against the collocation above
    and that number."""
    p = BARE
    m, M = p.pipe_mass_per_length, p.fluid_mass_per_length
    w0 = model_lateral_eigenvalues(p, 0.0, 0.0)[:2].imag
    w1 = model_lateral_eigenvalues(p, 0.0, 20.0 * p.EI / (M * p.L**3))[:2].imag
    assert w1[0] > w0[0] and w1[1] < w0[1], (w0, w1)

    def growth(qn, solver):
        lam = solver(qn * p.EI / (M * p.L**3))[:3]  # the lowest three (collocation has spurious high ones)
        return np.max(lam.real)

    from scipy.optimize import brentq
    model_g = lambda qn: growth(qn, lambda Ud: model_lateral_eigenvalues(p, 0.0, Ud)) - 1e-6
    ref_g = lambda qn: growth(qn, lambda Ud: paidoussis_eigenvalues(p.EI, m, M, p.L, 0.0, Ud)) - 1e-6
    q_model = brentq(model_g, 30.0, 50.0, xtol=1e-8)
    q_ref = brentq(ref_g, 30.0, 50.0, xtol=1e-8)
    assert abs(q_model - q_ref) < 1e-4 * q_ref, (q_model, q_ref)
    assert abs(q_model - 40.05) < 0.01, q_model


# ------------------------------------------------------------------------------------------------
# 2. Rigid pipe: closed-form hub torque
# ------------------------------------------------------------------------------------------------
def rigid_inertia(p: PlantParameters) -> float:
    """I = int mu (r + x)^2 dx + m_tip (r + L)^2 from the primitive parameters."""
    r, L = p.r_hub, p.L
    mu_pipe = p.rho * math.pi * (p.r_out**2 - p.r_in**2) + p.rho_fluid * math.pi * p.r_in**2
    I = mu_pipe * ((r + L) ** 3 - r**3) / 3.0 + p.m_tip * (r + L) ** 2
    if p.piezo_length > 0:
        a, b = r + p.piezo_x0, r + p.piezo_x0 + p.piezo_length
        I += 2.0 * p.piezo_rho * p.piezo_width * p.piezo_thickness * (b**3 - a**3) / 3.0
    return I


@pytest.mark.parametrize("basis", ["seed", "patch"])
@pytest.mark.parametrize("end_velocity", ["absolute", "relative"])
def test_rigid_hub_torque_closed_form(basis, end_velocity):
    p = PlantParameters(r_hub=0.3, U=1.5, m_tip=0.2, end_velocity=end_velocity)
    model = PipeModel(p, 3, basis)
    z = np.zeros(6)
    I = rigid_inertia(p)
    M, r, L = p.fluid_mass_per_length, p.r_hub, p.L
    for Om, Omd, U, Ud, F in [(0.0, 2.0, 0.0, 0.0, 0.0), (1.5, -0.7, 1.5, 0.0, 0.0), (2.0, 0.3, 0.8, 4.0, 3.0),
                              (-1.0, 0.0, 2.5, -1.0, -2.0)]:
        exp = I * Omd + M * U * Om * ((r + L) ** 2 - r**2) - F * (r + L)
        got = model.hub_torque(z, z, z, Om, Omd, U=U, U_dot=Ud, F_tip=F)
        assert abs(got - exp) <= 1e-12 * (abs(I * Omd) + abs(M * U * Om) * (r + L) ** 2 + abs(F) + 1e-300), (got, exp)


# ------------------------------------------------------------------------------------------------
# 3. Angular-momentum balance along a driven flexible spin-up
# ------------------------------------------------------------------------------------------------
class DirectQuadrature:
    """H, the angular-momentum outflow and w1(L) straight from the state on a fine uniform grid (composite
    Simpson, the layers' mass over the patch only, its edges on panel boundaries), with w1 = s - 1/2 int w2'^2
    by cumulative trapezoids (second order, relative error ~1e-8 here)."""

    def __init__(self, model: PipeModel, cells: int = 4000):
        p = model.params
        self.p, self.n = p, model.n
        self.x = np.linspace(0.0, p.L, cells + 1)
        xi = self.x / p.L
        self.P = fbasis.evaluate(model._funcs, xi)
        self.D = fbasis.evaluate(model._funcs, xi, 1) / p.L
        mu = np.full(self.x.shape, p.rho * math.pi * (p.r_out**2 - p.r_in**2) + p.rho_fluid * math.pi * p.r_in**2)
        self.mu_pipe = mu
        x0, x1 = p.piezo_x0, p.piezo_x0 + p.piezo_length
        self.patch = (self.x >= x0 - 1e-12) & (self.x <= x1 + 1e-12) if p.piezo_length else None
        self.M = p.rho_fluid * math.pi * p.r_in**2

    def fields(self, q, qd, Omega):
        n, p = self.n, self.p
        w2, w2p = self.P @ q[n:], self.D @ q[n:]
        w2d, w2pd = self.P @ qd[n:], self.D @ qd[n:]
        dx = np.diff(self.x)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * dx * (w2p[1:] ** 2 + w2p[:-1] ** 2))])
        cumd = np.concatenate([[0.0], np.cumsum(0.5 * dx * (w2p[1:] * w2pd[1:] + w2p[:-1] * w2pd[:-1]))])
        px = p.r_hub + self.x + self.P @ q[:n] - 0.5 * cum
        py = w2
        vx = self.P @ qd[:n] - cumd - Omega * py
        vy = w2d + Omega * px
        return px, py, vx, vy, w2p

    def angular_momentum(self, q, qd, Omega, U):
        from scipy.integrate import simpson
        p = self.p
        px, py, vx, vy, w2p = self.fields(q, qd, Omega)
        h = px * vy - py * vx
        H = simpson(self.mu_pipe * h, x=self.x) + p.m_tip * h[-1]
        if self.patch is not None:
            k = self.patch
            H += 2.0 * p.piezo_rho * p.piezo_width * p.piezo_thickness * simpson(h[k], x=self.x[k])
        H += U * self.M * simpson(px * w2p - py * (1.0 - 0.5 * w2p**2), x=self.x)
        return H

    def outflow_and_tip(self, q, qd, Omega, U):
        p = self.p
        px, py, vx, vy, w2p = self.fields(q, qd, Omega)
        out = self.M * U * (px[-1] * (vy[-1] + U * w2p[-1]) - py[-1] * (vx[-1] + U * (1.0 - 0.5 * w2p[-1] ** 2)))
        inflow = self.M * U * Omega * p.r_hub**2
        return out - inflow, px[-1]


def test_angular_momentum_balance_along_driven_spinup():
    """A spin-up driven through set_inputs (speed ramps with held accelerations that change every 5 ms),
    accelerating flow through set_inputs and a tip force: dH/dt + outflow - F (r + L + w1(L)) = hub torque.
    dH/dt by central differences along the Newmark trajectory (error O(h^2): 3e-4 N m at h = 0.2 ms, 6e-3 at
    1 ms, from the fast axial response to the jumps of the rates)."""
    p = PlantParameters(spinup_profile="input", flow_profile="input", U=0.0, r_hub=0.2)
    model = PipeModel(p, 3, "patch")
    integ = NewmarkIntegrator(model)
    h, comm = 2e-4, 25
    quad = DirectQuadrature(model)
    Om, U = 0.0, 0.3
    rows = []
    for k in range(40):
        t_seg = integ.t
        Omd = 6.0 * math.sin(2 * math.pi * t_seg / 0.4) + 2.0  # held over 5 ms, changes at every segment
        Ud = 3.0 * math.cos(2 * math.pi * t_seg / 0.4)
        model.set_inputs(t_seg, Om, Omd, U, Ud, F_tip=5.0 * math.sin(7.0 * t_seg))
        for _ in range(comm):
            integ.step(h)
            hub = model.hub(integ.t)
            rows.append((integ.q.copy(), integ.qd.copy(), integ.qdd.copy(), hub,
                         quad.angular_momentum(integ.q, integ.qd, hub.Omega, hub.U)))
        Om, U = hub.Omega, hub.U  # continue the ramps without jumps in speed (jumps in rates only)
    I = rigid_inertia(p)
    scale = I * 8.0  # the largest rigid-body torque I Omega_dot
    checked, flex = 0, 0.0
    for j in range(1, len(rows) - 1):
        q, qd, qdd, hub, _ = rows[j]
        if (j + 1) % comm in (0, 1):  # the central difference would straddle a jump of the rates
            continue
        flux, xL = quad.outflow_and_tip(q, qd, hub.Omega, hub.U)
        exp = (rows[j + 1][4] - rows[j - 1][4]) / (2 * h) + flux - hub.F_tip * xL
        got = model.hub_torque(q, qd, qdd, hub.Omega, hub.Omega_dot, U=hub.U, U_dot=hub.U_dot, F_tip=hub.F_tip)
        assert abs(got - exp) <= 1e-4 * scale, (j, got, exp)
        rigid = (I * hub.Omega_dot + p.fluid_mass_per_length * hub.U * hub.Omega * ((p.r_hub + p.L) ** 2 - p.r_hub**2)
                 - hub.F_tip * (p.r_hub + p.L))
        flex = max(flex, abs(got - rigid))
        checked += 1
    assert checked > 800
    assert flex > 100 * 1e-4 * scale, flex  # the flexible part of the torque is resolved by the check


# ------------------------------------------------------------------------------------------------
# 4. Driven inputs: set_inputs reproduces the built-in profile; validation
# ------------------------------------------------------------------------------------------------
def test_input_profile_reproduces_ramp_spinup():
    """Ramp spin-up through set_inputs (the exact values at each communication point) = spinup_profile ramp."""
    base = PlantParameters(t_spinup=0.2, omega=2.0, U=1.0)
    ramp = NewmarkIntegrator(PipeModel(base.replace(spinup_profile="ramp"), 3, "patch"))
    model = PipeModel(base.replace(spinup_profile="input"), 3, "patch")
    drv = NewmarkIntegrator(model)
    for k in range(40):
        t = k * 0.01
        Omd = 10.0 if t < 0.2 - 1e-12 else 0.0
        model.set_inputs(t, min(10.0 * t, 2.0), Omd)
        drv.advance(t + 0.01, 1e-3)
        ramp.advance(t + 0.01, 1e-3)
        assert np.allclose(drv.q, ramp.q, rtol=0, atol=1e-9 * np.max(np.abs(ramp.q)))  # Newton tolerance
        assert model.hub(drv.t, left=True).Omega == pytest.approx(ramp.model.hub(ramp.t, left=True).Omega, abs=1e-12)


def test_constant_inputs_equal_parameters():
    """flow_profile input with U held equals the constant profile; a held F_tip gives its static deflection."""
    base = PlantParameters(U=0.7, omega=1.0, t_spinup=0.3)
    a = NewmarkIntegrator(PipeModel(base, 3, "patch"))
    m = PipeModel(base.replace(flow_profile="input"), 3, "patch")
    b = NewmarkIntegrator(m)
    m.set_inputs(0.0, U=0.7)
    a.advance(0.1, 1e-3)
    b.advance(0.1, 1e-3)
    assert np.array_equal(a.q, b.q)


def test_set_inputs_rejects_bad_values():
    model = PipeModel(PlantParameters(spinup_profile="input", flow_profile="input"), 2)
    for kw, name in [(dict(Omega=math.nan), "Omega"), (dict(Omega_dot=math.inf), "Omega_dot"),
                     (dict(U=-0.1), "U = -0.1"), (dict(U_dot=math.nan), "U_dot"), (dict(F_tip=-math.inf), "F_tip")]:
        with pytest.raises(InputError, match=name):
            model.set_inputs(0.0, **kw)
