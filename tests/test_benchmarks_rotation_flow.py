"""Benchmark 4 (DESIGN.md section 3): steady lateral deflection of the rotating pipe conveying fluid.

The fluid flowing outward at U in a frame spinning at Omega feels the Coriolis acceleration 2 Omega U j,
so the pipe carries the lateral load -2 M Omega U per unit length: it lags (w2 < 0 for Omega > 0).
The steady lateral equation (linear in w) is

    EI w'''' + M U^2 w'' - (T w')' - mu Omega^2 w = -2 M Omega U
    w(0) = w'(0) = 0,  w''(L) = 0,  EI w'''(L) - T(L) w'(L) + m_tip Omega^2 w(L) = -P_tip

with T(x) = mu Omega^2 [r (L - x) + (L^2 - x^2)/2] + m_tip Omega^2 (r + L) and P_tip = 0 for the
absolute end velocity. Note the M U^2 w'' term (centrifugal force of the fluid following the curved
pipe; with the discharge term it leaves the tip conditions unchanged): the brief's equation lacks it,
but it belongs to the steady state of a pipe conveying fluid, and it changes the deflection by O(u^2)
(4 % at u = 1); ``test_flow_centrifugal_term_matters`` shows that the tests can tell.

With end_velocity = 'relative' (seed Eq. 13 verbatim) the discharge work misses the hub part of the end
velocity, leaving the tip force P_tip = + M U Omega (r + L) in +j; the difference between the two
options must be the BVP response to that force alone.

Independent solution: superposition shooting with solve_ivp (tests/independent.py). The model is
nonlinear (foreshortening, quadratic fluid terms); the cases keep |w(L)| <~ 1e-3 L so that the linear
BVP is the exact reference to < 1e-6. Thin pipe (0.5/0.4 mm radii, seed masses per length) to make the
axial stretch and its coupling negligible, as in test_benchmarks_rotation.py.
"""
from __future__ import annotations

import math

import pytest

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

try:
    from tests import independent as ind
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind

N_MODES = 12
RTOL = 1e-4
SEED = PlantParameters()
MU = SEED.pipe_mass_per_length + SEED.fluid_mass_per_length  # seed pipe + water, kg/m
R_OUT, R_IN = 0.5e-3, 0.4e-3


def case_params(beta, gamma, u, delta, alpha, end_velocity="absolute") -> PlantParameters:
    """Thin pipe with mu = seed value, M = beta mu; Omega, U, r, m_tip from the nondimensional numbers."""
    a = math.pi * (R_OUT**2 - R_IN**2)
    a_in = math.pi * R_IN**2
    M = beta * MU
    p = SEED.replace(r_out=R_OUT, r_in=R_IN, rho=(MU - M) / a, rho_fluid=M / a_in,
                     spinup_profile="constant", piezo_length=0.0, end_velocity=end_velocity)
    EI, L = p.EI, p.L
    return p.replace(omega=gamma * math.sqrt(EI / (MU * L**4)), U=u * math.sqrt(EI / M) / L,
                     r_hub=delta * L, m_tip=alpha * MU * L)


def model_tip(p: PlantParameters, basis: str = "clamped", n_modes: int = N_MODES) -> float:
    model = PipeModel(p, n_modes, basis=basis)
    return model.tip_lateral(analysis.steady_state(model))


def bvp_tip(p: PlantParameters, load: float, tip_force: float, with_flow_centrifugal: bool = True) -> float:
    mu = p.pipe_mass_per_length + p.fluid_mass_per_length
    M = p.fluid_mass_per_length
    MU2 = M * p.U**2 if with_flow_centrifugal else 0.0
    return ind.static_lateral(p.L, p.EI, mu, p.omega, p.r_hub, p.m_tip, MU2, load, tip_force)


def coriolis_load(p: PlantParameters) -> float:
    return -2.0 * p.fluid_mass_per_length * p.omega * p.U


def relative_tip_force(p: PlantParameters) -> float:
    return p.fluid_mass_per_length * p.U * p.omega * (p.r_hub + p.L)


