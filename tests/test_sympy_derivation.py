"""Independent symbolic derivation of the equations of motion, checked against ``PipeModel``.

The equations of motion are re-derived here from the energies of the seed (Khajehpour & Azadi 2015,
sections 2-2.3) with sympy, without using any of the numerical machinery of ``fmu_plant.model``:

- trial functions of seed Eq. 43 (the same family for the stretch s and the lateral deflection w2),
  built as exact polynomials in x (x-derivatives, not xi-derivatives);
- w1 = s - 1/2 int_0^x w2'^2 (seed Eq. 7) as an exact running integral;
- pipe point velocity in rotating components (seed Eq. 4) and fluid velocity (seed Eq. 5);
- T = 1/2 int mu_s |v_B|^2 + 1/2 m_tip |v_B(L)|^2 + 1/2 int M |v_f|^2, mu_s = rho A (+ the layers'
  mass rho_p * (their cross-section area) on the patch);
- V = 1/2 int [EA s'^2 + EI w2''^2] + (piezo_stiffness) 1/2 int_layers E_p (s' - z w2'')^2 dV;
- W_c = 1/2 M U^2 int w2'^2 (seed Eq. 12); discharge force at the free end (seed Eq. 13, absolute or
  relative end velocity);
- electric enthalpy H = - sum_c int_layer_c e31 (v_c/h_p) (s' - z w2'') dV
  - 1/2 sum_c int_layer_c eps33 (v_c/h_p)^2 dV; the coupling is dH/dq, the open-circuit sensor voltage
  is the root of dH/dv_c = 0 (zero collected charge Q_c = -dH/dv_c = (1/h_p) int D dV);
- Kelvin-Voigt damping beta * Hess(V) qd;
- a time-varying flow velocity U(t): the Lagrange operator's d/dt also differentiates U (rate U_dot), which
  gives the unsteady-flow terms; a tip force F along +j does the virtual work F delta w2(L);
- the hub torque: Lagrange's equation in the hub angle, d/dt(dT/dOmega) minus the open-system discharge
  work over both ends, -[M U (v_B + U tau) . (k x p)]_0^L, minus the moment of the tip force.

Every x- and z-integral is of a polynomial and is taken exactly over the rationals (sympy's sparse
polynomial rings); the Lagrange operator d/dt(dT/dqd) is applied with the chain rule in the symbols
(q, qd, qdd, Omega, Omega_dot). Material constants stay symbolic generators of the ring, so one
derivation per (n, geometry) serves every parameter case; the derived polynomials are then evaluated
numerically at random states and compared with ``PipeModel.residual`` and friends.

The derived properties (E A, rho A, ...) are computed here from the primitive fields of
``PlantParameters``, not taken from its properties.
"""
from __future__ import annotations

import functools
import math
from fractions import Fraction

import numpy as np
import pytest
from sympy.polys.domains import QQ
from sympy.polys.rings import ring

from fmu_plant import PipeModel, PlantParameters

RTOL = 1e-9

# material generators of the ring (numerical values are substituted at evaluation time)
MATERIAL = ("mu_p", "M", "m_tip", "rho_p", "EA", "EI", "E_p", "e31", "eps33", "U", "beta")


def _q(value: float):
    """Exact rational (ring domain QQ) of the decimal the float prints as (within 1 ulp of the float)."""
    fr = Fraction(repr(float(value)))
    return QQ(fr.numerator, fr.denominator)


# --------------------------------------------------------------------------------------------------
# polynomial helpers on a sympy sparse ring
# --------------------------------------------------------------------------------------------------
def _integrate(R, p, k, a, b):
    """int_a^b p d(gen_k), exact; a and b are rationals."""
    out = {}
    for monom, coeff in p.items():
        e = monom[k]
        m = list(monom)
        m[k] = 0
        m = tuple(m)
        val = coeff * QQ(b ** (e + 1) - a ** (e + 1)) / (e + 1)
        out[m] = out.get(m, QQ(0)) + val
    return R.from_dict({m: c for m, c in out.items() if c != 0}) if out else R.zero


