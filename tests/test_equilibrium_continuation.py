"""Equilibria beyond small deflection (issue 13, section 3): the branch connected to rest, followed by
pseudo-arclength continuation in (Omega, U) (fmu_plant/equilibrium.py), in seed-appendix (no layer
stiffness), where Newton from q = 0 at omega = 2.5 rad/s, U = 6 m/s lands on a spurious branch.

What is physically right: loaded slowly from rest, the pipe lags the rotation (the tip deflection has the
sign of the Coriolis load -2 M_f Omega U, i.e. negative); for small loads it is the linear stepped-beam
solution (tests/independent.py, no fmu_plant code); where the branch turns back (a fold) the tangent
stiffness dR/dq is singular, and beyond it there is no equilibrium connected to rest.
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis
from fmu_plant.equilibrium import NoEquilibriumError, follow_equilibrium

try:
    from tests import independent as ind
    from tests.test_benchmarks_stepped import segments
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind
    from test_benchmarks_stepped import segments

OMEGA, U = 2.5, 6.0
CASE = PlantParameters(piezo_stiffness=False, omega=OMEGA, U=U)


@pytest.fixture(scope="module")
def folded():
    with pytest.raises(NoEquilibriumError) as info:
        follow_equilibrium(PipeModel(CASE), OMEGA)
    return info.value


def test_newton_from_rest_lands_on_a_spurious_branch():
    """Why continuation: plain Newton from q = 0 converges to a state that leads the rotation by far more than L."""
    model = PipeModel(CASE)
    q = analysis.static_response(model, OMEGA, 0.0)
    assert model.tip_lateral(q) > 0 and abs(model.tip_axial(q)) > CASE.L


def test_branch_from_rest_lags_and_folds_where_the_tangent_stiffness_is_singular(folded):
    path, fold = folded.path, folded.path.fold
    assert fold is not None and 0.5 < fold.lam < 1.0
    assert "no equilibrium connected to rest" in str(folded) and "folds at lam" in str(folded)
    tips = np.array(path.tip_lateral[1:] + [fold.tip_lateral])
    assert np.all(tips < 0) and np.all(np.diff(tips) < 0)  # lags, growing with the load, up to the fold
    assert abs(fold.tip_lateral) > 0.1 * CASE.L  # the large-deflection regime of the issue
    # dR/dq singular at the fold, regular along the way (relative to its conditioning at rest)
    assert fold.singularity < 1e-6 * path.singularity[0], (fold.singularity, path.singularity[0])
    assert min(path.singularity) > 1e-4 * path.singularity[0]
    # the fold bounds the branch: just below it an equilibrium exists, just above it none
    lam = fold.lam
    below = PipeModel(CASE.replace(omega=0.995 * lam * OMEGA, U=0.995 * lam * U))
    q, _ = follow_equilibrium(below, 0.995 * lam * OMEGA)
    assert analysis.static_response(below, 0.995 * lam * OMEGA, 0.0, q0=q) is not None
    assert below.tip_lateral(q) < 0 and abs(below.tip_lateral(q) / fold.tip_lateral - 1.0) < 0.15
    above = PipeModel(CASE.replace(omega=1.005 * lam * OMEGA, U=1.005 * lam * U))
    with pytest.raises(NoEquilibriumError):
        follow_equilibrium(above, 1.005 * lam * OMEGA)


def test_first_part_of_the_branch_is_the_linear_small_deflection_solution():
    """At a tenth of the load (tip ~ 3 mm) the branch is the linear inextensible stepped pipe's lag; the model
    keeps stretch and foreshortening, O(mu Omega^2 L^2 / EA) and O((w/L)^2), and n = 3 (7e-4 here)."""
    lam = 0.1
    p = CASE.replace(omega=lam * OMEGA, U=lam * U)
    model = PipeModel(p)
    q, path = follow_equilibrium(model, p.omega)
    M = p.rho_fluid * math.pi * p.r_in**2
    exact = ind.stepped_static_tip(segments(p), m_tip=p.m_tip, Omega=p.omega, r=p.r_hub, MU2=M * p.U**2,
                                   q=-2.0 * M * p.omega * p.U)
    assert exact < 0 and abs(model.tip_lateral(q) / exact - 1.0) < 2e-3, (model.tip_lateral(q), exact)
    assert path.lam[-1] == 1.0


def test_modes_command_reports_the_fold_instead_of_a_spurious_branch():
    res = subprocess.run([sys.executable, "-m", "harness", "modes", "--set", "piezo_stiffness=false",
                          "--set", f"omega={OMEGA}", "--set", f"U={U}"], capture_output=True, text=True)
    assert res.returncode == 2, res.stdout
    assert "no equilibrium connected to rest" in res.stderr and "Traceback" not in res.stderr
    assert res.stdout == ""


@pytest.mark.parametrize("name, value", [("Omega", float("nan")), ("Omega", float("inf")), ("Omega_dot", float("nan"))])
def test_bad_hub_state_is_named(name, value):
    from fmu_plant.errors import InputError

    args = {"Omega": 1.0, "Omega_dot": 0.0, name: value}
    with pytest.raises(InputError, match=f"^{name} = nan is not accepted|^{name} = inf is not accepted"):
        follow_equilibrium(PipeModel(PlantParameters(piezo_stiffness=False), 2, "seed"), **args)
