"""The SSP of the closed loop (``pipe-cosim build`` -> dist/PipeControlSystem.ssp): its content, ``pipe-cosim run
--system`` against the equivalent scenario, bad SSP files, and OSP libcosim running the same file.

libcosim runs in a subprocess (``python -m harness.interop.libcosim_run``), so a crash inside it cannot take pytest
along. The runs are short (0.2-0.5 s) to keep the suite fast."""
from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmu_support import built_fmus

from harness.cli import main
from harness.cosim import fmi
from harness.cosim.ssp import DEFAULT_SCENARIO, NS, load_ssp
from harness.packaging.build import build_system_description
from harness.studies.metrics import TWIN_KEYS
from harness.studies.run import run_scenario, system_scenario
from harness.studies.scenarios import load

CASE = "appendix-w1-u0.5-ar"


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory):
    return next(iter(built_fmus(tmp_path_factory).values())).parent


@pytest.fixture(scope="module")
def ssp_file(fmu_dir, tmp_path_factory):
    built = [fmu_dir / f"{m}.fmu" for m in ("RotatingPipe", "AdaptiveRobustController", "PDController")]
    return build_system_description(fmu_dir, built)


def run(capsys, *args):
    code = main(["run", "--no-progress", "--jobs", "1", "--no-figures", *args])
    out, err = capsys.readouterr()
    return code, out, err


# -- the archive --------------------------------------------------------------------------------------------
def test_ssp_holds_the_ssd_the_fmus_and_the_seed_case_parameters(ssp_file, fmu_dir):
    assert DEFAULT_SCENARIO == CASE == next(iter(load()))  # the first seed case of scenarios.json
    with zipfile.ZipFile(ssp_file) as z:
        names = set(z.namelist())
        assert names == {"SystemStructure.ssd", "resources/RotatingPipe.fmu",
                         "resources/AdaptiveRobustController.fmu", "resources/plant.ssv", "resources/controller.ssv"}
        for m in ("RotatingPipe", "AdaptiveRobustController"):  # the FMUs as built, byte for byte
            assert z.read(f"resources/{m}.fmu") == (fmu_dir / f"{m}.fmu").read_bytes()
        ssd = ET.fromstring(z.read("SystemStructure.ssd"))
        ssv = ET.fromstring(z.read("resources/plant.ssv"))
        ctrl_ssv = ET.fromstring(z.read("resources/controller.ssv"))
    assert ssd.get("version") == "1.0" and ssd.get("name") == "PipeControlSystem"
    comps = {c.get("name"): c for c in ssd.findall("ssd:System/ssd:Elements/ssd:Component", NS)}
    assert {n: c.get("source") for n, c in comps.items()} == {
        "plant": "resources/RotatingPipe.fmu", "controller": "resources/AdaptiveRobustController.fmu"}
    conns = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
             for c in ssd.findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    q = [f"{p}[{k}]" for p in ("q1", "q2", "q1_dot", "q2_dot") for k in (1, 2, 3)] + ["Omega", "Omega_dot"]
    assert conns == {("plant", n, "controller", n) for n in q} | {("controller", n, "plant", n)
                                                                  for n in ("v_a[1]", "v_a[2]")}
    exp = ssd.find("ssd:DefaultExperiment", NS)
    assert float(exp.get("startTime")) == 0.0 and float(exp.get("stopTime")) == 20.0
    fixed = exp.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(fixed.get("baseStepSize")) == 0.001
    params = {p.get("name"): p[0] for p in ssv.findall("ssv:Parameters/ssv:Parameter", NS)}
    assert {n: (e.tag.rpartition("}")[2], e.get("value")) for n, e in params.items()} == {
        "omega": ("Real", "1.0"), "U": ("Real", "0.5"), "piezo_stiffness": ("Boolean", "false")}
    # the controller's nominal structure follows the plant's (its patch-basis coordinates are that structure's modes)
    ctrl = {p.get("name"): (p[0].tag.rpartition("}")[2], p[0].get("value"))
            for p in ctrl_ssv.findall("ssv:Parameters/ssv:Parameter", NS)}
    assert ctrl == {"U": ("Real", "0.5"), "piezo_stiffness": ("Boolean", "false")}  # U: the default law's statics
    assert load()[CASE].parameters == {"omega": 1.0, "U": 0.5, "piezo_stiffness": False}


def test_ssd_and_ssv_validate_against_the_ssp_1_0_schemas(ssp_file, tmp_path):
    from fmpy.ssp.ssd import read_ssd, read_ssv  # FMPy validates against the SSP 1.0 XSDs (lxml)

    ssd = read_ssd(str(ssp_file), validate=True)
    assert [c.name for c in ssd.system.elements] == ["plant", "controller"] and len(ssd.system.connections) == 16
    with zipfile.ZipFile(ssp_file) as z:
        z.extract("resources/plant.ssv", tmp_path)
    pset = read_ssv(str(tmp_path / "resources" / "plant.ssv"), validate=True)
    assert [p.name for p in pset.parameters] == ["omega", "U", "piezo_stiffness"]