def _running_integral(R, p, k):
    """int_0^gen_k p d(gen_k), exact."""
    out = {}
    for monom, coeff in p.items():
        m = list(monom)
        m[k] += 1
        out[tuple(m)] = coeff / (monom[k] + 1)
    return R.from_dict(out) if out else R.zero


def _at(R, p, k, value):
    """p with gen_k replaced by the rational value."""
    out = {}
    for monom, coeff in p.items():
        m = list(monom)
        e = m[k]
        m[k] = 0
        m = tuple(m)
        out[m] = out.get(m, QQ(0)) + coeff * QQ(value**e)
    return R.from_dict({m: c for m, c in out.items() if c != 0}) if out else R.zero


class _Compiled:
    """A ring polynomial compiled to (exponents, float coefficients) for fast numeric evaluation."""

    def __init__(self, p):
        items = list(p.items())
        if items:
            self.exps = np.array([m for m, _ in items], dtype=np.int64)
            self.coeffs = np.array([float(c) for _, c in items])
        else:
            self.exps = None
            self.coeffs = np.zeros(0)

    def __call__(self, vals: np.ndarray) -> float:
        if self.exps is None:
            return 0.0
        return float(self.coeffs @ np.prod(vals[None, :] ** self.exps, axis=1))


# --------------------------------------------------------------------------------------------------
# the derivation
# --------------------------------------------------------------------------------------------------
class Derivation:
    """Symbolic equations of motion for n modes and one (exact rational) geometry."""

    def __init__(self, n, L, r_hub, x0, Lp, b, h, r_out):
        self.n = n
        names = (["x", "z"] + [f"q_{j}" for j in range(2 * n)] + [f"qd_{j}" for j in range(2 * n)]
                 + [f"qdd_{j}" for j in range(2 * n)] + ["Om", "Omd", "v_0", "v_1", "Ud", "F"] + list(MATERIAL))
        R, *g = ring(",".join(names), QQ)
        self.R, self.names = R, names
        self.index = {nm: i for i, nm in enumerate(names)}
        G = dict(zip(names, g))
        X, Z = G["x"], G["z"]
        ix, iz = self.index["x"], self.index["z"]
        q = [G[f"q_{j}"] for j in range(2 * n)]
        qd = [G[f"qd_{j}"] for j in range(2 * n)]
        qdd = [G[f"qdd_{j}"] for j in range(2 * n)]
        Om, Omd = G["Om"], G["Omd"]
        Ud, F = G["Ud"], G["F"]  # flow rate dU/dt, tip force along +j
        v = [G["v_0"], G["v_1"]]
        mu_p, M, m_tip, rho_p = G["mu_p"], G["M"], G["m_tip"], G["rho_p"]
        EA, EI, E_p, e31, eps33, U, beta = (G[k] for k in ("EA", "EI", "E_p", "e31", "eps33", "U", "beta"))
        half = QQ(1, 2)
        zero = QQ(0)

        def dot(f):
            """Total time derivative by the chain rule (q, qd, Omega, U are the time-dependent symbols)."""
            out = f.diff(Om) * Omd + f.diff(U) * Ud
            for j in range(2 * n):
                out += f.diff(q[j]) * qd[j] + f.diff(qd[j]) * qdd[j]
            return out

        # trial functions, seed Eq. 43, as polynomials in x
        xi = X * (QQ(1) / L)
        phi = []
        for i in range(1, n + 1):
            bracket = 6 + i**2 * (1 - xi) ** 2 + i * (5 - 6 * xi + xi**2)
            phi.append(xi ** (1 + i) * bracket * QQ(1, i * (1 + i) * (2 + i) * (3 + i)))
        self.phi = phi
        s = sum((phi[i] * q[i] for i in range(n)), R.zero)
        w2 = sum((phi[i] * q[n + i] for i in range(n)), R.zero)
        sp, w2p = s.diff(X), w2.diff(X)
        w2pp = w2p.diff(X)
        w1 = s - half * _running_integral(R, w2p**2, ix)  # seed Eq. 7

        # velocities, seed Eqs. 4-5
        vBx = dot(w1) - Om * w2
        vBy = dot(w2) + Om * (QQ(r_hub) + X + w1)
        IB = vBx**2 + vBy**2
        vfx = vBx + U * (1 - half * w2p**2)
        vfy = vBy + U * w2p
        If = vfx**2 + vfy**2

        xa, xb = QQ(x0), QQ(x0 + Lp)
        LL = QQ(L)
        rr, hh, bb = QQ(r_out), QQ(h), QQ(b)
        layers = ((rr, rr + hh), (-(rr + hh), -rr))  # channel 0 on +j (z > 0), channel 1 on -j
        layer_area = sum((bb * (z1 - z0) for z0, z1 in layers), QQ(0))  # = 2 b h
        has_patch = Lp > 0

        # kinetic energy, seed Eq. 6
        T_struct = half * mu_p * _integrate(R, IB, ix, zero, LL) + half * m_tip * _at(R, IB, ix, LL)
        if has_patch:
            T_struct += half * rho_p * layer_area * _integrate(R, IB, ix, xa, xb)
        T_fluid = half * M * _integrate(R, If, ix, zero, LL)
        self.T = T_struct + T_fluid

        # potential energy, seed Eqs. 8 and 10 (the layers from the volume integral of E_p eps^2)
        V = half * _integrate(R, EA * sp**2 + EI * w2pp**2, ix, zero, LL)
        H_pz = R.zero
        H_el = R.zero
        if has_patch:
            for c, (z0, z1) in enumerate(layers):
                eps = sp - Z * w2pp
                V += half * E_p * bb * _integrate(R, _integrate(R, eps**2, iz, z0, z1), ix, xa, xb)
                field = v[c] * (QQ(1) / hh)
                H_pz -= e31 * field * bb * _integrate(R, _integrate(R, eps, iz, z0, z1), ix, xa, xb)
                H_el -= half * eps33 * field**2 * bb * (z1 - z0) * (xb - xa)
        self.V = V
        Wc = half * M * U**2 * _integrate(R, w2p**2, ix, zero, LL)  # seed Eq. 12

        # Lagrange operator, split by source so that every piece can be checked for resolution
        def lagrange(T):
            return [dot(T.diff(qd[j])) - T.diff(q[j]) for j in range(2 * n)]

        iU = self.index["U"]

        def by_U_degree(p):
            """[U^0 part, U^1 part, U^2 part] of a polynomial (everything here is at most quadratic in U)."""
            out = [R.zero, R.zero, R.zero]
            for monom, coeff in p.items():
                out[monom[iU]] += R.from_dict({monom: coeff})
            return out

        T_f_by_U = by_U_degree(T_fluid)
        parts = {
            "inertia_structure": lagrange(T_struct),
            "inertia_fluid_U0": lagrange(T_f_by_U[0]),
            "fluid_U1": lagrange(T_f_by_U[1]),
            "fluid_U2": lagrange(T_f_by_U[2]),
            "elastic": [V.diff(q[j]) for j in range(2 * n)],
            "follower_Wc": [-Wc.diff(q[j]) for j in range(2 * n)],
            "piezo": [H_pz.diff(q[j]) for j in range(2 * n)],
        }
        w2L_ = _at(R, w2, ix, LL)
        parts["tip_force"] = [-F * w2L_.diff(q[j]) for j in range(2 * n)]  # virtual work F delta w2(L)
        K_el = [[V.diff(q[j]).diff(q[k]) for k in range(2 * n)] for j in range(2 * n)]
        parts["damping"] = [beta * sum((K_el[j][k] * qd[k] for k in range(2 * n)), R.zero)
                            for j in range(2 * n)]

        # discharge at the free end, seed Eq. 13: R_end = -Q_end
        w1L, w2L = _at(R, w1, ix, LL), _at(R, w2, ix, LL)
        vBxL, vByL, w2pL = _at(R, vBx, ix, LL), _at(R, vBy, ix, LL), _at(R, w2p, ix, LL)
        w2dL = _at(R, dot(w2), ix, LL)
        self.end = {
            "absolute": [M * U * (vBxL * w1L.diff(q[j]) + (vByL + U * w2pL) * w2L.diff(q[j]))
                         for j in range(2 * n)],
            "relative": [M * U * (w2dL + U * w2pL) * w2L.diff(q[j]) for j in range(2 * n)],
        }

        # hub torque: generalised force of the hub angle theta (T depends on theta only through Omega)
        w2p0 = _at(R, w2p, ix, zero)
        flux = []
        for xe in (zero, LL):
            px, py = QQ(r_hub) + xe + _at(R, w1, ix, xe), _at(R, w2, ix, xe)
            ux = _at(R, vBx, ix, xe) + U * (1 - half * _at(R, w2p, ix, xe) ** 2)
            uy = _at(R, vBy, ix, xe) + U * _at(R, w2p, ix, xe)
            flux.append(M * U * (px * uy - py * ux))  # angular momentum flux (p x (v_B + U tau))_z
        H = self.T.diff(Om)
        self.angular_momentum = _Compiled(H)
        self.hub_torque = _Compiled(dot(H) + flux[1] - flux[0] - F * (QQ(r_hub) + LL + w1L))
        self.root_slope = _Compiled(w2p0)

        comp = self._compile
        self.parts = {k: comp(p) for k, p in parts.items()}
        self.end_c = {k: comp(p) for k, p in self.end.items()}
        # the part of the end force quadratic in U (for the isolated U^2 check)
        self.end_U2 = {k: comp([by_U_degree(p)[2] for p in vec]) for k, vec in self.end.items()}
        self.mass = [[_Compiled(self.T.diff(qd[j]).diff(qd[k])) for k in range(2 * n)] for j in range(2 * n)]
        self.tip_axial = _Compiled(w1L)
        self.tip_lateral = _Compiled(w2L)
        # Jacobi integral pieces: T0 = T(qd = 0), T2 = the part quadratic in qd
        iqd = [self.index[f"qd_{j}"] for j in range(2 * n)]
        T0, T2 = R.zero, R.zero
        for monom, coeff in self.T.items():
            deg = sum(monom[i] for i in iqd)
            if deg == 0:
                T0 += R.from_dict({monom: coeff})
            elif deg == 2:
                T2 += R.from_dict({monom: coeff})
        self.jacobi = _Compiled(T2 - T0 + V)
        # open-circuit sensor voltages: dH/dv_c = g_c - C_c v_c = 0
        self.sensor_g = [_Compiled(H_pz.diff(v[c])) for c in range(2)]
        self.sensor_C = [_Compiled(-H_el.diff(v[c]).diff(v[c])) for c in range(2)]
        self.K_pea = [[_Compiled(H_pz.diff(q[j]).diff(v[c])) for c in range(2)] for j in range(2 * n)]

    @staticmethod
    def _compile(vec):
        return [_Compiled(p) for p in vec]

    # -- numerical evaluation ------------------------------------------------------------------
    def values(self, mat: dict, q, qd, qdd, Om, Omd, v_a, Ud=0.0, F=0.0) -> np.ndarray:
        vals = np.zeros(len(self.names))
        n2 = 2 * self.n
        for j in range(n2):
            vals[self.index[f"q_{j}"]] = q[j]
            vals[self.index[f"qd_{j}"]] = qd[j]
            vals[self.index[f"qdd_{j}"]] = qdd[j]
        vals[self.index["Om"]] = Om
        vals[self.index["Omd"]] = Omd
        vals[self.index["Ud"]], vals[self.index["F"]] = Ud, F
        vals[self.index["v_0"]], vals[self.index["v_1"]] = v_a
        for k in MATERIAL:
            vals[self.index[k]] = mat[k]
        return vals

    def residual_parts(self, vals, end_velocity):
        out = {k: np.array([f(vals) for f in vec]) for k, vec in self.parts.items()}
        out["discharge_end"] = np.array([f(vals) for f in self.end_c[end_velocity]])
        return out

    def residual_U2_parts(self, vals, end_velocity):
        """The contributions quadratic in U: quartic |e|^2 term of T_f, W_c, U^2 part of the end force."""
        return {"fluid_U2": np.array([f(vals) for f in self.parts["fluid_U2"]]),
                "follower_Wc": np.array([f(vals) for f in self.parts["follower_Wc"]]),
                "discharge_end_U2": np.array([f(vals) for f in self.end_U2[end_velocity]])}


