"""Benchmark: the pipe under stiff piezo layers is a stepped beam (seed Eq. 10 with the layers' stiffness).

Over the patch, the PZT-5A layers add 778 N m^2 to the pipe's 8.98 N m^2 and 0.24 kg/m to its 2.3 kg/m:
the true deflection has curvature kinks at the patch edges, which no global polynomial basis has, so the
seed's Eq. (43) basis and its modal/clamped variants converge only algebraically (test_seed_basis_...).
The ``patch`` basis (fmu_plant/basis.py: the structure's own modes in C1 piecewise polynomials with breaks
at the patch edges, plus the static shape of the layers' moment) is checked here against independent
solutions (tests/independent.py: shooting over the segments, no fmu_plant code):

* natural frequencies of the non-rotating, flow-free stepped cantilever with its tip mass;
* the layers' static tip deflection per volt, closed form: the two layers driven +V/-V put the constant
  moment M = 2 |e31| b_p (r_out + h_p/2) V on the patch only (the edge-moment pair of seed Eqs. 15-17),
  so w'' = M / EI_patch there, and w(L) = M / EI_patch * L_p * (L - x0 - L_p / 2);
* the steady lateral deflection of the spinning, fluid-conveying stepped pipe (Coriolis load).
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

LAYOUTS = {  # (piezo_x0, piezo_length) in m on the 1 m pipe
    "seed-layout": (0.4, 0.2),
    "root": (0.0, 0.2),
    "tip": (0.8, 0.2),
    "long": (0.1, 0.7),
    "full-length": (0.0, 1.0),
}


def params(layout: str, **changes) -> PlantParameters:
    x0, lp = LAYOUTS[layout]
    return PlantParameters(piezo_x0=x0, piezo_length=lp, **changes)


def segments(p: PlantParameters) -> list[tuple[float, float, float]]:
    """(length, EI, mass per length) of the bare and covered parts, from the primitive parameters."""
    mu = p.rho * math.pi * (p.r_out**2 - p.r_in**2) + p.rho_fluid * math.pi * p.r_in**2
    a, b = p.r_out, p.r_out + p.piezo_thickness
    ei_layers = 2.0 * p.piezo_E * p.piezo_width * (b**3 - a**3) / 3.0 if p.piezo_stiffness else 0.0
    mu_layers = 2.0 * p.piezo_rho * p.piezo_width * p.piezo_thickness
    x0, x1 = p.piezo_x0, p.piezo_x0 + p.piezo_length
    out = []
    for lo, hi, covered in ((0.0, x0, False), (x0, x1, True), (x1, p.L, False)):
        if hi - lo > 1e-12:
            out.append((hi - lo, p.EI + (ei_layers if covered else 0.0), mu + (mu_layers if covered else 0.0)))
    return out


def lateral_frequencies(model: PipeModel, count: int) -> list[float]:
    r = analysis.modal_analysis(model, np.zeros(model.ndof), 0.0)
    return [float(ev.imag) for ev, kind in zip(r.eigenvalues, r.kinds) if kind == "lateral"][:count]


def test_independent_solver_reproduces_the_tip_mass_cantilever():
    """The segment shooting on a uniform beam cut in three equals the classical tip-mass frequency equation."""
    EI, mu, L, R = 8.9782, 2.3, 1.0, 0.3
    got = ind.stepped_frequencies([(0.3, EI, mu), (0.45, EI, mu), (0.25, EI, mu)], m_tip=R * mu * L, count=3)
    lams = ind.tip_mass_cantilever_lambdas(R, 3)
    exact = [lam**2 * math.sqrt(EI / (mu * L**4)) for lam in lams]
    assert np.allclose(got, exact, rtol=1e-9, atol=0.0), (got, exact)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_patch_basis_frequencies_of_the_stepped_pipe(layout):
    p = params(layout, U=0.0)
    exact = ind.stepped_frequencies(segments(p), m_tip=p.m_tip, count=3)
    two = lateral_frequencies(PipeModel(p, 3, "patch"), 2)  # n = 3: two modes + the layers' static shape
    assert np.allclose(two, exact[:2], rtol=1e-9, atol=0.0), (two, exact)
    three = lateral_frequencies(PipeModel(p, 6, "patch"), 3)
    assert np.allclose(three, exact, rtol=1e-9, atol=0.0), (three, exact)


@pytest.mark.parametrize("basis", ["seed", "modal", "clamped"])
def test_seed_basis_is_far_from_the_stepped_pipe(basis):
    """Why the patch basis exists: the global polynomial bases at the seed's n = 3, and even at n = 8,
    miss the stepped pipe's first frequency by percents (the benchmark can tell)."""
    p = params("seed-layout", U=0.0)
    exact = ind.stepped_frequencies(segments(p), m_tip=p.m_tip, count=1)[0]
    for n in (3, 8) if basis != "seed" else (3,):
        w1 = lateral_frequencies(PipeModel(p, n, basis), 1)[0]
        assert w1 / exact - 1.0 > 0.04, (basis, n, w1, exact)


@pytest.mark.parametrize("stiffness", [True, False])
@pytest.mark.parametrize("layout", LAYOUTS)
def test_patch_basis_static_piezo_deflection_is_the_closed_form(layout, stiffness):
    p = params(layout, U=0.0, piezo_stiffness=stiffness)
    V = 1.0
    moment = 2.0 * abs(p.piezo_e31) * p.piezo_width * (p.r_out + 0.5 * p.piezo_thickness) * V
    ei_patch = [ei for length, ei, _ in segments(p)][0 if p.piezo_x0 == 0 else 1]
    exact = moment / ei_patch * p.piezo_length * (p.L - p.piezo_x0 - 0.5 * p.piezo_length)
    for n in (2, 3, 6):
        model = PipeModel(p, n, "patch")
        q = analysis.static_response(model, 0.0, 0.0, [V, -V])
        tip = model.tip_lateral(q)
        assert abs(abs(tip) / exact - 1.0) < 1e-9, (n, tip, exact)


@pytest.mark.parametrize("layout", ["seed-layout", "root", "long"])
def test_patch_basis_coriolis_deflection_of_the_stepped_pipe(layout):
    """Spinning at 1 rad/s with water at 0.05 m/s: tip lag against the linear stepped BVP. The pipe is the
    seed's, so its stretch and foreshortening are kept by the model and absent from the reference: they
    are O(mu Omega^2 L^2 / EA) ~ 1e-4 and O((w/L)^2) ~ 1e-6."""
    p = params(layout, U=0.05, omega=1.0)
    M = p.rho_fluid * math.pi * p.r_in**2
    exact = ind.stepped_static_tip(segments(p), m_tip=p.m_tip, Omega=p.omega, r=p.r_hub, MU2=M * p.U**2,
                                   q=-2.0 * M * p.omega * p.U)
    model = PipeModel(p, 6, "patch")
    tip = model.tip_lateral(analysis.steady_state(model))
    assert exact < 0 and abs(tip / exact - 1.0) < 5e-4, (tip, exact, tip / exact - 1.0)
