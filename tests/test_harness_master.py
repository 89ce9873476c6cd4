"""The master algorithm against the monolithic reference (harness/studies/monolithic.py): same coupling at the same step
(agreement to round-off), and a coupling error that is first order in the communication step (Jacobi), under 1 %
of the peak tip deflection at 1 ms. Short runs (2 s of the omega = 1 rad/s, U = 0.5 m/s spin-up) keep it fast."""
from __future__ import annotations

import numpy as np
import pytest
from fmu_support import built_fmus

from fmu_controller.laws import AdaptiveRobustLaw, PDLaw, default_gains, nominal_actuator_matrix
from fmu_plant import PlantParameters
from harness.cosim.fmi import FMUInstance
from harness.cosim.master import MasterAlgorithm
from harness.cosim.recorder import Recorder
from harness.cosim.system import System
from harness.errors import HarnessError
from harness.studies.monolithic import run_monolithic
from harness.studies.scenarios import DRIVEN_INPUTS

STOP = 2.0
#: seed-appendix (no layer stiffness): there the patch acts (tens of volts within these 2 s); with the stiff layers
#: of the default configuration the gains of the converged basis give under 1 V, too little to measure coupling
CONFIG = {"piezo_stiffness": False}
FINE = 2.5e-4  # Newmark step of every run of the convergence study; the reference's communication step too


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def cosim(fmus, step, algorithm="jacobi", controller="AdaptiveRobustController", plant_values=None,
          interval=4e-3, stop=STOP, controller_values=None):
    plant = FMUInstance(fmus["RotatingPipe"], "plant")
    ctrl = FMUInstance(fmus[controller], "controller")
    try:
        system = System([plant, ctrl], unconnected={"plant": list(DRIVEN_INPUTS)})  # drive, pump, F_tip: at rest
        system.check()
        master = MasterAlgorithm(system, step, algorithm)
        rec = Recorder([(plant, plant.names("output") + plant.names("input"))])
        law = {"law": 2} if controller == "AdaptiveRobustController" else {}  # the seed's law: monolithic() runs it
        master.initialize({"plant": {**CONFIG, **(plant_values or {})},
                           "controller": {**CONFIG, **law, **(controller_values or {})}}, stop)
        master.run(stop, rec, interval)
        return rec.series()
    finally:
        plant.close()
        ctrl.close()


def monolithic(step, internal, interval=4e-3, stop=STOP):
    p = PlantParameters(**CONFIG)
    law = AdaptiveRobustLaw(nominal_actuator_matrix(p), p.v_max)
    return run_monolithic(p, law, stop_time=stop, step=step, max_internal_step=internal, output_interval=interval)


def test_jacobi_is_the_monolithic_coupling_at_the_same_step(fmus):
    co = cosim(fmus, 1e-3, interval=1e-2)
    mono = monolithic(1e-3, 1e-3, interval=1e-2)
    peak = np.abs(mono["tip_lateral"]).max()
    assert np.abs(mono["v_a"]).max() > 1.0  # the controller acts
    np.testing.assert_allclose(co["time"], mono["time"], atol=1e-12)
    assert np.abs(co["tip_lateral"] - mono["tip_lateral"]).max() <= 1e-9 * peak
    np.testing.assert_allclose(np.c_[co["v_a[1]"], co["v_a[2]"]], mono["v_a"], atol=1e-8)
    for k in range(3):
        np.testing.assert_allclose(co[f"q2[{k + 1}]"], mono["q"][:, 3 + k], atol=1e-9 * peak)
    np.testing.assert_allclose(co["Omega"], mono["Omega"], atol=1e-12)


#: PD at a hundredth of its default gains: unsaturated (about 3 V in these 2 s) and well inside the sampled loop's
#: stability region, so the coupling error is in its asymptotic (first-order) regime; the default gains (patch
#: basis, n = 3) are high-gain and tuned at the 1 ms hold (fmu_controller/data/gains.json).
PD_SCALE = 0.01
STUDY_STEPS = (4e-3, 2e-3, 1e-3, 5e-4)


def pd_gains():
    g = default_gains(3)["pd"]
    return PD_SCALE * np.asarray(g["kp"], float), PD_SCALE * np.asarray(g["kd"], float)


