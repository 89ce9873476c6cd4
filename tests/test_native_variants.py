"""The layers-1m variant of the native FMUs and the scenario runner's choice of variant (harness/packaging/variants.py).

The native FMUs compile the patch in (piezo_x0, piezo_length); the layers-1m scenarios set other values. The build
writes a variant per entry of VARIANTS into a sub-folder, and the runner takes, per scenario and FMU, the one whose
compiled-in values equal the scenario's; a value no variant has is refused before time zero, naming the parameter.
"""
from __future__ import annotations

import numpy as np
import pytest
from fmu_support import built_fmus
from native_support import native_fmus

from harness.errors import ScenarioError
from harness.packaging.native_fmu import build_native_fmus, native_ports
from harness.packaging.variants import VARIANTS, compiled_in, mismatches, pick_variant
from harness.studies.run import run_scenario
from harness.studies.scenarios import load

MODELS = ("RotatingPipe", "AdaptiveRobustController")


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    fmus = native_fmus(tmp_path_factory)
    variant = fmus["RotatingPipe"].parent / "layers-1m"
    if not (variant / "RotatingPipe.fmu").is_file():
        build_native_fmus(variant, 3, MODELS + ("PassiveController",), VARIANTS["layers-1m"])
    return fmus


def test_every_shipped_scenario_fits_the_default_build_or_a_variant():
    builds = [{}] + list(VARIANTS.values())
    fixed = {}
    for model in ("RotatingPipe", "AdaptiveRobustController", "PDController", "PassiveController", "SensorController"):
        fixed[model] = []
        for settings in builds:
            _, ports, _ = native_ports(model, 3, {k: v for k, v in settings.items()
                                                  if model != "PassiveController"})
            fixed[model].append({p.name: p.start for p in ports if p.only_start})
    for s in load().values():
        for model, own in ((s.plant, s.plant_parameters), (s.controller, s.controller_parameters)):
            values = {**s.parameters, **own}
            fits = [all(float(f[k]) == float(v) for k, v in values.items() if k in f) for f in fixed[model]]
            assert any(fits), (s.name, model)


def test_the_runner_picks_the_variant_of_the_scenario(native):
    plant = native["RotatingPipe"]
    variant = plant.parent / "layers-1m" / "RotatingPipe.fmu"
    assert float(compiled_in(variant)["piezo_length"]) == 1.0 and float(compiled_in(plant)["piezo_length"]) == 0.2
    scenarios = load()
    layers = scenarios["layers-1m-w1-u0.5-ar"].parameters
    assert pick_variant(plant, layers) == variant
    assert pick_variant(plant, scenarios["appendix-w1-u0.5-ar"].parameters) == plant
    assert pick_variant(native["AdaptiveRobustController"], layers).parent.name == "layers-1m"
    with pytest.raises(ScenarioError) as err:
        pick_variant(plant, {"piezo_x0": 0.3, "U": 1.0})
    assert str(err.value).startswith(f"piezo_x0 = 0.3 is compiled into {plant} as 0.4") and "--set piezo_x0=0.3" in \
        str(err.value)
    assert mismatches(plant, {"U": 7.0, "omega": 2.0}) == []  # run-time scalars are never a mismatch


def test_layers_1m_native_loop_follows_the_python_pair(native, tmp_path_factory):
    python_fmus = built_fmus(tmp_path_factory)
    scenario = load()["layers-1m-w1-u0.5-ar"].with_(stop_time=1.0)
    plant = pick_variant(native["RotatingPipe"], scenario.parameters)
    controller = pick_variant(native["AdaptiveRobustController"], scenario.parameters)
    runs = []
    for p, c in ((python_fmus["RotatingPipe"], python_fmus["AdaptiveRobustController"]), (plant, controller)):
        result = run_scenario(scenario, p, c, None, progress=False)
        assert result.error is None, result.error
        runs.append(result.series)
    ref, got = runs
    peak = np.max(np.abs(ref["tip_lateral"]))
    assert peak > 1e-9  # the default law holds the full-length-layer pipe to a few nm in the first second
    dev = np.max(np.abs(got["tip_lateral"] - ref["tip_lateral"])) / peak
    print(f"layers-1m: tip {dev:.2e} of the peak {peak:.3e} m")
    assert dev <= 1e-9
    assert max(np.max(np.abs(got[v] - ref[v])) for v in ("v_a[1]", "v_a[2]")) <= 1e-9 * 200.0


def test_pipe_cosim_run_on_the_native_folder_runs_a_layers_1m_scenario(native, tmp_path, capsys):
    from harness.cli import main

    status = main(["run", "layers-1m-w1-u0.5-ar", "--fmu-dir", str(native["RotatingPipe"].parent), "--stop", "0.05",
                   "--out", str(tmp_path), "--no-figures", "--no-progress", "--jobs", "1"])
    out = capsys.readouterr()
    assert status == 0, out.err
    assert (tmp_path / "layers-1m-w1-u0.5-ar").is_dir() and (tmp_path / "layers-1m-w1-u0.5-passive").is_dir()