@functools.lru_cache(maxsize=None)
def _derivation(n, L, r_hub, x0, Lp, b, h, r_out) -> Derivation:
    return Derivation(n, _q(L), _q(r_hub), _q(x0), _q(Lp), _q(b), _q(h), _q(r_out))


def derivation_for(p: PlantParameters, n: int) -> Derivation:
    return _derivation(n, p.L, p.r_hub, p.piezo_x0, p.piezo_length, p.piezo_width, p.piezo_thickness,
                       p.r_out)


def material(p: PlantParameters) -> dict:
    """Material values from the primitive fields (independent of the PlantParameters properties)."""
    area = math.pi * (p.r_out**2 - p.r_in**2)
    inertia = math.pi / 4.0 * (p.r_out**4 - p.r_in**4)
    return {
        "mu_p": p.rho * area,
        "M": p.rho_fluid * math.pi * p.r_in**2,
        "m_tip": p.m_tip,
        "rho_p": p.piezo_rho,
        "EA": p.EI / inertia * area,
        "EI": p.EI,
        "E_p": p.piezo_E if p.piezo_stiffness else 0.0,
        "e31": p.piezo_e31,
        "eps33": p.piezo_eps33,
        "U": p.U,
        "beta": p.damping_beta,
    }


# --------------------------------------------------------------------------------------------------
# cases and states
# --------------------------------------------------------------------------------------------------
BASE = PlantParameters()
CASES = {
    "default": BASE,
    "relative_end": BASE.replace(end_velocity="relative"),
    "no_piezo_stiffness": BASE.replace(piezo_stiffness=False),
    "no_flow": BASE.replace(U=0.0),
    "bare": BASE.replace(piezo_length=0.0),
    "damped": BASE.replace(damping_beta=2.5e-3),
    # L != 1 exposes any confusion of d/dx with d/dxi; other hub radius, patch and tip mass too
    "geometry": BASE.replace(L=1.7, r_hub=0.3, piezo_x0=0.15, piezo_length=0.55, m_tip=0.35, U=1.3,
                             damping_beta=1e-3, piezo_width=0.03, piezo_thickness=0.8e-3),
}
MODES = (1, 2)
N_STATES = 3


