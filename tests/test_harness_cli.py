"""``pipe-cosim run``: listing, results on disk, --set, --controller with a controller FMU written here, port
mismatches, FMU errors and bad arguments. The runs are short (--stop 0.2 s or less) to keep the suite fast."""
from __future__ import annotations

import json
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.cosim.recorder import read_csv
from harness.studies.metrics import KEYS, TWIN_KEYS
from harness.studies.scenarios import load

CASE = "appendix-w1-u0.5-ar"
TWIN = "appendix-w1-u0.5-passive"


def run(capsys, *args):
    code = main(["run", "--no-progress", "--jobs", "1", *args])
    out, err = capsys.readouterr()
    return code, out, err


# -- scenarios --------------------------------------------------------------------------------------------
def test_list_prints_the_scenario_names(capsys):
    code, out, _ = run(capsys, "--list")
    names = out.split()
    assert code == 0 and names == list(load())
    for config in ("appendix", "full"):
        for case in ("w1-u0.5", "w1-u1", "w2-u0.5", "w2-u1"):
            for law in ("ar", "passive", "pd"):
                assert f"{config}-{case}-{law}" in names
    assert "spinup-validation" in names


def test_shipped_scenarios_are_consistent():
    scenarios = load()
    for s in scenarios.values():
        if s.controller != "PassiveController":
            assert scenarios[s.twin].controller == "PassiveController"
            assert scenarios[s.twin].parameters == s.parameters
        if s.configuration == "seed-appendix":
            assert s.parameters["piezo_stiffness"] is False
    v = scenarios["spinup-validation"]
    assert v.stop_time == 15.0 and v.parameters == {"omega": 1.0, "U": 0.5} and v.twin is None
    assert {s.parameters["omega"] for s in scenarios.values()} == {1.0, 2.0}


# -- a run ------------------------------------------------------------------------------------------------
def test_run_writes_timeseries_metrics_figures_and_report(capsys, fmu_dir, tmp_path):
    code, out, err = run(capsys, CASE, "--stop", "0.2", "--out", str(tmp_path), "--fmu-dir", fmu_dir)
    assert code == 0, err
    for name in (CASE, TWIN):  # the twin runs too: the reductions need it
        folder = tmp_path / name
        series = read_csv(folder / "timeseries.csv")
        assert list(series)[0] == "time"
        for col in ("tip_lateral", "tip_axial", "q1[1]", "q2[3]", "q2_dot[3]", "Omega", "theta", "v_s[1]",
                    "v_a[1]", "v_a[2]"):
            assert col in series
        assert series["time"][-1] == pytest.approx(0.2) and len(series["time"]) == 21
        for fig in ("tip_lateral.png", "tip_axial.png", "q_lateral.png", "q_axial.png", "voltages.png"):
            assert (folder / fig).stat().st_size > 1000
    metrics = json.loads((tmp_path / CASE / "metrics.json").read_text())
    assert set(metrics) == set(KEYS)
    assert set(json.loads((tmp_path / TWIN / "metrics.json").read_text())) == set(KEYS) - set(TWIN_KEYS)
    assert metrics["v_max"] == 200.0 and 0 < metrics["peak_voltage"] <= 200.0
    report = (tmp_path / "report.md").read_text()
    assert f"({CASE}/tip_lateral.png)" in report and CASE in out and "lat RMS mm" in out


def test_parallel_jobs_give_the_same_results(capsys, fmu_dir, tmp_path):
    code, _, err = run(capsys, CASE, "--stop", "0.1", "--out", str(tmp_path / "seq"), "--fmu-dir", fmu_dir)
    assert code == 0, err
    code = main(["run", "--no-progress", "--jobs", "2", CASE, "--stop", "0.1", "--out", str(tmp_path / "par"),
                 "--fmu-dir", fmu_dir, "--no-figures"])
    assert code == 0
    for name in (CASE, TWIN):
        a = (tmp_path / "seq" / name / "timeseries.csv").read_text()
        assert a == (tmp_path / "par" / name / "timeseries.csv").read_text()
    assert (tmp_path / "seq" / CASE / "metrics.json").read_text() == (tmp_path / "par" / CASE / "metrics.json").read_text()


def test_set_goes_to_every_fmu_that_has_the_name_or_to_one(capsys, fmu_dir, tmp_path):
    code, _, err = run(capsys, CASE, "--stop", "0.1", "--set", "v_max=20", "--out", str(tmp_path / "a"),
                       "--fmu-dir", fmu_dir)
    assert code == 0, err
    m = json.loads((tmp_path / "a" / CASE / "metrics.json").read_text())
    assert m["v_max"] == 20.0 and m["peak_voltage"] <= 20.0
    code, _, err = run(capsys, CASE, "--stop", "0.1", "--set", "controller.v_max=5", "--out", str(tmp_path / "b"),
                       "--fmu-dir", fmu_dir)
    assert code == 0, err
    m = json.loads((tmp_path / "b" / CASE / "metrics.json").read_text())
    assert m["v_max"] == 200.0 and 0 < m["peak_voltage"] <= 5.0  # plant limit unchanged, controller's at 5 V


