"""Benchmarks 1 and 2 (DESIGN.md section 3): the non-rotating cantilevered pipe conveying fluid.

    EI w'''' + M U^2 w'' + 2 M U w_dot' + (m + M) w_ddot = 0,   w(0) = w'(0) = 0, w''(L) = w'''(L) = 0

Reference: the exact characteristic determinant of this PDE (tests/independent.py), written out and
solved in the test suite; nothing is compared with numbers printed by the model.

1. Flutter onset u_cr(beta) (Gregory & Paidoussis 1966), u = U L sqrt(M/EI), beta = M/(m+M), against
   the model's onset found by root finding on U of its largest lateral growth rate; plus the complex
   frequencies below the onset.
2. Flow damping at small U: first-order perturbation gives Re(lambda_k) = -2 beta U / L for every
   clamped-free mode (symmetric part of the flow damping M U phi_k(L)^2, phi_k(L)^2 = 4 for modes
   normalised to int phi^2 = L).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

try:
    from tests import independent as ind
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind

N_MODES = 10
BASE = PlantParameters(omega=0.0, spinup_profile="constant", piezo_length=0.0, m_tip=0.0, U=0.0)


def params_for_beta(beta: float) -> PlantParameters:
    """Seed geometry and EI; water; the pipe density chosen so that M/(m+M) = beta."""
    rho_fluid = 1000.0
    a_in = math.pi * BASE.r_in**2
    rho = rho_fluid * a_in / BASE.area * (1.0 - beta) / beta
    p = BASE.replace(rho=rho, rho_fluid=rho_fluid)
    assert abs(p.mass_ratio - beta) < 1e-14
    return p


def U_of_u(p: PlantParameters, u: float) -> float:
    return u * math.sqrt(p.EI / p.fluid_mass_per_length) / p.L


def time_scale(p: PlantParameters) -> float:
    """sqrt(EI / ((m + M) L^4)): lambda (rad/s) = i w * time_scale, w of the determinant."""
    return math.sqrt(p.EI / ((p.pipe_mass_per_length + p.fluid_mass_per_length) * p.L**4))


def model_w(p: PlantParameters, u: float) -> np.ndarray:
    """The model's lateral eigenvalues as the determinant's nondimensional w = -i lambda / scale."""
    q = p.replace(U=U_of_u(p, u))
    r = analysis.modal_analysis(PipeModel(q, N_MODES, basis="modal"))
    lat = np.array([z for z, k in zip(r.eigenvalues, r.kinds) if k == "lateral"], complex)
    return -1j * lat / time_scale(q)


def model_growth(p: PlantParameters, u: float) -> float:
    """Largest Re(lambda) of the lateral modes, nondimensional (= -min Im(w))."""
    return float(np.max(-model_w(p, u).imag))


def nearest_relative_error(w_model: np.ndarray, w_exact: complex) -> float:
    # Roots come in mirror pairs w, -conj(w); the model reports the one with Re(w) >= 0.
    w_exact = complex(abs(w_exact.real), w_exact.imag)
    return float(np.min(np.abs(w_model - w_exact)) / abs(w_exact))


# ----------------------------------------------------------------------------------------------
# 1. Flutter onset
# ----------------------------------------------------------------------------------------------
# beta where the Gregory-Paidoussis curve is single valued (the S-shaped jumps sit near 0.3 and
# 0.65-0.67; beta -> 0 is singular). The test also asserts single-valuedness from the determinant.
BETAS = (0.1, 0.2, 0.5)


@pytest.mark.parametrize("beta", BETAS)
def test_determinant_onset_is_single_valued(beta):
    u_cr, w_cr, mode, crossings = ind.pipe_flutter_onset(beta)
    # No restabilisation just above the onset (the S-shaped segments would show up here).
    later = [c for c in crossings if c[1] > u_cr and c[1] < 1.15 * u_cr]
    assert not later, crossings
    # Classical magnitudes (Gregory & Paidoussis 1966): loose anchor on the solver only.
    expected = {0.1: 4.75, 0.2: 5.59, 0.5: 9.32}[beta]
    assert abs(u_cr - expected) < 0.02, u_cr
    assert abs(w_cr.imag) < 1e-9 and w_cr.real > 0


@pytest.mark.parametrize("beta", BETAS)
def test_flutter_onset_matches_exact_determinant(beta):
    p = params_for_beta(beta)
    u_cr, w_cr, _, _ = ind.pipe_flutter_onset(beta)
    # The model must be stable everywhere below the onset (so that what we find is the onset) ...
    for u in np.linspace(0.1, 0.97, 12) * u_cr:
        assert model_growth(p, u) < 0.0, (beta, u)
    # ... and the crossing of its largest lateral growth rate must match the determinant's u_cr.
    lo, hi = 0.97 * u_cr, 1.03 * u_cr
    assert model_growth(p, lo) < 0 < model_growth(p, hi)
    u_model = brentq(lambda u: model_growth(p, u), lo, hi, xtol=1e-10, rtol=1e-10)
    assert abs(u_model / u_cr - 1.0) < 5e-3, (beta, u_model, u_cr)
    # Flutter frequency at the onset.
    w_model = model_w(p, u_model)
    assert nearest_relative_error(w_model, complex(w_cr.real, 0.0)) < 5e-3, (w_model[:4], w_cr)


@pytest.mark.parametrize("beta", BETAS)
@pytest.mark.parametrize("u", [0.0, 2.0])
def test_complex_frequencies_below_onset(beta, u):
    """First three branches of the determinant against the model's lateral eigenvalues."""
    p = params_for_beta(beta)
    w_model = model_w(p, u)
    u_path = np.linspace(0.0, u, 101) if u > 0 else np.array([0.0])
    for mode in (1, 2, 3):
        w_exact = ind.pipe_branch(mode, beta, u_path)[-1]
        if u == 0.0:
            assert abs(w_exact - ind.cantilever_lambdas(3)[mode - 1] ** 2) < 1e-9
        err = nearest_relative_error(w_model, w_exact)
        assert err < 1e-6, (beta, u, mode, w_exact, w_model[:4])


# ----------------------------------------------------------------------------------------------
# 2. Flow damping at small U (seed pipe with water, beta = 0.39)
# ----------------------------------------------------------------------------------------------
def test_small_flow_damps_every_mode_by_two_beta_U_over_L():
    p = BASE  # seed geometry, aluminium-like pipe, water
    beta = p.mass_ratio
    scale = time_scale(p)
    growth = {}
    for u in (0.01, 0.02):
        U = U_of_u(p, u)
        w_model = model_w(p, u)[:3]
        re_lambda = -w_model.imag * scale  # rad/s
        expected = -2.0 * beta * U / p.L
        # First-order perturbation: the same damping for every mode (second order is O(u^2)).
        np.testing.assert_allclose(re_lambda, expected, rtol=1e-5)
        # Exact determinant at the same u: Im(w) of each of the first three branches.
        w_exact = np.array([ind.pipe_root(lam * lam, u, beta) for lam in ind.cantilever_lambdas(3)])
        np.testing.assert_allclose(w_exact.imag, 2.0 * math.sqrt(beta) * u, rtol=1e-5)
        np.testing.assert_allclose(w_model.imag, w_exact.imag, rtol=1e-6)
        np.testing.assert_allclose(w_model.real, w_exact.real, rtol=1e-7)
        growth[u] = re_lambda
    # Proportional to M U: doubling U doubles the decay rate.
    np.testing.assert_allclose(growth[0.02] / growth[0.01], 2.0, rtol=1e-5)
