"""Disturbance scenarios (issue 12 section 3): a tip force pulse through the plant input ``F_tip`` from a
scenario time table, the decay time of the oscillation after it in ``metrics.json`` and in the report, with and
without control. A 3.5 s run of the pipe at rest (omega = 0, U = 0.5 m/s, full-length layers): a few seconds."""
from __future__ import annotations

import json
import math

from harness.cli import main
from harness.studies.scenarios import load

LAYERS = load()["pulse-layers-ar"]  # the shipped disturbance scenario: its layout and gains


def test_a_tip_force_pulse_decays_at_least_twice_as_fast_under_control(capsys, fmu_dir, tmp_path):
    common = {"configuration": "layers-1m", "stop_time": 3.5, "disturbance_time": 0.2,
              "parameters": {**LAYERS.parameters, "omega": 0.0, "t_spinup": 0.1},
              "inputs": {"F_tip": {"t": [0.2, 0.201, 0.25, 0.251], "value": [0.0, 0.5, 0.5, 0.0]}}}
    doc = {"scenarios": [
        {"name": "pulse-ar", "controller": "AdaptiveRobustController", "twin": "pulse-passive",
         "controller_parameters": LAYERS.controller_parameters, **common},
        {"name": "pulse-passive", "controller": "PassiveController", **common}]}
    path = tmp_path / "scenarios.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "out"
    code = main(["run", "pulse-ar", "--scenarios", str(path), "--jobs", "1", "--no-progress", "--no-figures",
                 "--out", str(out), "--fmu-dir", fmu_dir])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    ar = json.loads((out / "pulse-ar" / "metrics.json").read_text())
    passive = json.loads((out / "pulse-passive" / "metrics.json").read_text())
    # the passive pipe rings with the first mode's own damping (Re = -0.34 1/s in pipe-cosim modes: tau ~ 3 s,
    # longer than the 3.3 s after the pulse, so not yet down to 1/e: null in metrics.json)
    assert passive["lateral_decay_time"] is None or passive["lateral_decay_time"] > 1.5
    assert 0 < ar["lateral_decay_time"] < 0.75, ar
    assert passive["lateral_peak"] > 1e-5  # the pulse moved the tip (the pipe was at rest before it)
    assert "decay s" in stdout and "decay s" in (out / "report.md").read_text()
    assert not math.isnan(ar["lateral_oscillation_rms"])