# The cases with a tip force in the exact solution (tip mass with tension or centrifugal m_tip Omega^2 w(L),
# or the seed's relative-velocity force) combined with u ~ 1 probe the free-end shear: every function of the
# seed's Eq. 43 span has zero tip shear (phi'''(L) = 0), so with the non-self-adjoint flow terms its Ritz
# error there decays only like ~n^-3.5 (n = 12: 1.2e-4 .. 5.9e-4; n = 20: 2e-5 .. 1e-4). The comparisons
# at RTOL therefore use the admissible 'clamped' basis (geometric conditions only), which converges
# spectrally; test_seed_span_converges_to_the_same_deflection checks that the seed's span tends to the
# same answer. The cases without a tip force agree to < 1e-6 in either basis.
#            beta     gamma  u     r/L   m_tip/(mu L)
CASES = {
    "seed-water-slow-hub": (SEED.mass_ratio, 0.006, 0.19, 0.05, 0.0),  # Omega = 0.01 rad/s, U = 0.5 m/s
    "stiffening+flow": (1e-6, 3.0, 1.0, 0.0, 0.0),
    "hub+fast+flow": (1e-6, 6.0, 2.0, 1.0, 0.0),
    "seed-tip-mass": (1e-6, 3.0, 1.0, 0.05, 0.031),  # seed hub; m_tip/(mu L) of the default 0.1 kg
    "heavy-tip-slow": (1e-4, 1.0, 0.2, 1.0, 0.5),
    "heavy-tip-fast": (1e-7, 6.0, 2.0, 1.0, 0.5),
}


@pytest.mark.parametrize("basis", ["clamped", "patch"])
@pytest.mark.parametrize("name", CASES)
def test_coriolis_deflection_absolute_end_velocity(name, basis):
    """Both spectrally converging bases (patch without a patch: the tip-mass cantilever's own modes)."""
    p = case_params(*CASES[name])
    w_model = model_tip(p, basis)
    w_exact = bvp_tip(p, coriolis_load(p), 0.0)
    assert w_exact < 0.0 and abs(w_exact) < 2e-3 * p.L  # lagging; small enough for the linear BVP
    assert abs(w_model / w_exact - 1.0) < RTOL, (name, w_model, w_exact, w_model / w_exact - 1.0)


@pytest.mark.parametrize("name", CASES)
def test_relative_end_velocity_adds_the_seed_tip_force(name):
    p = case_params(*CASES[name])
    w_abs = model_tip(p)
    w_rel = model_tip(p.replace(end_velocity="relative"))
    dw_exact = bvp_tip(p, 0.0, relative_tip_force(p))
    assert dw_exact > 0.0  # the spurious force pushes in +j, against the lag
    dw_model = w_rel - w_abs
    assert abs(dw_model / dw_exact - 1.0) < RTOL, (name, dw_model, dw_exact, dw_model / dw_exact - 1.0)


def test_deflection_lags_and_reverses_with_the_rotation():
    beta, gamma, u, delta, alpha = CASES["stiffening+flow"]
    p = case_params(beta, gamma, u, delta, alpha)
    w_pos = model_tip(p)
    w_neg = model_tip(p.replace(omega=-p.omega))
    assert w_pos < 0.0 < w_neg
    assert abs(w_neg / -w_pos - 1.0) < 1e-4


def test_flow_centrifugal_term_matters():
    """Sensitivity of the benchmark: dropping M U^2 w'' moves the reference far outside RTOL."""
    for name in ("stiffening+flow", "hub+fast+flow", "seed-tip-mass"):
        p = case_params(*CASES[name])
        full = bvp_tip(p, coriolis_load(p), 0.0)
        without = bvp_tip(p, coriolis_load(p), 0.0, with_flow_centrifugal=False)
        assert abs(without / full - 1.0) > 100 * RTOL, name


@pytest.mark.parametrize("name", ["stiffening+flow", "heavy-tip-fast"])
def test_independent_bvp_solvers_agree(name):
    """Shooting (solve_ivp) and collocation (solve_bvp) give the same reference deflections."""
    p = case_params(*CASES[name])
    mu = p.pipe_mass_per_length + p.fluid_mass_per_length
    MU2 = p.fluid_mass_per_length * p.U**2
    args = (p.L, p.EI, mu, p.omega, p.r_hub, p.m_tip, MU2)
    for load, force in ((coriolis_load(p), 0.0), (0.0, relative_tip_force(p))):
        a = ind.static_lateral(*args, load, force)
        b = ind.static_lateral_bvp(*args, load, force)
        assert abs(a / b - 1.0) < 1e-7, (name, a, b)


@pytest.mark.parametrize("name", ["seed-tip-mass", "heavy-tip-fast"])
def test_seed_span_converges_to_the_same_deflection(name):
    """The seed's Eq. 43 span (modal basis) converges algebraically to the exact tip-loaded answer."""
    p = case_params(*CASES[name])
    w_exact = bvp_tip(p, coriolis_load(p), 0.0)
    errors = [abs(model_tip(p, "modal", n) / w_exact - 1.0) for n in (6, 10, 16)]
    assert errors[0] > errors[1] > errors[2] and errors[2] < 2e-4, errors