def random_states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    m = 2 * n

    def signed(lo, hi, size=None):
        return rng.choice([-1.0, 1.0], size=size) * rng.uniform(lo, hi, size=size)

    for _ in range(N_STATES):
        yield dict(q=signed(1e-2, 1e-1, m), qd=signed(0.1, 1.0, m), qdd=signed(1.0, 10.0, m),
                   Omega=rng.uniform(1.5, 2.5) * rng.choice([-1.0, 1.0]), Omega_dot=signed(0.2, 0.8),
                   v_a=signed(50.0, 150.0, 2))


def _case_seed(name: str, n: int) -> int:
    return 1000 * n + sum(ord(ch) for ch in name)


def _tolerance(parts: dict) -> np.ndarray:
    """Per-equation tolerance: RTOL times the largest physical contribution to that equation."""
    scale = np.max(np.abs(np.stack(list(parts.values()))), axis=0)
    return RTOL * scale + 1e-300


ACTIVE = {  # contributions that must be nonzero (and resolved by the tolerance) in each case
    "inertia_structure": lambda p: True,
    "inertia_fluid_U0": lambda p: True,
    "elastic": lambda p: True,
    "fluid_U1": lambda p: p.U != 0,
    # the quartic term 1/8 M U^2 int w2'^4 is ~1e-9..1e-7 of the largest term here: it is resolved in
    # test_flow_U2_terms_isolated instead, where the terms quadratic in U are separated exactly
    "fluid_U2": lambda p: None,
    "follower_Wc": lambda p: p.U != 0,
    "discharge_end": lambda p: p.U != 0,
    "piezo": lambda p: p.piezo_length > 0,
    "damping": lambda p: p.damping_beta != 0,
    "tip_force": lambda p: None,  # F = 0 in these states: test_unsteady_flow_and_tip_force
}


