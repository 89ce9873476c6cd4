"""Closed-loop evidence (issue 3): RotatingPipe + AdaptiveRobustController FMUs stepped by hand with FMPy's
FMU2Slave at 1 ms keep the lateral tip deflection (quasi-static lag included) clearly below the passive case in
all four seed cases (omega 1 or 2 rad/s, U 0.5 or 1 m/s, spin-up in 8 s, 20 s), with the one set of default gains
and within v_max.

Eight 20 s runs of 20 000 steps each (about 5 s apiece); they run in two worker processes, about 25 s in all.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from fmu_support import SEED_CASES, built_fmus, closed_loop

from fmu_controller.laws import GAINS_FILE
from fmu_plant import PlantParameters

#: "clearly below": the controlled peak |tip_lateral| at most this fraction of the passive one
PEAK_RATIO = 0.5
#: plant parameters of the evidence runs besides omega and U (the plant's defaults unless set here)
PLANT_CONFIGURATION: dict = {}

pytestmark = pytest.mark.xfail(not GAINS_FILE.exists(), strict=True, reason=(
    f"the adaptive-robust default gains are not tuned yet ({GAINS_FILE} is missing; the built-in placeholder "
    "gains leave the tip deflection unchanged)"))


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    fmus = built_fmus(tmp_path_factory)
    plant = str(fmus["RotatingPipe"])
    jobs = {(omega, U, name): (plant, str(fmus[name]), omega, U, 20.0, 1e-3, 10, PLANT_CONFIGURATION)
            for omega, U in SEED_CASES for name in ("AdaptiveRobustController", "PassiveController")}
    with ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {key: pool.submit(closed_loop, *args) for key, args in jobs.items()}
        return {key: f.result() for key, f in futures.items()}


@pytest.mark.parametrize("omega, U", SEED_CASES)
def test_adaptive_robust_control_reduces_the_tip_deflection(runs, omega, U):
    controlled = runs[(omega, U, "AdaptiveRobustController")]
    passive = runs[(omega, U, "PassiveController")]
    peak_c = np.abs(controlled["tip_lateral"]).max()
    peak_p = np.abs(passive["tip_lateral"]).max()
    assert np.abs(passive["v_a"]).max() == 0.0
    assert np.abs(controlled["v_a"]).max() <= PlantParameters().v_max
    assert peak_c <= PEAK_RATIO * peak_p, (
        f"omega = {omega} rad/s, U = {U} m/s: peak |tip_lateral| {peak_c:.3e} m controlled vs {peak_p:.3e} m passive")