@pytest.mark.parametrize("args, fragments", [
    (["--set", "no_such_parameter=1"], ("no variable 'no_such_parameter'", "plant: RotatingPipe")),
    (["--set", "plant.K_D[1]=1"], ("no variable 'K_D[1]' in FMU 'plant'",)),
    (["--set", "tip_lateral=1"], ("causality 'output'",)),
    (["--set", "U"], ("NAME=VALUE",)),
    (["--set", "piezo_stiffness=maybe"], ("true or false",)),
    (["--master", "newton"], ("jacobi, gauss-seidel",)),
    (["--step", "-1"], ("--step",)),
    (["--stop", "0.0105"], ("whole multiple",)),
    (["--controller", "NoSuchController"], ("no FMU 'NoSuchController'",)),
    (["--controller", "missing.fmu"], ("missing.fmu not found",)),
    (["--jobs", "0"], ("--jobs 0",)),
])
def test_bad_arguments_exit_2_with_a_message(capsys, fmu_dir, tmp_path, args, fragments):
    code, _, err = run(capsys, CASE, "--stop", "0.02", *args, "--out", str(tmp_path), "--fmu-dir", fmu_dir)
    assert code == 2, err
    for f in fragments:
        assert f in err
    assert "Traceback" not in err


def test_unknown_scenario_and_bad_scenarios_file(capsys, tmp_path):
    code, _, err = run(capsys, "no-such-case")
    assert code == 2 and "unknown scenario 'no-such-case'" in err
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({"scenarios": [{"name": "x", "controller": "PDController", "stepp": 1}]}))
    code, _, err = run(capsys, "--scenarios", str(bad), "--list")
    assert code == 2 and "unknown key(s) stepp" in err


def test_bad_argparse_usage_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["run", "--step", "abc"])
    assert info.value.code == 2


# -- FMU errors ----------------------------------------------------------------------------------------------
def test_failing_fmu_stops_the_run_keeps_results_and_exits_nonzero(capsys, fmu_dir, tmp_path):
    code, out, err = run(capsys, "full-w2-u1-passive", "--set", "U=40", "--set", "t_spinup=1", "--step", "0.01",
                         "--stop", "3", "--out", str(tmp_path), "--fmu-dir", fmu_dir)
    assert code == 1
    assert "FMU 'plant': fmi2DoStep returned fmi2Error at t = " in err
    assert "deflection larger than the pipe" in err and "Traceback" not in err
    series = read_csv(tmp_path / "full-w2-u1-passive" / "timeseries.csv")
    t_fail = float(err.split("at t = ")[1].split(" s")[0])
    assert 0 < series["time"][-1] <= t_fail + 1e-9 and len(series["time"]) > 10
    assert "Failed runs" in (tmp_path / "report.md").read_text()


# -- controllers of one's own --------------------------------------------------------------------------------
CONTROLLER_SOURCE = '''
"""A controller FMU written by the test: proportional feedback of the first lateral coordinate."""
import ctypes

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

ctypes.pythonapi.Py_IncRef(ctypes.py_object(globals()))  # pythonfmu 0.7.0 re-executes and DECREFs this module


class {cls}(Fmi2Slave):
    author = "test"
    description = "P feedback on q2[1]"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {{"q2[1]": 0.0, "gain": 3000.0}}
        self.register_variable(Real("q2[1]", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    getter=lambda: self.v["q2[1]"], setter=lambda x: self.v.__setitem__("q2[1]", x)),
                               nested=False)
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                    getter=lambda: self.v["gain"], setter=lambda x: self.v.__setitem__("gain", x)),
                               nested=False)
        for k, sign in ((1, 1.0), (2, -1.0)):
            self.register_variable(Real("{out}[%d]" % k, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda s=sign: max(-100.0, min(100.0, s * self.v["gain"] * self.v["q2[1]"]))),
                                   nested=False)

        self.v["fail_after"] = 1e9
        self.register_variable(Real("fail_after", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, getter=lambda: self.v["fail_after"],
                                    setter=lambda x: self.v.__setitem__("fail_after", x)), nested=False)

    def do_step(self, current_time, step_size):
        if current_time >= self.v["fail_after"]:
            self.log(f"test controller gives up at t = {{current_time}}", Fmi2Status.error)
            return False
        return True
'''


def build_controller(tmp_path, cls, out="v_a"):
    from pythonfmu.builder import FmuBuilder

    src = tmp_path / "src"
    src.mkdir(exist_ok=True)
    script = src / f"{cls}.py"
    script.write_text(textwrap.dedent(CONTROLLER_SOURCE.format(cls=cls, out=out)))
    return FmuBuilder.build_FMU(script, dest=tmp_path)


