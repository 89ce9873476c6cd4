"""The native default law, law = seed and SensorController against their Python FMUs, closed loop with the native
plant in the harness (issue 10 section 2, for the controllers of issue 12).

For the unsaturated seed case (appendix-w1-u0.5, the controller stays within v_max) and a saturated one
(appendix-w2-u0.5 with v_max = 40 V for plant and controller: in the first 2 s the default law needs ~110 V, so
the budget, the slew limit and the conditional integration all act) each controller runs twice
against the same native plant: as the Python FMU (the reference: fmu_controller/robust.py, laws.py, observer.py)
and as the native FMU (fmu_controller/native/). The tip deflection must agree to 1e-9 of its peak and the
voltages to 1e-9 of v_max over the first 2 s. tools/native_agreement.py runs the 20 s scenarios.
"""
from __future__ import annotations

import numpy as np
import pytest

from harness.studies.run import run_scenario
from harness.studies.scenarios import load

STOP = 2.0
TOLERANCE = 1e-9
CASES = [f"appendix-w{w}-u0.5-{c}" for w in (1, 2) for c in ("ar", "seed", "sensor")]
V_MAX_SATURATED = 40.0


def _scenario(case):
    scenarios = load()
    if case in scenarios:
        scenario = scenarios[case]
    else:  # the sensor scenario is given for one case only
        scenario = scenarios[case.replace("-sensor", "-ar")].with_(name=case, controller="SensorController")
    if case.startswith("appendix-w2"):
        scenario = scenario.with_(parameters={**scenario.parameters, "v_max": V_MAX_SATURATED})
    return scenario


def _run(scenario, plant, controller):
    result = run_scenario(scenario.with_(stop_time=STOP), plant, controller, None, progress=False)
    assert result.error is None, result.error
    return result.series


@pytest.mark.parametrize("case", CASES)
def test_native_controller_follows_the_python_controller(native, python_fmus, case):
    scenario = _scenario(case)
    controller = scenario.controller
    reference = _run(scenario, native["RotatingPipe"], python_fmus[controller])
    loop = _run(scenario, native["RotatingPipe"], native[controller])
    peak = np.max(np.abs(reference["tip_lateral"]))
    assert peak > 1e-6
    assert len(loop["time"]) == len(reference["time"])
    tip = np.max(np.abs(loop["tip_lateral"] - reference["tip_lateral"])) / peak
    v_max = scenario.parameters.get("v_max", 200.0)
    volts = max(np.max(np.abs(loop[v] - reference[v])) for v in ("v_a[1]", "v_a[2]")) / v_max
    print(f"{case}: tip {tip:.2e} of the peak {peak:.3e} m, v_a {volts:.2e} of v_max")
    assert tip <= TOLERANCE, f"tip deviation {tip:.3g} of the peak"
    assert volts <= TOLERANCE, f"voltage deviation {volts:.3g} of v_max"
    if case.startswith("appendix-w2"):  # saturated: some channel sits at v_max
        assert max(np.max(np.abs(reference[v])) for v in ("v_a[1]", "v_a[2]")) >= (1 - 1e-12) * v_max
