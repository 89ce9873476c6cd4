"""Benchmark 6 (DESIGN.md section 3): the plain cantilever.

No rotation, no flow, no fluid, no piezo, no tip mass: the lateral frequencies must be
lambda_k^2 sqrt(EI / (m L^4)) with lambda_k the roots of cos(lambda) cosh(lambda) = -1, computed here
by root finding (tests/independent.py), and they must converge with the number of modes n.
"""
from __future__ import annotations

import math

import numpy as np

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

try:
    from tests import independent as ind
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind

PARAMS = PlantParameters(U=0.0, rho_fluid=0.0, omega=0.0, spinup_profile="constant", piezo_length=0.0,
                         m_tip=0.0)


def _exact():
    p = PARAMS
    scale = math.sqrt(p.EI / (p.pipe_mass_per_length * p.L**4))
    return np.array(ind.cantilever_lambdas(3)) ** 2 * scale


def _model_lateral(n):
    r = analysis.modal_analysis(PipeModel(PARAMS, n, basis="modal"))
    lat = np.array([z for z, k in zip(r.eigenvalues, r.kinds) if k == "lateral"])
    return lat


def test_characteristic_roots_are_the_classical_values():
    # Guards the independent solver itself against the textbook values.
    np.testing.assert_allclose(ind.cantilever_lambdas(3), [1.87510407, 4.69409113, 7.85475744], rtol=0, atol=1e-8)


def test_cantilever_frequencies_n10():
    exact = _exact()
    lat = _model_lateral(10)
    assert len(lat) >= 3
    freq = lat[:3].imag
    rel = np.abs(freq / exact - 1.0)
    assert rel[0] < 1e-6 and rel[1] < 1e-6 and rel[2] < 1e-5, rel
    # Undamped, conservative: purely imaginary eigenvalues.
    assert np.all(np.abs(lat[:3].real) <= 1e-9 * np.abs(lat[:3])), lat[:3]


def test_cantilever_frequencies_converge_with_n():
    exact = _exact()
    errors = []
    for n in range(3, 11):
        lat = _model_lateral(n)
        errors.append(np.abs(lat[:3].imag / exact - 1.0))
    errors = np.array(errors)  # (n, mode)
    # Nested Ritz spaces: the error of each mode must shrink with n until it reaches round-off.
    for k in range(3):
        e = errors[:, k]
        for a, b in zip(e[:-1], e[1:]):
            if a > 1e-11:
                assert b < a, (k, e)
    # The third mode is coarse with few modes and good with many (shows real convergence).
    assert errors[0, 2] > 1e-2 and errors[-1, 2] < 1e-5, errors[:, 2]