def test_own_controller_fmu_runs_through_controller(capsys, fmu_dir, tmp_path):
    fmu = build_controller(tmp_path, "TestLateralPController")
    # q2[1] is the first mode's amplitude (patch basis), up to about 1e-4 m here: 5e5 V/m gives tens of volts
    code, out, err = run(capsys, CASE, "--controller", str(fmu), "--stop", "0.5", "--set", "controller.gain=500000",
                         "--out", str(tmp_path / "out"), "--fmu-dir", fmu_dir)
    assert code == 0, err
    s = read_csv(tmp_path / "out" / CASE / "timeseries.csv")
    expected = np.clip(500000.0 * s["q2[1]"], -100, 100)
    np.testing.assert_allclose(s["v_a[1]"], expected, atol=1e-9)
    np.testing.assert_allclose(s["v_a[2]"], -expected, atol=1e-9)
    assert np.abs(s["v_a[1]"]).max() > 1.0
    m = json.loads((tmp_path / "out" / CASE / "metrics.json").read_text())
    assert "lateral_deflection_reduction_db" in m


def test_controller_with_misnamed_ports_gets_the_mismatch_error(capsys, fmu_dir, tmp_path):
    fmu = build_controller(tmp_path, "TestMisnamedController", out="voltage")
    code, _, err = run(capsys, CASE, "--controller", str(fmu), "--stop", "0.1", "--out", str(tmp_path / "out"),
                       "--fmu-dir", fmu_dir)
    assert code == 2 and "Traceback" not in err
    assert "the FMUs' ports do not match" in err
    plant_part, ctrl_part = err.split("FMU 'plant'")[1].split("FMU 'controller'")
    assert "inputs with no output of the same name: v_a[1], v_a[2]" in plant_part
    assert "outputs that feed no input: voltage[1], voltage[2]" in ctrl_part
    assert not (tmp_path / "out" / CASE / "timeseries.csv").exists()


def test_controller_with_missing_inputs_gets_the_mismatch_error(capsys, fmu_dir, tmp_path):
    """A controller whose input has no plant output of that name (here 'q2[1]' renamed 'w_tip')."""
    fmu = build_controller(tmp_path, "TestMissingInputController")
    import zipfile

    bad = tmp_path / "Renamed.fmu"
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'name="q2[1]"', b'name="w_tip"')
            zout.writestr(item, data)
    code, _, err = run(capsys, CASE, "--controller", str(bad), "--stop", "0.1", "--out", str(tmp_path / "out"),
                       "--fmu-dir", fmu_dir)
    assert code == 2 and "Traceback" not in err
    assert "FMU 'controller'" in err and "inputs with no output of the same name: w_tip" in err


def test_missing_project_fmus_are_built(capsys, tmp_path):
    empty = tmp_path / "dist"
    code, _, err = run(capsys, "appendix-w1-u0.5-passive", "--stop", "0.05", "--no-figures", "--out",
                       str(tmp_path / "out"), "--fmu-dir", str(empty))
    assert code == 0, err
    assert sorted(p.name for p in empty.glob("*.fmu")) == ["PassiveController.fmu", "RotatingPipe.fmu"]
    assert "building" in err


def test_project_fmus_older_than_the_sources_are_rebuilt(capsys, fmu_dir, tmp_path):
    import os

    dist = tmp_path / "dist"
    dist.mkdir()
    for name in ("RotatingPipe.fmu", "PassiveController.fmu"):
        shutil.copy(Path(fmu_dir) / name, dist / name)
        os.utime(dist / name, (1e9, 1e9))  # 2001: older than any source file
    code, _, err = run(capsys, "appendix-w1-u0.5-passive", "--stop", "0.05", "--no-figures", "--out",
                       str(tmp_path / "out"), "--fmu-dir", str(dist))
    assert code == 0, err
    assert "RotatingPipe.fmu is older than the sources" in err and "rebuilding it (basis patch, n = 3)" in err
    assert (dist / "RotatingPipe.fmu").stat().st_mtime > 1e9


def test_failing_controller_fmu_is_reported_with_its_log(capsys, fmu_dir, tmp_path):
    fmu = build_controller(tmp_path, "TestFailingController")
    code, _, err = run(capsys, CASE, "--controller", str(fmu), "--stop", "0.2", "--set", "controller.fail_after=0.05",
                       "--out", str(tmp_path / "out"), "--fmu-dir", fmu_dir)
    assert code == 1 and "Traceback" not in err
    assert "FMU 'controller': fmi2DoStep returned fmi2" in err and "at t = 0.05 s" in err
    assert "test controller gives up at t = 0.05" in err
    series = read_csv(tmp_path / "out" / CASE / "timeseries.csv")
    assert series["time"][-1] == pytest.approx(0.05)