def test_build_writes_the_ssp_next_to_the_fmus(tmp_path, capsys):
    code = main(["build", "--out", str(tmp_path), "--model", "RotatingPipe", "--model", "AdaptiveRobustController"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert (tmp_path / "PipeControlSystem.ssp").is_file() and "PipeControlSystem.ssp" in out
    code = main(["build", "--out", str(tmp_path / "p"), "--model", "PassiveController"])
    assert code == 0 and not (tmp_path / "p" / "PipeControlSystem.ssp").exists()  # no plant: no SSP


# -- pipe-cosim run --system ------------------------------------------------------------------------------
def test_run_system_gives_the_results_of_the_equivalent_scenario(capsys, ssp_file, fmu_dir, tmp_path):
    code, out, err = run(capsys, "--system", str(ssp_file), "--stop", "0.2", "--out", str(tmp_path / "ssp"))
    assert code == 0, err
    assert "PipeControlSystem" in out and "PipeControlSystem" in (tmp_path / "ssp" / "report.md").read_text()
    code, _, err = run(capsys, CASE, "--stop", "0.2", "--out", str(tmp_path / "case"), "--fmu-dir", str(fmu_dir),
                       "--fmus", "python")  # the SSP holds the Python FMUs
    assert code == 0, err
    a = (tmp_path / "ssp" / "PipeControlSystem" / "timeseries.csv").read_text()
    b = (tmp_path / "case" / CASE / "timeseries.csv").read_text()
    assert len(a.splitlines()) == 22 and a == b  # bit-identical time series
    ma = json.loads((tmp_path / "ssp" / "PipeControlSystem" / "metrics.json").read_text())
    mb = json.loads((tmp_path / "case" / CASE / "metrics.json").read_text())
    assert ma == {k: v for k, v in mb.items() if k not in TWIN_KEYS}  # no twin: no reductions


def _rewrite(src: Path, dst: Path, edit=None, drop=()) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name in drop:
                continue
            data = zin.read(name)
            if name == "SystemStructure.ssd" and edit is not None:
                data = edit(data.decode()).encode()
            zout.writestr(name, data)
    return dst


@pytest.mark.parametrize("case, fragments", [
    ("missing", ("SSP file", "not found")),
    ("not-a-zip", ("not an SSP file: not a zip archive",)),
    ("no-ssd", ("no SystemStructure.ssd",)),
    ("unknown-fmu", ("component 'controller'", "source 'resources/NoSuch.fmu' is not in the SSP")),
    ("bad-port", ("connection", "component 'controller' has no port 'q9[1]'")),
    ("bad-component", ("no component 'nobody'",)),
    ("bad-parameter", ("FMU RotatingPipe has no variable 'no_such'",)),
    ("transformation", ("transformations (LinearTransformation) are not supported",)),
    ("not-xml", ("not well-formed XML",)),
    ("with-names", ("takes no scenario names",)),
])
def test_bad_ssp_files_exit_2_with_a_message(capsys, ssp_file, tmp_path, case, fragments):
    path, extra = tmp_path / f"{case}.ssp", []
    ssd = 'startElement="plant" startConnector="q1[1]" endElement="controller" endConnector="q1[1]"'
    if case == "not-a-zip":
        path.write_text("no zip")
    elif case == "no-ssd":
        _rewrite(ssp_file, path, drop=("SystemStructure.ssd",))
    elif case == "unknown-fmu":
        _rewrite(ssp_file, path,
                 lambda t: t.replace("resources/AdaptiveRobustController.fmu", "resources/NoSuch.fmu"))
    elif case == "bad-port":
        _rewrite(ssp_file, path, lambda t: t.replace(ssd, ssd.replace('endConnector="q1[1]"', 'endConnector="q9[1]"')))
    elif case == "bad-component":
        _rewrite(ssp_file, path,
                 lambda t: t.replace(ssd, ssd.replace('endElement="controller"', 'endElement="nobody"')))
    elif case == "bad-parameter":
        with zipfile.ZipFile(ssp_file) as z:
            text = z.read("resources/plant.ssv").decode()
        _rewrite(ssp_file, path, drop=("resources/plant.ssv",))
        with zipfile.ZipFile(path, "a") as z:
            z.writestr("resources/plant.ssv", text.replace('name="U"', 'name="no_such"'))
    elif case == "transformation":
        _rewrite(ssp_file, path, lambda t: t.replace(
            f"<ssd:Connection {ssd} />",
            f'<ssd:Connection {ssd}><ssc:LinearTransformation factor="2" /></ssd:Connection>'))
    elif case == "not-xml":
        _rewrite(ssp_file, path, lambda t: t[: len(t) // 2])
    elif case == "with-names":
        path, extra = ssp_file, [CASE]
    code, _, err = run(capsys, *extra, "--system", str(path), "--stop", "0.01", "--out", str(tmp_path / "out"))
    assert code == 2, err
    for f in fragments:
        assert f in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "PipeControlSystem").exists()


# -- OSP libcosim ---------------------------------------------------------------------------------------------
def _libcosim(ssp_file, stop, every):
    proc = subprocess.run([sys.executable, "-m", "harness.interop.libcosim_run", str(ssp_file), "--stop", str(stop),
                           "--every", str(every)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return {k: np.array(v) for k, v in json.loads(proc.stdout).items()}


def _harness(ssp_file, stop, master, tmp_path):
    ssp = load_ssp(ssp_file)
    try:
        s = system_scenario(ssp).with_(stop_time=stop, master=master)
        result = run_scenario(s, None, None, tmp_path / master, progress=False, ssp=ssp)
    finally:
        ssp.close()
    assert result.error is None, result.error
    return result.series


@pytest.mark.skipif(sys.version_info < (3, 11), reason="libcosimpy (test extra) has wheels for Python >= 3.11 only")
def test_libcosim_runs_the_ssp_like_the_harness_with_libcosims_coupling(ssp_file, fmu_dir, tmp_path, monkeypatch):
    stop = 0.5
    lc = _libcosim(ssp_file, stop, 10)  # every 10 steps = the harness's 10 ms output interval
    assert len(lc["time"]) == 50 and lc["time"][-1] == pytest.approx(stop)
    ref = _harness(ssp_file, stop, "jacobi-delayed", tmp_path)
    np.testing.assert_allclose(lc["time"], ref["time"][1:], rtol=0, atol=1e-15)
    scale = np.max(np.abs(ref["tip_lateral"]))
    assert scale > 1e-6  # the spin-up has deflected the tip (the controlled seed-appendix case: ~6 um in 0.5 s)
    for name in ("tip_lateral", "tip_axial"):
        assert np.max(np.abs(lc[name] - ref[name][1:])) <= 1e-12 * np.max(np.abs(ref[name]))
    # the harness's Jacobi feeds the controller's v_a(q(t_k)) through in the same step; libcosim one step later.
    # The default law cancels nearly all of the quasi-static deflection (what is left is a few um, and less the
    # better the law), so the delay's effect is measured against what the controller acts on, the uncontrolled
    # twin's deflection over the same 0.5 s: visible (> 1e-5 of it) and a perturbation of the control effort of
    # order omega h (0.035 at the second bending mode, 35 rad/s, h = 1 ms): below 0.1 of it
    jac = _harness(ssp_file, stop, "jacobi", tmp_path)
    scenarios = load()
    twin = scenarios[scenarios[CASE].twin].with_(stop_time=stop)
    passive = run_scenario(twin, fmu_dir / "RotatingPipe.fmu", fmu_dir / "PassiveController.fmu", tmp_path / "twin",
                           progress=False)
    assert passive.error is None, passive.error
    lag = np.max(np.abs(lc["tip_lateral"] - jac["tip_lateral"][1:])) / np.max(np.abs(passive.series["tip_lateral"]))
    assert 1e-5 < lag < 0.1, lag

    # what is left (round-off) is libcosim's time in integer nanoseconds: with its time points
    # (t = n_ns / 1e9, h = t_next - t) the harness's delayed Jacobi is bit-identical to libcosim
    do_step = fmi.FMUInstance.do_step

    def ns_do_step(self, t, h):
        n, dn = round(t * 1e9), round(h * 1e9)
        do_step(self, n / 1e9, (n + dn) / 1e9 - n / 1e9)

    monkeypatch.setattr(fmi.FMUInstance, "do_step", ns_do_step)
    ns = _harness(ssp_file, stop, "jacobi-delayed", tmp_path / "ns")
    assert np.array_equal(lc["tip_lateral"], ns["tip_lateral"][1:])
    assert np.array_equal(lc["tip_axial"], ns["tip_axial"][1:])


def test_libcosim_runner_reports_a_bad_file(tmp_path):
    bad = tmp_path / "bad.ssp"
    bad.write_text("no zip")
    proc = subprocess.run([sys.executable, "-m", "harness.interop.libcosim_run", str(bad), "--stop", "0.1"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "libcosim cannot load" in proc.stderr and "Traceback" not in proc.stderr