@pytest.fixture(scope="module")
def study(fmus):
    """Reference: monolithic at the FINE communication step; co-simulations at h with FINE Newmark sub-steps."""
    p = PlantParameters(**CONFIG)
    kp, kd = pd_gains()
    ref = run_monolithic(p, PDLaw(nominal_actuator_matrix(p), p.v_max, kp=kp, kd=kd), stop_time=STOP, step=FINE,
                         max_internal_step=FINE, output_interval=4e-3)
    gains = {**{f"kp[{k + 1}]": x for k, x in enumerate(kp)}, **{f"kd[{k + 1}]": x for k, x in enumerate(kd)}}
    runs = {h: cosim(fmus, h, controller="PDController", plant_values={"max_internal_step": FINE},
                     controller_values=gains) for h in STUDY_STEPS}
    return ref, runs


@pytest.fixture(scope="module")
def seed_law_runs(fmus):
    """The adaptive-robust law with its default gains: reference at FINE, Jacobi and Gauss-Seidel at 1 ms; and the
    passive pipe, whose peak is the scale (the law holds the tip to a few hundredths of it)."""
    from fmu_controller.laws import PassiveLaw

    ref = monolithic(FINE, FINE)
    passive = run_monolithic(PlantParameters(**CONFIG), PassiveLaw(2), stop_time=STOP, step=FINE,
                             max_internal_step=FINE, output_interval=4e-3)
    ref["passive_peak"] = np.abs(passive["tip_lateral"]).max()
    return ref, {alg: cosim(fmus, 1e-3, alg, plant_values={"max_internal_step": FINE})
                 for alg in ("jacobi", "gauss-seidel")}


def coupling_error(ref, run):
    return np.abs(run["tip_lateral"] - ref["tip_lateral"]).max() / np.abs(ref["tip_lateral"]).max()


def test_coupling_error_is_first_order_in_the_step(study):
    """The error against the reference (itself coupled at FINE) is C (h - FINE); the difference between the
    runs at h and h/2 halves when h is halved."""
    ref, runs = study
    assert 1.0 < np.abs(ref["v_a"]).max() < 200.0  # the controller acts and stays unsaturated
    errors = [coupling_error(ref, runs[h]) for h in STUDY_STEPS]
    assert errors[0] > 1e-6, errors  # far above round-off: the ratios mean something
    for (h1, e1), (h2, e2) in zip(zip(STUDY_STEPS, errors), zip(STUDY_STEPS[1:], errors[1:])):
        expected = (h1 - FINE) / (h2 - FINE)
        assert abs(e1 / e2 / expected - 1) < 0.1, (errors, expected)
    peak = np.abs(ref["tip_lateral"]).max()
    x = [runs[h]["tip_lateral"] for h in STUDY_STEPS]
    diffs = [np.abs(a - b).max() / peak for a, b in zip(x, x[1:])]
    for d1, d2 in zip(diffs, diffs[1:]):
        assert 1.7 < d1 / d2 < 2.3, diffs
    assert errors[2] < 0.01  # 1 ms


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_coupling_error_of_the_seed_law_at_1_ms_is_below_one_percent(seed_law_runs, algorithm):
    ref, runs = seed_law_runs
    assert np.abs(ref["v_a"]).max() > 10.0
    error = np.abs(runs[algorithm]["tip_lateral"] - ref["tip_lateral"]).max() / ref["passive_peak"]
    assert error < 0.01, error


def test_gauss_seidel_controller_sees_fresh_outputs(fmus):
    """Plant first: the controller's state advances with q(t + h), so the runs differ slightly but not much."""
    j = cosim(fmus, 2e-3, "jacobi", controller="AdaptiveRobustController", stop=0.5)
    g = cosim(fmus, 2e-3, "gauss-seidel", controller="AdaptiveRobustController", stop=0.5)
    peak = np.abs(j["tip_lateral"]).max()
    assert 0.0 < np.abs(j["tip_lateral"] - g["tip_lateral"]).max() < 0.01 * peak


def test_bad_master_arguments(fmus):
    plant = FMUInstance(fmus["RotatingPipe"], "plant")
    ctrl = FMUInstance(fmus["PassiveController"], "controller")
    try:
        system = System([plant, ctrl])
        with pytest.raises(HarnessError, match="accepted: jacobi, gauss-seidel"):
            MasterAlgorithm(system, 1e-3, "newton")
        with pytest.raises(HarnessError, match="communication step"):
            MasterAlgorithm(system, 0.0)
        master = MasterAlgorithm(system, 1e-3)
        master.initialize({})
        with pytest.raises(HarnessError, match="whole multiple of the communication step"):
            master.run(0.0105)
    finally:
        plant.close()
        ctrl.close()
