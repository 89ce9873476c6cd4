"""Benchmark 5 (DESIGN.md section 3): the Euler load of the spin-up.

At Omega = 0 with Omega_dot = alpha (static_response(model, 0, alpha)) every mass element at radius
r + x is loaded by -mu alpha (r + x) in j (the d'Alembert force of the tangential acceleration) and the
tip mass by -m_tip alpha (r + L). With Omega = 0 there is no centrifugal tension, so the lateral
deflection is the cantilever's response to the uniform load q0 = -mu alpha r, the linearly increasing
load q1 x / L with q1 = -mu alpha L, and the tip force P = -m_tip alpha (r + L) (closed forms):

    w(x) = q0 x^2 (6 L^2 - 4 L x + x^2) / (24 EI)            w(L) = q0 L^4 / (8 EI)
         + q1 x^2 (20 L^3 - 10 L^2 x + x^3) / (120 L EI)      w(L) = 11 q1 L^4 / (120 EI)
         + P x^2 (3 L - x) / (6 EI)                           w(L) = P L^3 / (3 EI)

No flow (U = 0; the water is still there as mass), no piezo, seed pipe. alpha = 1e-3 rad/s^2 keeps
|w| ~ 4e-5 L so that the model's geometric nonlinearity is < 1e-9 relative.

Without a tip mass the exact deflection is a quintic with w''(L) = w'''(L) = 0, inside the model's
trial space for n >= 2, so the model must reproduce it to round-off. A tip force makes w'''(L) =
-P/EI != 0, outside the trial space (every trial function has phi'''(L) = 0); the Ritz solution then
converges algebraically (error about 1e-6 at n = 10): tolerance 1e-5 and a convergence check.
"""
from __future__ import annotations

import numpy as np
import pytest

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

N_MODES = 10
ALPHA = 1e-3
BASE = PlantParameters(U=0.0, omega=0.0, spinup_profile="constant", piezo_length=0.0)


def exact_deflection(p: PlantParameters, alpha: float, x):
    x = np.asarray(x, float)
    L, EI, r = p.L, p.EI, p.r_hub
    mu = p.pipe_mass_per_length + p.fluid_mass_per_length
    q0 = -mu * alpha * r
    q1 = -mu * alpha * L
    P = -p.m_tip * alpha * (r + L)
    return (q0 * x**2 * (6 * L**2 - 4 * L * x + x**2) / (24 * EI)
            + q1 * x**2 * (20 * L**3 - 10 * L**2 * x + x**3) / (120 * L * EI)
            + P * x**2 * (3 * L - x) / (6 * EI))


def test_closed_form_tip_values():
    # The shape formulas above against the textbook tip values (guards the reference itself).
    p = BASE.replace(m_tip=0.3, r_hub=0.2)
    L, EI, r = p.L, p.EI, p.r_hub
    mu = p.pipe_mass_per_length + p.fluid_mass_per_length
    tip = (-mu * ALPHA * r * L**4 / (8 * EI) - 11 * mu * ALPHA * L * L**4 / (120 * EI)
           - p.m_tip * ALPHA * (r + L) * L**3 / (3 * EI))
    assert abs(exact_deflection(p, ALPHA, L) / tip - 1.0) < 1e-14


@pytest.mark.parametrize("r_hub", [0.05, 0.5])
@pytest.mark.parametrize("m_tip", [0.0, 0.1, 0.5])
def test_euler_load_static_deflection(r_hub, m_tip):
    p = BASE.replace(r_hub=r_hub, m_tip=m_tip)
    model = PipeModel(p, N_MODES, basis="modal")
    q = analysis.static_response(model, 0.0, ALPHA)
    x = np.linspace(0.1, 1.0, 10) * p.L
    w_model = model.lateral_shape(q, x)
    w_exact = exact_deflection(p, ALPHA, x)
    assert model.tip_lateral(q) < 0.0  # the pipe lags behind the accelerating hub
    tol = 1e-8 if m_tip == 0.0 else 1e-5
    rel = np.max(np.abs(w_model - w_exact)) / abs(w_exact[-1])
    assert rel < tol, (r_hub, m_tip, rel)
    assert abs(model.tip_lateral(q) / w_exact[-1] - 1.0) < tol
    # Linear in alpha and odd: decelerating the hub reverses the deflection.
    q_neg = analysis.static_response(model, 0.0, -ALPHA)
    assert abs(model.tip_lateral(q_neg) / -model.tip_lateral(q) - 1.0) < 1e-8


def test_tip_force_part_converges_with_n():
    p = BASE.replace(r_hub=0.05, m_tip=0.5)
    exact = exact_deflection(p, ALPHA, p.L)
    errs = []
    for n in (4, 6, 8, 10, 12):
        model = PipeModel(p, n, basis="modal")
        errs.append(abs(model.tip_lateral(analysis.static_response(model, 0.0, ALPHA)) / exact - 1.0))
    assert all(b < a for a, b in zip(errs[:-1], errs[1:])), errs