# --------------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", list(CASES))
def test_residual_matches_symbolic_lagrange(case, n):
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    for st in random_states(n, _case_seed(case, n)):
        vals = d.values(mat, st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        parts = d.residual_parts(vals, p.end_velocity)
        expected = sum(parts.values())
        got = model.residual(st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        tol = _tolerance(parts)
        err = np.abs(got - expected)
        assert np.all(err <= tol), (
            f"{case}, n={n}: residual mismatch\n got      {got}\n expected {expected}\n"
            f" |diff|   {err}\n tol      {tol}\n state    {st}\n parts    {parts}")
        # the comparison must be able to see every active physical contribution: each one is far
        # above the tolerance in at least one equation, and inactive ones vanish identically
        for name, parts_vec in parts.items():
            active = ACTIVE[name](p)
            if active is None:
                continue
            if active:
                assert np.max(np.abs(parts_vec) / tol) > 1e2, (case, n, name, parts_vec, tol)
            else:
                assert np.all(parts_vec == 0.0), (case, n, name, parts_vec)


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "bare", "geometry"])
def test_residual_pieces_isolated(case, n):
    """Differences of the code's residual isolate single contributions: M qdd, K_pea v_a, flow terms."""
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    for st in random_states(n, _case_seed(case, n) + 7):
        q, qd, qdd, Om, Omd, va = st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"]
        vals = d.values(mat, q, qd, qdd, Om, Omd, va)
        # inertia: R(qdd) - R(0) = M(q) qdd, with M the Hessian of T in qd
        Mq = np.array([[f(vals) for f in row] for row in d.mass])
        got = model.residual(q, qd, qdd, Om, Omd, va) - model.residual(q, qd, 0 * qdd, Om, Omd, va)
        exp = Mq @ qdd
        assert np.allclose(got, exp, rtol=0, atol=RTOL * np.max(np.abs(exp))), (got, exp)
        # electromechanical: R(v_a) - R(0) = dH/dq
        vals0 = d.values(mat, q, qd, qdd, Om, Omd, (0.0, 0.0))
        exp = d.residual_parts(vals, p.end_velocity)["piezo"] - d.residual_parts(vals0, p.end_velocity)["piezo"]
        got = model.residual(q, qd, qdd, Om, Omd, va) - model.residual(q, qd, qdd, Om, Omd, np.zeros(2))
        scale = max(np.max(np.abs(exp)), 1e-300)
        assert np.allclose(got, exp, rtol=0, atol=RTOL * scale), (got, exp)
        # flow: R(U) - R(U = 0), the whole U-dependent part in isolation
        pU0 = p.replace(U=0.0)
        exp_parts = d.residual_parts(vals, p.end_velocity)
        exp = (exp_parts["fluid_U1"] + exp_parts["fluid_U2"] + exp_parts["follower_Wc"]
               + exp_parts["discharge_end"])
        got = (model.residual(q, qd, qdd, Om, Omd, va)
               - PipeModel(pU0, n, basis="seed").residual(q, qd, qdd, Om, Omd, va))
        assert np.allclose(got, exp, rtol=0, atol=RTOL * np.max(np.abs(exp))), (got, exp)


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "relative_end", "geometry"])
def test_flow_U2_terms_isolated(case, n):
    """The code's residual is a quadratic polynomial in U, so (R(2U) - 2 R(U) + R(0)) / 2 is exactly its
    U^2 part: the quartic |e|^2 term of T_f, the follower work W_c and the U^2 part of the end force."""
    p = CASES[case]
    d = derivation_for(p, n)
    mat = material(p)
    models = [PipeModel(p.replace(U=k * p.U), n, basis="seed") for k in (0.0, 1.0, 2.0)]
    resolved = 0.0
    for st in random_states(n, _case_seed(case, n) + 5):
        args = (st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        r0, r1, r2 = (m.residual(*args) for m in models)
        got = 0.5 * (r2 - 2.0 * r1 + r0)
        vals = d.values(mat, *args)
        parts = d.residual_U2_parts(vals, p.end_velocity)
        exp = sum(parts.values())
        # RTOL of the largest U^2 term, or the round-off of the differenced full residuals (1e-13 of
        # the largest term of the full residual; it matters in the axial rows where the U^2 part is 0)
        full = d.residual_parts(vals, p.end_velocity)
        tol = np.maximum(_tolerance(parts), 1e-13 / RTOL * _tolerance(full))
        assert np.all(np.abs(got - exp) <= tol), (case, n, got, exp, tol, st)
        resolved = max(resolved, np.max(np.abs(parts["fluid_U2"]) / tol))
    assert resolved > 1e2, resolved  # the quartic term is seen


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "bare", "geometry"])
def test_mass_matrix_is_hessian_of_T(case, n):
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    for st in random_states(n, _case_seed(case, n) + 1):
        vals = d.values(mat, st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        exp = np.array([[f(vals) for f in row] for row in d.mass])
        got = model.mass_matrix(st["q"])
        assert np.allclose(got, exp, rtol=0, atol=RTOL * np.max(np.abs(exp))), (got, exp)
        assert np.allclose(exp, exp.T, rtol=0, atol=1e-14 * np.max(np.abs(exp)))
        assert np.all(np.linalg.eigvalsh(exp) > 0)


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "geometry"])
def test_tip_displacements(case, n):
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    for st in random_states(n, _case_seed(case, n) + 2):
        vals = d.values(mat, st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        w1L, w2L = d.tip_axial(vals), d.tip_lateral(vals)
        assert abs(model.tip_axial(st["q"]) - w1L) <= 1e-13 * max(np.max(np.abs(st["q"])), abs(w1L))
        assert abs(model.tip_lateral(st["q"]) - w2L) <= 1e-13 * max(np.max(np.abs(st["q"])), abs(w2L))
        # the shortening term -1/2 int w2'^2 matters at these amplitudes (the check would see it missing)
        q1 = st["q"][:n]
        s_L = sum(6.0 / (i * (1 + i) * (2 + i) * (3 + i)) * q1[i - 1] for i in range(1, n + 1))
        assert abs(w1L - s_L) > 1e6 * 1e-13 * max(np.max(np.abs(st["q"])), abs(w1L))


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["no_flow", "geometry"])
def test_jacobi_integral(case, n):
    """T2 - T0 + V at U = 0 (the code's jacobi_integral is documented for U = 0)."""
    p = CASES[case].replace(U=0.0)
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    for st in random_states(n, _case_seed(case, n) + 3):
        vals = d.values(mat, st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        exp = d.jacobi(vals)
        got = model.jacobi_integral(st["q"], st["qd"], st["Omega"])
        # scale: the largest of the three pieces (T2, T0 and V are each O(1..1e4) here)
        scale = max(abs(exp), 0.5 * mat["EA"] * np.max(np.abs(st["q"])) ** 2)
        assert abs(got - exp) <= RTOL * scale, (got, exp)


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "geometry"])
def test_sensor_voltages_and_coupling_matrix(case, n):
    """Open-circuit voltage from zero collected charge; sign convention: v_s solves dH/dv_c = 0 with
    H = -sum int e31 (v/h) eps dV - 1/2 sum int eps33 (v/h)^2 dV, i.e. v_s = -e31 b int eps_mid dx / C."""
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    vals0 = d.values(mat, np.zeros(2 * n), np.zeros(2 * n), np.zeros(2 * n), 0.0, 0.0, (0.0, 0.0))
    K = np.array([[f(vals0) for f in row] for row in d.K_pea])
    assert np.allclose(model.K_pea, K, rtol=0, atol=1e-12 * np.max(np.abs(K))), (model.K_pea, K)
    C = np.array([f(vals0) for f in d.sensor_C])
    assert np.allclose(C, p.piezo_eps33 * p.piezo_width * p.piezo_length / p.piezo_thickness, rtol=1e-12)
    for st in random_states(n, _case_seed(case, n) + 4):
        vals = d.values(mat, st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], (0.0, 0.0))
        exp = np.array([g(vals) for g in d.sensor_g]) / C
        got = model.sensor_voltages(st["q"])
        assert np.allclose(got, exp, rtol=0, atol=1e-11 * np.max(np.abs(exp))), (got, exp)


