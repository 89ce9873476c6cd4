"""Benchmark 3 (DESIGN.md section 3): rotating cantilever with hub radius and tip mass, no flow.

Chordwise (in-plane) lateral vibration about the spinning equilibrium at constant Omega:

    EI W'''' - (T W')' - mu (w^2 + Omega^2) W = 0
    T(x) = mu Omega^2 [r (L - x) + (L^2 - x^2)/2] + m_tip Omega^2 (r + L)
    W(0) = W'(0) = 0,  W''(L) = 0,  EI W'''(L) - T(L) W'(L) + m_tip (w^2 + Omega^2) W(L) = 0

(derivation: tension = centrifugal force of everything outboard of x, the tip mass included; in-plane
the centrifugal force also has the lateral component mu Omega^2 W (softening); the tip condition is
the lateral force balance of the point mass, m_tip (W_tt - Omega^2 W) = EI W''' - T W' at x = L).
Solved independently by shooting with solve_ivp (tests/independent.py), anchored on Wright et al.
(1982): flapwise first mode 3.6816 at gamma = 1 (r = 0, no tip mass), chordwise sqrt(flap^2 - gamma^2).

Why a thin pipe: the model's stretch s is extensible and Coriolis-coupled to the lateral motion
(2 mu Omega s_dot in the lateral equation, 2 mu Omega w_dot in the axial one) and its centrifugal
tension includes the static stretch; the inextensible ODE above has neither. Both effects are of
relative size (Omega / omega_axial)^2 ~ gamma^2 (I/A) / L^2: with the seed's radii (25/20 mm) they reach
2.5e-2 at gamma = 10. Here r_out = 0.5 mm, r_in = 0.4 mm (radius of gyration 0.32 mm), with the densities
raised so that the pipe and fluid masses per length are the seed's: the coupling is < 1e-5 and the
comparison at 1e-4 tests the centrifugal stiffening, softening, hub radius and tip-mass terms.

Number of modes: n = 12. All trial functions (seed Eq. 43 and the modal basis, same span) satisfy
W'''(L) = 0. With a tip mass the exact mode has a nonzero tip shear, so the tip-mass cases converge
only algebraically in n (about n^-5 for the third mode): at n = 10 the third-mode error of every
m_tip = 0.5 mu L case is 0.8e-4 .. 1.6e-4, at n = 12 it is 3e-5 .. 6e-5 (without a tip mass all
errors are < 5e-6 at either n). ``test_tip_mass_cases_converge`` shows that the remaining
discrepancy is discretisation, shrinking with n.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

try:
    from tests import independent as ind
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind

N_MODES = 12
SEED = PlantParameters()
MU_PIPE, MU_FLUID = SEED.pipe_mass_per_length, SEED.fluid_mass_per_length
R_OUT, R_IN = 0.5e-3, 0.4e-3


def thin_pipe(**changes) -> PlantParameters:
    a = math.pi * (R_OUT**2 - R_IN**2)
    a_in = math.pi * R_IN**2
    p = SEED.replace(r_out=R_OUT, r_in=R_IN, rho=MU_PIPE / a, rho_fluid=MU_FLUID / a_in, U=0.0,
                     spinup_profile="constant", piezo_length=0.0, m_tip=0.0)
    return p.replace(**changes)


def case_params(gamma: float, delta: float, alpha: float) -> tuple[PlantParameters, float]:
    p = thin_pipe()
    mu = p.pipe_mass_per_length + p.fluid_mass_per_length
    scale = math.sqrt(p.EI / (mu * p.L**4))
    p = p.replace(omega=gamma * scale, r_hub=delta * p.L, m_tip=alpha * mu * p.L)
    return p, scale


def model_lateral(p: PlantParameters, n: int = N_MODES) -> np.ndarray:
    r = analysis.modal_analysis(PipeModel(p, n, basis="modal"))
    return np.array([z for z, k in zip(r.eigenvalues, r.kinds) if k == "lateral"], complex)


GAMMAS = (1.0, 3.0, 6.0, 10.0)
DELTAS = (0.0, 1.0)
ALPHAS = (0.0, 0.5)


def test_shooting_solver_reproduces_wright_1982():
    flap = ind.rotating_frequencies(1.0, 0.0, 0.0, flapwise=True)
    assert abs(flap[0] - 3.6816) < 5e-5, flap
    chord = ind.rotating_frequencies(1.0, 0.0, 0.0)
    assert abs(chord[0] - math.sqrt(3.6816**2 - 1.0)) < 6e-5, chord
    # Non-rotating limit: cantilever values lambda^2.
    np.testing.assert_allclose(ind.rotating_frequencies(0.0, 0.0, 0.0),
                               np.array(ind.cantilever_lambdas(3)) ** 2, rtol=1e-9)


def test_model_matches_wright_anchor():
    p, scale = case_params(1.0, 0.0, 0.0)
    w = model_lateral(p)[0].imag / scale
    assert abs(w / math.sqrt(3.6816**2 - 1.0) - 1.0) < 3e-5, w


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("delta", DELTAS)
@pytest.mark.parametrize("gamma", GAMMAS)
def test_rotating_chordwise_frequencies(gamma, delta, alpha):
    p, scale = case_params(gamma, delta, alpha)
    lat = model_lateral(p)
    exact = np.array(ind.rotating_frequencies(gamma, delta, alpha))
    model = lat[:3].imag / scale
    rel = model / exact - 1.0
    assert np.all(np.abs(rel) < 1e-4), (gamma, delta, alpha, model, exact, rel)
    # Gyroscopic but conservative: no damping, no growth.
    assert np.all(np.abs(lat[:3].real) <= 1e-9 * np.abs(lat[:3])), lat[:3]
    # Centrifugal stiffening wins over the in-plane softening for every mode here (sanity on exact).
    if gamma > 1.0 and delta > 0.0 and alpha == 0.0:
        assert np.all(exact > np.array(ind.cantilever_lambdas(3)) ** 2)


@pytest.mark.parametrize("gamma,delta", [(6.0, 1.0), (10.0, 0.0)])
def test_tip_mass_cases_converge(gamma, delta):
    """With a tip mass the error of the third mode must decrease with n (discretisation, not physics)."""
    p, scale = case_params(gamma, delta, 0.5)
    exact = ind.rotating_frequencies(gamma, delta, 0.5)[2]
    errs = [abs(model_lateral(p, n)[2].imag / scale / exact - 1.0) for n in (8, 10, 12, 14)]
    assert all(b < a for a, b in zip(errs[:-1], errs[1:])), errs
    assert errs[-1] < 3e-5, errs
