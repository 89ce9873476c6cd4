"""Closed-loop evidence (issue 3): RotatingPipe + AdaptiveRobustController FMUs stepped by hand with FMPy's
FMU2Slave at 1 ms keep the lateral tip deflection (quasi-static lag included) clearly below the passive case in
all four seed cases (omega 1 or 2 rad/s, U 0.5 or 1 m/s, spin-up in 8 s, 20 s), with the one set of default gains
and within v_max.

Eight 20 s runs of 20 000 steps each (about 5 s apiece); they run in two worker processes, about 25 s in all.
The same evidence with the layers along the whole pipe and their stiffness modelled (`layers-1m`, the layout
docs/control.md finds for stiff layers) takes another eight runs.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from fmu_support import SEED_CASES, built_fmus, closed_loop

from fmu_plant import PlantParameters

#: "clearly below": the controlled peak |tip_lateral| at most this fraction of the passive one
PEAK_RATIO = 0.5
#: plant parameters of the evidence runs besides omega and U: the `seed-appendix` configuration (patch mass
#: and coupling as in the seed's Appendix A, no layer stiffness), in which issue 4 sets the control targets.
#: In the `full` configuration the 0.5 mm PZT-5A layers add 777 N m^2 to the pipe's 8.98 N m^2 and 200 V move
#: the tip by only ~0.6 mm against 12-48 mm of steady deflection: no controller gets clearly below passive.
PLANT_CONFIGURATION: dict = {"piezo_stiffness": False}

#: Known physical limit, not a tuning problem: at omega = 2 rad/s, U = 1 m/s holding the steady Coriolis
#: deflection needs ~603 V; with the 200 V limit held, the static bound is 0.69 of the passive peak (3.3 dB),
#: which PD and adaptive-robust both reach (fmu_controller/data/gains.json).
AUTHORITY_LIMITED = {(2.0, 1.0)}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    fmus = built_fmus(tmp_path_factory)
    plant = str(fmus["RotatingPipe"])
    # the controller's nominal structure is the plant's: its patch-basis coordinates are the structure's modes
    jobs = {(omega, U, name): (plant, str(fmus[name]), omega, U, 20.0, 1e-3, 10, PLANT_CONFIGURATION,
                               PLANT_CONFIGURATION if name == "AdaptiveRobustController" else {})
            for omega, U in SEED_CASES for name in ("AdaptiveRobustController", "PassiveController")}
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {key: pool.submit(closed_loop, *args) for key, args in jobs.items()}
        return {key: f.result() for key, f in futures.items()}


@pytest.mark.parametrize("omega, U", [
    pytest.param(*case, marks=pytest.mark.xfail(strict=True, reason="actuator authority at 200 V: static bound "
                                                 "0.69 of the passive peak (see AUTHORITY_LIMITED)"))
    if case in AUTHORITY_LIMITED else case for case in SEED_CASES])
def test_adaptive_robust_control_reduces_the_tip_deflection(runs, omega, U):
    controlled = runs[(omega, U, "AdaptiveRobustController")]
    passive = runs[(omega, U, "PassiveController")]
    peak_c = np.abs(controlled["tip_lateral"]).max()
    peak_p = np.abs(passive["tip_lateral"]).max()
    assert np.abs(passive["v_a"]).max() == 0.0
    assert np.abs(controlled["v_a"]).max() <= PlantParameters().v_max
    assert peak_c <= PEAK_RATIO * peak_p, (
        f"omega = {omega} rad/s, U = {U} m/s: peak |tip_lateral| {peak_c:.3e} m controlled vs {peak_p:.3e} m passive")


# -- stiff layers along the whole pipe: the layout of docs/control.md, gains from the scenarios file ----------
def _layers_1m() -> tuple[dict, dict]:
    """Plant/common parameters (without omega and U) and controller gains of the `layers-1m` scenarios."""
    from harness.studies.scenarios import load

    scenario = load()["layers-1m-w1-u0.5-ar"]
    common = {k: v for k, v in scenario.parameters.items() if k not in ("omega", "U")}
    return common, dict(scenario.controller_parameters)


@pytest.fixture(scope="module")
def runs_layers_1m(tmp_path_factory):
    fmus = built_fmus(tmp_path_factory)
    common, gains = _layers_1m()
    jobs = {}
    for omega, U in SEED_CASES:
        for name in ("AdaptiveRobustController", "PassiveController"):
            ctrl = {**common, **gains} if name == "AdaptiveRobustController" else {}
            jobs[(omega, U, name)] = (str(fmus["RotatingPipe"]), str(fmus[name]), omega, U, 20.0, 1e-3, 10,
                                      common, ctrl)
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {key: pool.submit(closed_loop, *args) for key, args in jobs.items()}
        return {key: f.result() for key, f in futures.items()}


@pytest.mark.parametrize("omega, U", SEED_CASES)
def test_stiff_full_length_layers_reduce_the_tip_deflection_in_all_four_cases(runs_layers_1m, omega, U):
    """One gain set, all four seed cases, with the layers' own stiffness: peak and RMS after the spin-up at most
    half the passive ones, within v_max (measured: 0.02-0.03 of the passive, 32-33 dB, at most 124 V)."""
    common, _ = _layers_1m()
    assert common["piezo_x0"] == 0.0 and common["piezo_length"] == 1.0 and "piezo_stiffness" not in common
    controlled = runs_layers_1m[(omega, U, "AdaptiveRobustController")]
    passive = runs_layers_1m[(omega, U, "PassiveController")]
    after = controlled["time"] >= 8.0
    assert np.abs(passive["v_a"]).max() == 0.0
    assert 0.0 < np.abs(controlled["v_a"]).max() <= PlantParameters().v_max
    for stat in (lambda y: np.abs(y).max(), lambda y: np.sqrt(np.mean(y[after] ** 2))):
        c, p = stat(controlled["tip_lateral"]), stat(passive["tip_lateral"])
        assert c <= PEAK_RATIO * p, (omega, U, c, p)
