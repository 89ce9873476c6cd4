"""The defaults are converged (issue 13, section 1): ``PipeModel(params)`` with its default basis (``auto``)
and n = 3, as ``pipe-cosim modes``, the monolithic runner and the FMUs build it, against the same model
in the ``patch`` basis at n = 10 (the converged reference), in both plant configurations and the
full-length-layers layout, at the seed's four (omega, U) cases:

    first lateral frequency <= 0.5 %, second <= 1 %, steady tip deflection <= 2 %.

Where an independent solution exists (tests/independent.py: shooting over the segments of the stepped
pipe, no fmu_plant code) the defaults are also compared with it: the frequencies at rest and the steady
Coriolis lag of the linear, inextensible stepped pipe.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

try:
    from tests import independent as ind
    from tests.test_benchmarks_stepped import segments
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind
    from test_benchmarks_stepped import segments

CONFIGURATIONS = {
    "seed-appendix": dict(piezo_stiffness=False),
    "full": {},
    "layers-1m": dict(piezo_x0=0.0, piezo_length=1.0),
}
CASES = [(1.0, 0.5), (1.0, 1.0), (2.0, 0.5), (2.0, 1.0)]
TOLERANCE = {"first frequency": 5e-3, "second frequency": 1e-2, "steady tip deflection": 2e-2}


def lateral(model: PipeModel, Omega: float, q_eq=None):
    """(first, second lateral frequency in rad/s, equilibrium tip deflection) about the spinning equilibrium."""
    r = analysis.modal_analysis(model, q_eq, Omega)
    f = [float(z.imag) for z, kind in zip(r.eigenvalues, r.kinds) if kind == "lateral"]
    return f[0], f[1], r.tip_lateral


def test_auto_is_the_patch_basis():
    assert PipeModel(PlantParameters(), 3).basis == "patch"
    assert PipeModel(PlantParameters(piezo_stiffness=False), 3).basis == "patch"


@pytest.mark.parametrize("configuration", CONFIGURATIONS)
def test_defaults_against_the_n10_patch_model(configuration):
    worst = dict.fromkeys(TOLERANCE, 0.0)
    for omega, U in CASES:
        p = PlantParameters(omega=omega, U=U, **CONFIGURATIONS[configuration])
        got = lateral(PipeModel(p), omega)
        ref = lateral(PipeModel(p, 10, "patch"), omega)
        assert ref[2] < 0  # the lag has the sign of the Coriolis load -2 M_f Omega U
        for key, a, b in zip(TOLERANCE, got, ref):
            worst[key] = max(worst[key], abs(a / b - 1.0))
    for key, tol in TOLERANCE.items():
        assert worst[key] <= tol, (configuration, key, worst)


@pytest.mark.parametrize("configuration", CONFIGURATIONS)
def test_defaults_against_the_independent_stepped_pipe(configuration):
    """At rest: the first two lateral frequencies of the stepped cantilever (exact transfer matrices); spinning
    at omega = 1 rad/s with U = 0.5 m/s: the steady tip lag of the linear inextensible stepped pipe. The model
    keeps stretch and foreshortening, which the reference does not: O(mu Omega^2 L^2 / EA) and O((w/L)^2),
    below 1e-3 here."""
    p = PlantParameters(omega=1.0, U=0.5, **CONFIGURATIONS[configuration])
    model = PipeModel(p)
    rest = analysis.modal_analysis(model, np.zeros(model.ndof), 0.0)
    got = [float(z.imag) for z, k in zip(rest.eigenvalues, rest.kinds) if k == "lateral"][:2]
    exact = ind.stepped_frequencies(segments(p.replace(U=0.0)), m_tip=p.m_tip, count=2)
    assert np.allclose(got, exact, rtol=5e-3, atol=0.0), (got, exact)
    M = p.rho_fluid * math.pi * p.r_in**2
    lag = ind.stepped_static_tip(segments(p), m_tip=p.m_tip, Omega=p.omega, r=p.r_hub, MU2=M * p.U**2,
                                 q=-2.0 * M * p.omega * p.U)
    tip = model.tip_lateral(analysis.steady_state(model))
    assert lag < 0 and abs(tip / lag - 1.0) < 2e-2, (tip, lag)
