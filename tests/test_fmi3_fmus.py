"""The FMI 3.0 co-simulation FMUs (dist/fmi3, harness/packaging/fmi3_fmu.py over fmu_common/native/fmi3_cosim.c).

- Packaging: FMPy's FMI 3.0 schema validation and rules pass; arrays with <Dimension> referencing the structural
  parameter n_modes; every FMI 2.0 variable of the native FMU is there under the same name (an array element as
  q1[k] of the array q1) with the same causality, unit and start.
- Behaviour through the harness's FMU3Instance (FMPy's FMU3Slave): errors naming the variable, the structural
  parameter, the state machine, FMU state get/set/serialize reproducing a run bit for bit.
- Agreement: a seed case with the FMI 3.0 pair and with mixed pairs equals the native FMI 2.0 pair to 1e-12 of the
  peak (2 s here; ``PIPECOSIM_FMI3_AGREEMENT_STOP=20`` for the full 20 s, result in docs/interop.md).
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from harness.cosim.fmi3 import FMU3Instance, open_fmu
from harness.errors import FMUCallError
from harness.packaging.fmi3_fmu import build_fmi3_fmus, validate_fmi3
from harness.studies.run import run_scenario
from harness.studies.scenarios import load

MODELS = ("RotatingPipe", "AdaptiveRobustController", "PDController", "PassiveController", "SensorController")
MINGW, WINE = shutil.which("x86_64-w64-mingw32-gcc"), shutil.which("wine")
HOST = Path(__file__).parent / "native" / "fmi3_host.c"
STOP = float(os.environ.get("PIPECOSIM_FMI3_AGREEMENT_STOP", "2.0"))
_BUILT: dict = {}


@pytest.fixture(scope="module")
def fmi3(tmp_path_factory):
    if "fmi3" not in _BUILT:
        out = tmp_path_factory.mktemp("fmi3")
        _BUILT["fmi3"] = {p.stem: p for p in build_fmi3_fmus(out, 3, win64=bool(MINGW))}
    return _BUILT["fmi3"]


def _md(path):
    return ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))


# -- packaging ----------------------------------------------------------------------------------------------
def test_fmpy_validates_every_fmi3_fmu_and_the_binary_needs_no_python(fmi3):
    for model in MODELS:
        assert validate_fmi3(fmi3[model]) == [], model
        names = zipfile.ZipFile(fmi3[model]).namelist()
        assert f"binaries/x86_64-linux/{model}.so" in names and "documentation/index.html" in names
        root = _md(fmi3[model])
        assert root.get("fmiVersion") == "3.0" and root.find("CoSimulation") is not None
    with zipfile.ZipFile(fmi3["RotatingPipe"]) as z, z.open("binaries/x86_64-linux/RotatingPipe.so") as f:
        so = f.read()
    assert b"libpython" not in so


def test_arrays_have_dimensions_and_n_modes_is_a_fixed_structural_parameter(fmi3):
    for model in ("RotatingPipe", "AdaptiveRobustController"):
        root = _md(fmi3[model])
        by_name = {v.get("name"): v for v in root.find("ModelVariables")}
        n = by_name["n_modes"]
        assert (n.tag, n.get("causality"), n.get("variability"), n.get("start"), n.get("min"), n.get("max")) == \
            ("UInt64", "structuralParameter", "fixed", "3", "3", "3")
        for name in ("q1", "q2", "q1_dot", "q2_dot"):
            dim = by_name[name].find("Dimension")
            assert dim.get("valueReference") == n.get("valueReference"), (model, name)
        assert by_name["v_a"].tag == "Float64" and by_name["v_a"].get("unit") == "V"
        assert by_name["time"].get("causality") == "independent"


def test_same_names_units_and_defaults_as_the_native_fmi2_fmus(fmi3, native):
    from fmpy import read_model_description

    for model in MODELS:
        inst = FMU3Instance(fmi3[model], "x")
        try:
            md2 = read_model_description(str(native[model]))
            for v in md2.modelVariables:
                if v.name in ("n_modes", "n_channels"):
                    continue
                w = inst.variables[v.name]
                assert (w.causality, w.variability, w.unit or None) == (v.causality, v.variability, v.unit or None), v.name
                assert w.type == v.type, v.name
                if v.start is not None and v.type == "Real":
                    assert w.start == float(v.start), v.name
                elif v.start is not None and v.type in ("Integer", "Enumeration"):
                    assert w.start == int(v.start), v.name
            assert set(inst.variables) == {v.name for v in md2.modelVariables} | ({"n_modes"} if model != "RotatingPipe"
                                                                                   else set())
        finally:
            inst.close()


# -- behaviour ------------------------------------------------------------------------------------------------
def _initialised(path, name="p", values=None):
    inst = open_fmu(path, name)
    assert isinstance(inst, FMU3Instance)
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    if values:
        inst.set_values(values)
    inst.exit_initialization_mode()
    return inst


def test_bad_values_name_the_variable_element_and_leave_the_old_value(fmi3):
    inst = _initialised(fmi3["RotatingPipe"])
    try:
        with pytest.raises(FMUCallError) as err:
            inst.set_values({"v_a[2]": 1e9})
        text = str(err.value)
        assert "fmi3SetFloat64: input 'v_a[2]' = 1000000000.0 V is not accepted" in text and "v_max" in text
        assert inst.get_value("v_a") == [0.0, 0.0]
        inst.set_values({"v_a": [1.0, -2.0]})  # the array by its own name
        assert inst.get_value("v_a[2]") == -2.0
        with pytest.raises(FMUCallError, match="parameter 'L' is fixed"):
            inst.set_values({"L": 1.0})
        with pytest.raises(FMUCallError, match="structural parameter 'n_modes' cannot be set in mode 'StepMode'"):
            inst.set_values({"n_modes": 3})
        with pytest.raises(FMUCallError, match=r"nValues = 1 is not accepted; accepted: 3"):
            inst.call("fmi3GetFloat64", (ctypes.c_uint * 1)(inst.arrays["q1"].value_reference), 1,
                      (ctypes.c_double * 1)(), 1)
        with pytest.raises(FMUCallError, match=r"communicationStepSize = -0.001 s is not accepted"):
            inst.do_step(0.0, -1e-3)
    finally:
        inst.close()


def test_structural_parameter_accepts_only_the_built_value_in_configuration_mode(fmi3):
    inst = FMU3Instance(fmi3["AdaptiveRobustController"], "c")
    try:
        inst.call("fmi3EnterConfigurationMode")
        inst.set_values({"n_modes": 3})
        with pytest.raises(FMUCallError, match=r"structural parameter 'n_modes' = 4 is not accepted; accepted: 3 "
                                               r"only"):
            inst.set_values({"n_modes": 4})
        with pytest.raises(FMUCallError, match="cannot be set in ConfigurationMode"):
            inst.set_values({"v_max": 100.0})
        inst.call("fmi3ExitConfigurationMode")
        assert inst.get_value("n_modes") == 3
        with pytest.raises(FMUCallError, match="fmi3DoStep.*refused in mode 'Instantiated'"):
            inst.do_step(0.0, 1e-3)
    finally:
        inst.close()


def test_fmu_state_get_set_and_serialize_reproduce_the_run(fmi3):
    inst = _initialised(fmi3["RotatingPipe"], values={"omega": 2.0, "t_spinup": 0.5})
    other = _initialised(fmi3["RotatingPipe"], "q")
    try:
        t, h = 0.0, 1e-3
        for _ in range(50):
            inst.do_step(t, h)
            t += h
        state = ctypes.c_void_p()
        inst.call("fmi3GetFMUState", ctypes.byref(state))
        size = ctypes.c_size_t()
        inst.call("fmi3SerializedFMUStateSize", state, ctypes.byref(size))
        data = (ctypes.c_uint8 * size.value)()
        inst.call("fmi3SerializeFMUState", state, data, size)
        for _ in range(50):
            inst.do_step(t + _ * h, h)
        after = inst.get_value("q2") + [inst.get_value("tip_lateral")]
        inst.call("fmi3SetFMUState", state)
        for k in range(50):
            inst.do_step(t + k * h, h)
        assert inst.get_value("q2") + [inst.get_value("tip_lateral")] == after
        inst.call("fmi3FreeFMUState", ctypes.byref(state))
        restored = ctypes.c_void_p()
        other.call("fmi3DeserializeFMUState", data, size, ctypes.byref(restored))
        other.call("fmi3SetFMUState", restored)
        for k in range(50):
            other.do_step(t + k * h, h)
        assert other.get_value("q2") + [other.get_value("tip_lateral")] == after
        assert abs(after[-1]) > 0
        data[0] ^= 1
        with pytest.raises(FMUCallError, match="not a state serialized by this FMU"):
            other.call("fmi3DeserializeFMUState", data, size, ctypes.byref(restored))
    finally:
        inst.close()
        other.close()


def test_binary_loads_in_a_c_process_without_python(fmi3, tmp_path):
    """dlopen the .so and call fmi3GetVersion from a plain C program in an environment without Python."""
    from native_support import clean_env

    with zipfile.ZipFile(fmi3["PassiveController"]) as z:
        so = tmp_path / "PassiveController.so"
        so.write_bytes(z.read("binaries/x86_64-linux/PassiveController.so"))
    src = tmp_path / "v.c"
    src.write_text('#include <dlfcn.h>\n#include <stdio.h>\nint main(int c, char** v) { void* h = dlopen(v[1], '
                   'RTLD_NOW | RTLD_LOCAL); if (!h) { puts(dlerror()); return 1; } const char* (*f)(void) = '
                   '(const char* (*)(void))dlsym(h, "fmi3GetVersion"); puts(f()); return 0; }\n')
    subprocess.run(["cc", str(src), "-o", str(tmp_path / "v"), "-ldl"], check=True)
    out = subprocess.run([str(tmp_path / "v"), str(so)], capture_output=True, text=True, env=clean_env())
    assert out.returncode == 0 and out.stdout.strip() == "3.0", out.stdout


# -- agreement ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["appendix-w1-u0.5-ar", "full-w2-u1-ar"])
def test_fmi3_pair_and_mixed_pairs_equal_the_native_fmi2_pair(fmi3, native, case):
    scenario = load()[case].with_(stop_time=STOP)
    ctl = scenario.controller
    runs = {}
    for label, plant, controller in (("2.0", native, native), ("3.0", fmi3, fmi3), ("3.0 plant", fmi3, native),
                                     ("3.0 controller", native, fmi3)):
        result = run_scenario(scenario, plant["RotatingPipe"], controller[ctl], None, progress=False)
        assert result.error is None, (label, result.error)
        runs[label] = result.series
    ref = runs["2.0"]
    peak = np.max(np.abs(ref["tip_lateral"]))
    assert peak > 1e-6  # the controlled seed-appendix case holds the tip to ~10 um in 2 s
    for label, series in runs.items():
        assert set(series) == set(ref), label  # the recorder sees the same flat names
        dev = np.max(np.abs(series["tip_lateral"] - ref["tip_lateral"])) / peak
        volts = max(np.max(np.abs(series[v] - ref[v])) for v in ("v_a[1]", "v_a[2]"))
        assert dev <= 1e-12 and volts <= 1e-12 * 200.0, (label, dev, volts)


# -- pipe-cosim check ------------------------------------------------------------------------------------------
def test_pipe_cosim_check_passes_every_fmi3_fmu_with_the_fmi3_calls(fmi3, capsys):
    from harness.cli import main

    status = main(["check", *[str(fmi3[m]) for m in MODELS], "--steps", "10", "--strict"])
    out = capsys.readouterr().out
    assert status == 0, out
    from harness.check.catalog import CHECK_IDS

    summary = out.strip().splitlines()[-1]
    passed = len(MODELS) * (len(CHECK_IDS) + 1) - 1  # + the exit line; 1 n/a: Passive has no fixed parameter
    assert summary.startswith(f"pipe-cosim check: {len(MODELS)} FMU(s): {passed} passed, 0 failed"), summary
    assert "fmi3DoStep past a defined stopTime: stopTime = 0.002 s defined" in out
    assert "fmi3SerializeFMUState/fmi3DeserializeFMUState into a fresh instance" in out
    assert "fmi3EnterConfigurationMode in Step Mode: fmi3EnterConfigurationMode returned fmi3Error" in out
    assert "fmi2" not in out  # every call and status named as FMI 3.0's


def test_every_dimension_references_a_variable_declared_before_it(fmi3):
    """FMI 3.0 allows any order; fmusim 0.0.39 crashes on a forward reference, so the build keeps this order."""
    for model in MODELS:
        seen = set()
        for v in _md(fmi3[model]).find("ModelVariables"):
            for d in v.findall("Dimension"):
                assert d.get("start") is not None or d.get("valueReference") in seen, (model, v.get("name"))
            seen.add(v.get("valueReference"))


def test_ssp_over_the_fmi3_set_runs_like_the_fmi2_pair(fmi3, native, tmp_path):
    from harness.cosim.ssp import DEFAULT_SCENARIO, load_ssp
    from harness.packaging.ssp import write_ssp
    from harness.studies.run import system_scenario

    path = write_ssp(tmp_path, fmu_dir=fmi3["RotatingPipe"].parent, fmus="fmi3")
    assert path.name == "PipeControlSystem-fmi3.ssp"
    ssd = ET.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    ends = {(c.get("startConnector"), c.get("endConnector")) for c in ssd.iterfind(".//ssd:Connection", ns)}
    assert ends == {(a, a) for a in ("q1", "q2", "q1_dot", "q2_dot", "v_a", "Omega", "Omega_dot")}  # one per array
    ssp = load_ssp(path)
    try:
        assert len(ssp.connections) == 4 * 3 + 2 + 2  # read back element by element (and the hub motion)
        scenario = system_scenario(ssp).with_(stop_time=STOP)
        got = run_scenario(scenario, None, None, None, progress=False, ssp=ssp)
    finally:
        ssp.close()
    assert got.error is None, got.error
    case = load()[DEFAULT_SCENARIO].with_(stop_time=STOP)
    ref = run_scenario(case, native["RotatingPipe"], native[case.controller], None, progress=False).series
    assert np.array_equal(got.series["tip_lateral"], ref["tip_lateral"])
    assert np.array_equal(got.series["v_a[1]"], ref["v_a[1]"])


# -- C importers: linux64 without Python, win64 under wine -------------------------------------------------------
def _host(out_dir: Path, cc: str, exe: str) -> Path:
    import fmpy

    target = out_dir / exe
    libs = [] if exe.endswith(".exe") else ["-ldl"]
    subprocess.run([cc, "-std=c99", "-O1", f"-I{Path(fmpy.__file__).parent / 'c-code'}", str(HOST), "-o", str(target),
                    *libs], check=True)
    return target


def _host_run(cmd, env):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "refused ok" in proc.stdout, proc.stdout  # the zero step got fmi3Error
    return [float(line.split()[2]) for line in proc.stdout.splitlines() if line.startswith("out ")]


PLANT_CASE = dict(steps=300, h=1e-3, inputs={"v_a": [40.0, -25.0], "omega": [2.0]}, output="q2")
HOST_CASES = {"RotatingPipe": PLANT_CASE}
for _ctl in ("AdaptiveRobustController", "PDController", "PassiveController"):
    HOST_CASES[_ctl] = dict(steps=50, h=1e-3, inputs={"q2": [2e-3, -1e-4, 0.0], "q2_dot": [1e-2, 0.0, 0.0]},
                            output="v_a")
HOST_CASES["SensorController"] = dict(steps=50, h=1e-3, inputs={"v_s": [0.3, -0.2], "Omega": [0.5], "Omega_dot": [0.1]},
                                      output="v_a")


def _host_args(fmu, case=PLANT_CASE):
    inst = FMU3Instance(fmu, "vrs")
    try:
        vr = lambda n: inst.variable(n).value_reference  # noqa: E731
        args = [inst.md.instantiationToken, str(case["steps"]), repr(case["h"]), str(vr(case["output"])),
                str(inst.arrays[case["output"]].size)]
        return args + [f"{vr(n)}=" + ",".join(map(repr, v)) for n, v in case["inputs"].items()]
    finally:
        inst.close()


@pytest.mark.parametrize("model", MODELS)
def test_each_fmu_in_a_c_importer_without_python_equals_fmpy(fmi3, tmp_path, model):
    from native_support import clean_env

    case = HOST_CASES[model]
    host = _host(tmp_path, shutil.which("cc") or "gcc", "fmi3_host")
    with zipfile.ZipFile(fmi3[model]) as z:
        so = tmp_path / f"{model}.so"
        so.write_bytes(z.read(f"binaries/x86_64-linux/{model}.so"))
    got = _host_run([str(host), str(so), *_host_args(fmi3[model], case)], clean_env())
    values = {n: (v if len(v) > 1 else v[0]) for n, v in case["inputs"].items()}
    inst = _initialised(fmi3[model], values=values)
    try:
        expected = []
        for k in range(case["steps"]):
            inst.do_step(k * case["h"], case["h"])
            expected += inst.get_value(case["output"])
    finally:
        inst.close()
    assert got == expected  # the same binary, the same calls: bit for bit
    assert max(map(abs, got)) > 0 or model == "PassiveController"


@pytest.mark.skipif(not (MINGW and WINE), reason="the win64 check needs mingw-w64 and wine (apt-get install "
                    "mingw-w64 wine); without them win64 is untested on this machine (docs/interop.md)")
def test_win64_binary_under_wine_equals_linux64(fmi3, tmp_path):
    from native_support import clean_env

    linux, win = _host(tmp_path, shutil.which("cc") or "gcc", "fmi3_host"), _host(tmp_path, MINGW, "fmi3_host.exe")
    with zipfile.ZipFile(fmi3["RotatingPipe"]) as z:
        z.extractall(tmp_path / "fmu")
    binaries = tmp_path / "fmu" / "binaries"
    args = _host_args(fmi3["RotatingPipe"])
    expected = _host_run([str(linux), str(binaries / "x86_64-linux" / "RotatingPipe.so"), *args], clean_env())
    env = clean_env(WINEDEBUG="-all", WINEPREFIX=os.environ.get("WINEPREFIX", str(Path.home() / ".wine")))
    dll = binaries / "x86_64-windows" / "RotatingPipe.dll"
    got = _host_run([WINE, str(win), "Z:" + str(dll).replace("/", "\\"), *args], env)
    assert len(got) == len(expected) == PLANT_CASE["steps"] * 3
    scale = max(abs(x) for x in expected)
    assert max(abs(a - b) for a, b in zip(got, expected)) <= 1e-12 * scale


def test_an_element_of_an_array_parameter_is_set_by_its_fmi2_name(fmi3):
    inst = FMU3Instance(fmi3["AdaptiveRobustController"], "c")
    try:
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        before = inst.get_value("K_D")
        inst.set_values({"K_D[2]": 0.5})  # read the array, change one element, write it whole
        assert inst.get_value("K_D") == before[:1] + [0.5] + before[2:]
        assert inst.get_value("gamma[2]") == inst.variables["gamma[2]"].start  # a run of differing units: scalars
        with pytest.raises(FMUCallError, match=r"parameter 'K_D\[3\]' = -1.0 N.s/m is not accepted"):
            inst.set_values({"K_D[3]": -1.0})
        assert inst.get_value("K_D[3]") == before[2]
    finally:
        inst.close()


def test_int64_enumerations_booleans_strings_uint64_and_debug_logging(fmi3):
    inst = FMU3Instance(fmi3["RotatingPipe"], "p", logging=False)
    try:
        assert inst.variables["spinup_profile"].fmi3_type == "Enumeration"  # accessed with fmi3Get/SetInt64
        inst.set_values({"spinup_profile": "constant", "piezo_stiffness": False})
        assert inst.get_value("spinup_profile") == 3 and inst.get_value("piezo_stiffness") is False
        with pytest.raises(FMUCallError, match=r"fmi3SetInt64: parameter 'spinup_profile' = 5 is not accepted; "
                                               r"accepted: 1 \(smooth\), 2 \(ramp\), 3 \(constant\), 4 \(input\)"):
            inst.call("fmi3SetInt64", (ctypes.c_uint * 1)(inst.variable("spinup_profile").value_reference), 1,
                      (ctypes.c_int64 * 1)(5), 1)
        assert inst.get_value("fmu_code").endswith("native C FMI 3.0")
        assert (inst.get_value("n_modes"), inst.get_value("n_channels")) == (3, 2)
        with pytest.raises(FMUCallError, match="no Float64 variable has valueReference"):  # an Int64 one
            inst.call("fmi3GetFloat64", (ctypes.c_uint * 1)(inst.variable("spinup_profile").value_reference), 1,
                      (ctypes.c_double * 1)(), 1)
        assert inst.take_messages() == []
        inst.call("fmi3SetDebugLogging", True, 0, None)  # every category on
        inst.setup_experiment(0.0)
        inst.enter_initialization_mode()
        with pytest.raises(FMUCallError, match="category 'logNothing' is not accepted"):
            inst.call("fmi3SetDebugLogging", True, 1, (ctypes.c_char_p * 1)(b"logNothing"))
    finally:
        inst.close()


# -- command line ---------------------------------------------------------------------------------------------
def test_build_fmi3_and_run_with_plant_option(fmi3, tmp_path, capsys):
    from harness.cli import main

    assert main(["build", "--fmi3", "--model", "PassiveController", "--out", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    assert "fmi3/PassiveController.fmu" in out and "FMI 3.0, native C" in out and "validate_fmu: no problems" in out
    assert sorted(p.name for p in (tmp_path / "d").rglob("*.fmu")) == ["PassiveController.fmu"]
    status = main(["run", "appendix-w1-u0.5-ar", "--plant", str(fmi3["RotatingPipe"]), "--fmu-dir",
                   str(fmi3["RotatingPipe"].parent), "--stop", "0.2", "--out", str(tmp_path / "r"), "--jobs", "1",
                   "--no-figures", "--no-progress"])
    assert status == 0, capsys.readouterr()
    header = (tmp_path / "r" / "appendix-w1-u0.5-ar" / "timeseries.csv").read_text().splitlines()[0]
    assert "q1[1]" in header and "v_a[2]" in header  # the 3.0 plant recorded by its elements' names


@pytest.mark.parametrize("model", ["RotatingPipe", "AdaptiveRobustController"])
def test_random_fmi3_call_sequences_never_crash(fmi3, model):
    """3000 random FMI 3.0 calls (wrong nValues, types and modes, corrupted state bytes) in a child process."""
    import sys

    script = Path(__file__).with_name("fmi3_fuzz.py")
    proc = subprocess.run([sys.executable, str(script), str(fmi3[model]), "7", "3000"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "no other status, no crash" in proc.stdout


def test_a_partial_array_transfer_keeps_the_other_elements(fmi3, native):
    """v_a[2] alone from a 2.0 source into a 3.0 plant: the array is read, one element changed, written whole."""
    plant = _initialised(fmi3["RotatingPipe"])
    try:
        plant.set_values({"v_a": [7.0, 0.0]})
        dst, _ = plant.buffer(["v_a[2]"])
        values = (ctypes.c_double * 1)(-3.0)  # what a 2.0 FMU's buffer of one Real holds
        plant.setter(dst, values)()
        assert plant.get_value("v_a") == [7.0, -3.0]
        src, out = plant.buffer(["q2[3]", "tip_lateral", "q1[1]"])  # gathered from two arrays and a scalar
        plant.do_step(0.0, 1e-3)
        plant.getter(src, out)()
        assert list(out) == [plant.get_value("q2")[2], plant.get_value("tip_lateral"), plant.get_value("q1")[0]]
    finally:
        plant.close()


def test_other_mode_counts_build_with_their_own_structural_parameter(tmp_path):
    path = build_fmi3_fmus(tmp_path, 2, ["PassiveController"], win64=False)[0]
    assert validate_fmi3(path) == []
    inst = FMU3Instance(path, "p")
    try:
        assert inst.get_value("n_modes") == 2 and inst.arrays["q2_dot"].size == 2
        with pytest.raises(FMUCallError, match="structural parameter 'n_modes' = 3 is not accepted; accepted: 2 only"):
            inst.set_values({"n_modes": 3})
    finally:
        inst.close()


def test_a_buffer_over_several_fmi3_types_reads_and_writes_each_with_its_call(fmi3):
    inst = FMU3Instance(fmi3["RotatingPipe"], "p")
    try:
        names = ["spinup_profile", "n_channels", "flow_profile"]  # Int64 (enumerations) and UInt64 in one buffer
        plan, values = inst.buffer(names, "Integer")
        inst.get_into(plan, values, "Integer")
        assert list(values) == [1, 2, 1]
        dst, _ = inst.buffer(["spinup_profile", "n_modes"], "Integer")  # Int64 and the UInt64 structural parameter
        inst.set_from(dst, (ctypes.c_int * 2)(3, 3), "Integer")
        assert (inst.get_value("spinup_profile"), inst.get_value("n_modes")) == (3, 3)
    finally:
        inst.close()


def test_messages_are_the_native_fmi2_messages_with_the_fmi3_call_names(fmi3, native):
    from harness.cosim.fmi import FMUInstance

    texts = []
    for cls, path in ((FMUInstance, native["RotatingPipe"]), (FMU3Instance, fmi3["RotatingPipe"])):
        inst = cls(path, "p")
        try:
            inst.setup_experiment(0.0)
            inst.enter_initialization_mode()
            got = []
            for name, value in (("U", -1.0), ("omega", float("nan")), ("v_a[1]", 1e9), ("L", 2.0)):
                with pytest.raises(FMUCallError) as err:
                    inst.set_values({name: value})
                got.append(next(m for m in err.value.messages if "logStatusError" in m))
            texts.append(got)
        finally:
            inst.close()
    two, three = texts
    assert [t.replace("fmi2SetReal", "fmi3SetFloat64").replace("--native", "--fmi3") for t in two] == three
    assert "parameter 'U' = -1.0 m/s is not accepted; accepted: a finite number in [0, inf) m/s" in three[0]