@pytest.mark.parametrize("n", MODES)
def test_bare_pipe_has_no_electromechanics(n):
    p = CASES["bare"]
    model = PipeModel(p, n, basis="seed")
    q = np.full(2 * n, 0.05)
    assert np.all(model.K_pea == 0.0)
    assert np.all(model.sensor_voltages(q) == 0.0)


def test_derived_properties_match_primitive_formulas():
    p = CASES["geometry"]
    mat = material(p)
    b, h, r = p.piezo_width, p.piezo_thickness, p.r_out
    assert math.isclose(p.EA, mat["EA"], rel_tol=1e-14)
    assert math.isclose(p.pipe_mass_per_length, mat["mu_p"], rel_tol=1e-14)
    assert math.isclose(p.fluid_mass_per_length, mat["M"], rel_tol=1e-14)
    assert math.isclose(p.piezo_mass_per_length, 2 * p.piezo_rho * b * h, rel_tol=1e-14)
    assert math.isclose(p.piezo_EA, 2 * p.piezo_E * b * h, rel_tol=1e-14)
    assert math.isclose(p.piezo_EI, 2 * p.piezo_E * b * ((r + h) ** 3 - r**3) / 3, rel_tol=1e-12)


def _driven_states(n: int, seed: int):
    """random_states plus a flow rate U_dot and a tip force F (their own generator)."""
    rng = np.random.default_rng(seed + 99)
    for st in random_states(n, seed):
        yield dict(st, U_dot=rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 3.0),
                   F_tip=rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 10.0))


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "relative_end", "no_flow", "bare", "geometry"])
def test_unsteady_flow_and_tip_force(case, n):
    """R with U_dot and F_tip against the symbolic Lagrange equations in which d/dt also differentiates
    U; the difference R(U_dot, F) - R(0, 0) isolates the unsteady-flow and tip-force terms."""
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    resolved = 0.0
    for st in _driven_states(n, _case_seed(case, n) + 11):
        args = (st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        vals = d.values(mat, *args, st["U_dot"], st["F_tip"])
        parts = d.residual_parts(vals, p.end_velocity)
        got = model.residual(*args, U=p.U, U_dot=st["U_dot"], F_tip=st["F_tip"])
        tol = _tolerance(parts)
        assert np.all(np.abs(got - sum(parts.values())) <= tol), (case, n, got, sum(parts.values()), tol)
        base = d.residual_parts(d.values(mat, *args), p.end_velocity)
        exp = sum(parts.values()) - sum(base.values())
        got_d = got - model.residual(*args)
        assert np.all(np.abs(got_d - exp) <= tol), (case, n, got_d, exp, tol)
        # the unsteady-flow term is seen (its size is M U_dot int phi ~ 1 against tol ~ 1e-9 .. 1e-5)
        unsteady = parts["fluid_U1"] - base["fluid_U1"]
        resolved = max(resolved, np.max(np.abs(unsteady) / tol))
        assert np.max(np.abs(parts["tip_force"]) / tol) > 1e2
    assert resolved > 1e2, resolved


@pytest.mark.parametrize("n", MODES)
@pytest.mark.parametrize("case", ["default", "relative_end", "no_flow", "bare", "geometry"])
def test_hub_torque_and_angular_momentum(case, n):
    """hub_torque = d/dt dT/dOmega + [M U (v_B + U tau) x p]_0^L - F_tip (r + L + w1(L)), symbolic, at random
    states with every input nonzero (the discharge always with the absolute velocity)."""
    p = CASES[case]
    d = derivation_for(p, n)
    model = PipeModel(p, n, basis="seed")
    mat = material(p)
    for st in _driven_states(n, _case_seed(case, n) + 13):
        args = (st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], st["v_a"])
        vals = d.values(mat, *args, st["U_dot"], st["F_tip"])
        H = d.angular_momentum(vals)
        got_H = model.angular_momentum(st["q"], st["qd"], st["Omega"])
        assert abs(got_H - H) <= RTOL * abs(H), (got_H, H)
        exp = d.hub_torque(vals)
        got = model.hub_torque(st["q"], st["qd"], st["qdd"], st["Omega"], st["Omega_dot"], U=p.U,
                               U_dot=st["U_dot"], F_tip=st["F_tip"])
        # scale: the rigid-body part I Omega_dot is one of the largest pieces
        scale = max(abs(exp), abs(model.angular_momentum(0 * st["q"], 0 * st["qd"], 1.0) * st["Omega_dot"]))
        assert abs(got - exp) <= RTOL * scale, (case, n, got, exp)
        assert d.root_slope(vals) == 0.0  # clamped root: tau(0) = i, used by the model's root flux
