"""Native FMUs against the Python FMUs in the harness, over the four seed cases in both configurations.

For each case (omega, U) of the seed and each configuration (seed-appendix: no layer stiffness; full), the
scenario of harness/data/scenarios.json with the adaptive-robust controller is co-simulated three times:
Python plant + Python controller (the reference), native plant + Python controller (the plant alone swapped)
and native plant + native controller (the whole loop native). Both must follow the reference to 1e-9 of its
peak tip deflection, and so must the actuator voltages to 1e-9 of v_max.

The default span is 2 s of the 20 s scenarios (the spin-up's first quarter, with the controller saturating
in most cases) to keep the test fast; ``PIPECOSIM_NATIVE_AGREEMENT_STOP=20`` runs the full scenarios (about
two minutes; the result of that run is in docs/interop.md).
"""
from __future__ import annotations

import os

import numpy as np
import pytest

from harness.studies.run import run_scenario
from harness.studies.scenarios import load

STOP = float(os.environ.get("PIPECOSIM_NATIVE_AGREEMENT_STOP", "2.0"))
TOLERANCE = 1e-9
CASES = [f"{config}-w{w}-u{u}-ar" for config in ("appendix", "full") for w in (1, 2) for u in ("0.5", "1")]


def _run(scenario, plant, controller):
    result = run_scenario(scenario.with_(stop_time=STOP), plant, controller, None, progress=False)
    assert result.error is None, result.error
    return result.series


@pytest.mark.parametrize("case", CASES)
def test_native_plant_and_loop_follow_the_python_pair(native, python_fmus, case):
    scenario = load()[case]
    controller = scenario.controller
    reference = _run(scenario, python_fmus["RotatingPipe"], python_fmus[controller])
    plant_only = _run(scenario, native["RotatingPipe"], python_fmus[controller])
    loop = _run(scenario, native["RotatingPipe"], native[controller])
    peak = np.max(np.abs(reference["tip_lateral"]))
    assert peak > 1e-6  # the pipe has moved (the controlled seed-appendix cases hold it to ~10 um in 2 s)
    v_max = 200.0
    for label, series in (("native plant", plant_only), ("native plant + native controller", loop)):
        assert len(series["time"]) == len(reference["time"])
        tip = np.max(np.abs(series["tip_lateral"] - reference["tip_lateral"])) / peak
        volts = max(np.max(np.abs(series[v] - reference[v])) for v in ("v_a[1]", "v_a[2]")) / v_max
        assert tip <= TOLERANCE, f"{label}: tip deviation {tip:.3g} of the peak"
        assert volts <= TOLERANCE, f"{label}: voltage deviation {volts:.3g} of v_max"


def test_native_ssp_in_libcosim_follows_the_python_pair_in_the_harness(native, python_fmus, tmp_path):
    """OSP libcosim (an independent C++ master, in a child process) runs the SSP of the native pair; the harness
    runs the SSP of the Python pair with libcosim's coupling (jacobi-delayed): the same to 1e-9 of the peak."""
    import json
    import subprocess
    import sys

    from harness.cosim.ssp import load_ssp
    from harness.packaging.ssp import write_ssp
    from harness.studies.run import system_scenario

    stop = min(STOP, 2.0)
    native_ssp = write_ssp(tmp_path / "native", fmu_dir=native["RotatingPipe"].parent)
    python_ssp = write_ssp(tmp_path / "python", fmu_dir=python_fmus["RotatingPipe"].parent)
    proc = subprocess.run([sys.executable, "-m", "harness.interop.libcosim_run", str(native_ssp), "--stop", str(stop),
                           "--every", "10"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lc = {k: np.array(v) for k, v in json.loads(proc.stdout).items()}
    ssp = load_ssp(python_ssp)
    try:
        result = run_scenario(system_scenario(ssp).with_(stop_time=stop, master="jacobi-delayed"), None, None, None,
                              progress=False, ssp=ssp)
    finally:
        ssp.close()
    assert result.error is None, result.error
    ref = result.series
    assert len(lc["time"]) == len(ref["time"]) - 1
    for name in ("tip_lateral", "tip_axial"):
        peak = np.max(np.abs(ref[name]))
        assert peak > 0
        assert np.max(np.abs(lc[name] - ref[name][1:])) <= TOLERANCE * peak, name
