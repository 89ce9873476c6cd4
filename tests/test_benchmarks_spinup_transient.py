"""Spin-up transient of the rotating-beam literature: Kane, Ryan & Banerjee (1987), also used by
Yoo, Ryan & Scott (1995) and Cai et al. (2004, the seed's Fig. 2 reference).

Beam: L = 10 m, EI = 14000 N m^2, mass 1.2 kg/m, EA = 2.8e7 N (A/I = 2000, here a solid section of
that ratio), no hub radius; smooth spin-up Omega = Omega_s (t/T - sin(2 pi t/T)/(2 pi)), T = 15 s.
Without geometric stiffening the linear model diverges for Omega_s = 4 rad/s; with it the chordwise tip
deflection dips to about -0.40 m and settles.

Reference: the independent linear model of tests/independent.py (exact cantilever modes, solve_ivp).
The plant model is extensible and keeps the foreshortening nonlinearity, so the two differ by
O((w/L)^2): the test checks that bound and that the difference shrinks quadratically with the deflection.
"""
import math

import numpy as np
import pytest

from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters

try:
    from tests import independent as ind
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind

L, EI, MU, T_SPIN = 10.0, 14000.0, 1.2, 15.0
TIMES = np.arange(0.5, 20.01, 0.5)


def kane_params(omega_s: float) -> PlantParameters:
    r_out = math.sqrt(2e-3)  # solid section with A/I = 4 / r^2 = 2000
    area = math.pi * r_out**2
    return PlantParameters(L=L, r_out=r_out, r_in=0.0, EI=EI, rho=MU / area, r_hub=0.0, rho_fluid=0.0, U=0.0,
                           omega=omega_s, t_spinup=T_SPIN, m_tip=0.0, piezo_length=0.0)


def model_history(omega_s: float, n_modes: int = 3, h: float = 2e-3) -> np.ndarray:
    model = PipeModel(kane_params(omega_s), n_modes)
    integ = NewmarkIntegrator(model)
    out = []
    for t in TIMES:
        integ.advance(float(t), h)
        out.append(model.tip_lateral(integ.q))
    return np.array(out)


@pytest.fixture(scope="module")
def histories():
    return {w: (model_history(w), ind.spinup_tip_history(L, EI, MU, 0.0, w, T_SPIN, TIMES)) for w in (2.0, 4.0)}


def test_kane_spinup_tip_deflection(histories):
    model, ref = histories[4.0]
    peak = np.max(np.abs(ref))
    assert 0.39 < peak < 0.41 and ref[np.argmax(np.abs(ref))] < 0  # lags the spin-up
    assert np.max(np.abs(model - ref)) < 2.0 * (peak / L) ** 2 * peak, np.max(np.abs(model - ref)) / peak
    assert np.max(np.abs(model[TIMES > T_SPIN + 1])) < 0.03 * peak  # settles after the spin-up


def test_difference_is_the_geometric_nonlinearity(histories):
    d = {w: np.max(np.abs(m - r)) / np.max(np.abs(r)) for w, (m, r) in histories.items()}
    peaks = {w: np.max(np.abs(r)) for w, (m, r) in histories.items()}
    expected = (peaks[4.0] / peaks[2.0]) ** 2  # relative difference ~ (w/L)^2
    assert 0.5 * expected < d[4.0] / d[2.0] < 2.0 * expected, (d, expected)
