"""Native FMUs (dist/native, plain C): no Python at run time, the same interface and answers as the Python FMUs.

- the binary needs only libc and libm (``readelf -d``), and a C importer with no Python in its process and no
  Python variables in its environment (tests/native/fmi2_host.c) runs it to the same trajectory as FMPy;
- the model description lists the Python FMU's variables with the same names, value references, causality,
  variability, units and defaults; build-time parameters are declared (min = max = the built value);
- the controllers give the Python laws' voltages to round-off for the same inputs;
- bad calls give fmi2Error with the same message as the Python FMU (the wording of GuardedSlave), and the
  instance stays usable;
- ``pipe-cosim check`` passes on every native FMU.
"""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmu_support import Instance, expect_error
from native_support import NATIVE_MODELS, clean_env, compile_host

from harness.check.runner import run_checks

CONTROLLERS = ("AdaptiveRobustController", "PDController", "PassiveController")
H = 1e-3
# per FMU: the output compared, and inputs held constant (the controllers get a deflected, moving pipe)
HOST_CASES = {
    "RotatingPipe": ("tip_lateral", {"v_a[1]": 40.0, "v_a[2]": -25.0}),
    "AdaptiveRobustController": ("v_a[1]", {"q2[1]": 2e-3, "q2[2]": -1e-4, "q2_dot[1]": 1e-2}),
    "PDController": ("v_a[2]", {"q2[1]": 2e-3, "q2_dot[1]": 1e-2}),
    "PassiveController": ("v_a[1]", {"q2[1]": 2e-3}),
    "SensorController": ("v_a[1]", {"v_s[1]": 0.3, "v_s[2]": -0.2, "Omega": 0.5, "Omega_dot": 0.1}),
}


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("host"))


# -- no Python --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_binary_needs_only_libc_and_libm(native, tmp_path, model):
    unzip = Path(extract(str(native[model]), unzipdir=str(tmp_path / "fmu")))
    so = unzip / "binaries" / "linux64" / f"{model}.so"
    dynamic = subprocess.run(["readelf", "-d", str(so)], capture_output=True, text=True, check=True).stdout
    needed = sorted(line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line)
    assert needed == ["libc.so.6", "libm.so.6"], needed
    symbols = subprocess.run(["readelf", "--dyn-syms", "-W", str(so)], capture_output=True, text=True,
                             check=True).stdout
    undefined = {line.split()[-1].split("@")[0] for line in symbols.splitlines() if " UND " in line and
                 len(line.split()) >= 8}
    assert not {s for s in undefined if s.startswith(("dlopen", "Py", "_Py"))}, undefined  # loads nothing
    exported = {line.split()[-1] for line in symbols.splitlines() if " GLOBAL " in line and " UND " not in line}
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2SerializeFMUstate"} <= exported
    md = read_model_description(str(native[model]))
    assert md.coSimulation.needsExecutionTool is False


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_runs_in_a_c_importer_without_python_as_in_fmpy(native, host, tmp_path, model):
    fmu = native[model]
    out, inputs = HOST_CASES[model]
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    binary = unzip / "binaries" / "linux64" / f"{model}.so"
    steps = 300
    args = [str(host), str(binary), md.guid, (unzip / "resources").as_uri(), str(steps), repr(H), str(vr[out])]
    args += [f"{vr[name]}={value!r}" for name, value in inputs.items()]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120, env=clean_env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "python in process before load: no"
    assert lines[-1] == "python in process after run: no"
    assert not [line for line in lines if line.startswith("status ")], proc.stdout
    values = [float(line.split()[2]) for line in lines if line.startswith("out ")]

    inst = Instance(fmu, "reference")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set_values(inputs)
    inst.fmu.exitInitializationMode()
    reference = []
    for k in range(steps):
        inst.set_values(inputs)
        inst.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        reference.append(inst.get(out))
    inst.close()
    assert values == reference
    if model != "PassiveController":
        assert values[-1] != 0.0
    assert "zero step status 3" in lines
    assert any(line.startswith("log 3: ") and "communicationStepSize = 0.0 s is not accepted" in line
               for line in lines), proc.stdout


# -- same interface as the Python FMU -------------------------------------------------------------------
@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_same_variables_as_the_python_fmu(native, python_fmus, model):
    py = read_model_description(str(python_fmus[model]))
    nat = read_model_description(str(native[model]))

    def row(v):
        return (v.name, v.valueReference, v.type, v.causality, v.variability, v.initial, v.unit, v.declaredType and
                v.declaredType.name)
    assert [row(v) for v in nat.modelVariables] == [row(v) for v in py.modelVariables]
    fixed = []
    for a, b in zip(py.modelVariables, nat.modelVariables):
        if a.name == "fmu_code":
            continue
        if "compiled into this native FMU" in b.description:  # declared as such, same default, min = max = it
            fixed.append(a.name)
            assert b.start == a.start and b.causality == "parameter" and b.variability == "fixed"
            if b.type == "Real":
                assert float(b.min) == float(b.max) == float(b.start)
        else:
            assert (a.start, a.min, a.max, a.description) == (b.start, b.min, b.max, b.description), a.name
    for section in ("UnitDefinitions", "TypeDefinitions", "DefaultExperiment", "LogCategories"):
        assert _section(native[model], section) == _section(python_fmus[model], section), section
    assert [(o.variable.name, [d.name for d in o.dependencies]) for o in nat.outputs] == \
        [(o.variable.name, [d.name for d in o.dependencies]) for o in py.outputs]
    if model in ("AdaptiveRobustController", "PDController", "SensorController"):
        # the nominal structure the patch-basis K_pea is computed for; piezo_stiffness stays settable (two compiled)
        structure = {"L", "r_out", "r_in", "EI", "rho", "rho_fluid", "m_tip", "piezo_x0", "piezo_length",
                     "piezo_width", "piezo_thickness", "piezo_E", "piezo_rho", "piezo_e31"}
        if model != "PDController":  # the default law's quasi-static model also needs the static plant
            structure |= {"r_hub", "piezo_eps33", "end_velocity"}
        assert set(fixed) == structure
        assert {"piezo_stiffness", "v_max", "U", "damping_beta"}.isdisjoint(fixed)
    if model == "RotatingPipe":
        assert {"U", "omega", "t_spinup", "v_max", "damping_beta"}.isdisjoint(fixed) and "L" in fixed


def _section(fmu: Path, tag: str) -> bytes:
    import zipfile
    from xml.etree import ElementTree as ET

    with zipfile.ZipFile(fmu) as z:
        el = ET.fromstring(z.read("modelDescription.xml")).find(tag)
    return b"" if el is None else ET.tostring(el)


def _drive(fmu: Path, steps: int = 400, **parameters) -> np.ndarray:
    """A controller under moving, deflected plant coordinates (sinusoids), v_a read before every step."""
    inst = Instance(fmu, "drive").initialize(**parameters)
    out = []
    for k in range(steps):
        x = {f"q2[{j}]": 2e-2 * math.sin(0.05 * k + j) for j in (1, 2, 3)}
        x.update({f"q2_dot[{j}]": 1e-1 * math.cos(0.03 * k * j) for j in (1, 2, 3)})
        x.update({f"q1[{j}]": 1e-5 * math.cos(0.07 * k * j) for j in (1, 2, 3)})
        x.update({f"q1_dot[{j}]": 1e-4 * math.sin(0.02 * k * j) for j in (1, 2, 3)})
        inst.set_values(x)
        out.append([inst.get("v_a[1]"), inst.get("v_a[2]")])
        inst.step(H)
    inst.close()
    return np.array(out)


@pytest.mark.parametrize("model", CONTROLLERS)
def test_controller_voltages_equal_the_python_law(native, python_fmus, model):
    cases = ({}, {"v_max": 1e4}, {"v_max": 1e4, "piezo_stiffness": False}) if model != "PassiveController" else ({},)
    for parameters in cases:  # saturated, unsaturated, and the other compiled K_pea (patch basis of the bare patch)
        py, nat = _drive(python_fmus[model], **parameters), _drive(native[model], **parameters)
        scale = max(1.0, np.max(np.abs(py)))
        assert np.max(np.abs(py - nat)) <= 1e-12 * scale
        if model != "PassiveController":
            assert np.max(np.abs(py)) > 1.0


def _drive_sensor(fmu: Path, steps: int = 400, **parameters) -> np.ndarray:
    """SensorController under moving sensor voltages and a spinning hub, v_a read before every step."""
    inst = Instance(fmu, "drive").initialize(**parameters)
    out = []
    for k in range(steps):
        t = k * H
        inst.set_values({"v_s[1]": 40.0 * math.sin(30.0 * t), "v_s[2]": -25.0 * math.cos(17.0 * t) + 5.0,
                         "Omega": 0.8 * t, "Omega_dot": 0.8 + 0.1 * math.sin(t)})
        out.append([inst.get("v_a[1]"), inst.get("v_a[2]")])
        inst.step(H)
        if k == 200:
            inst.set_values({"U": 0.8, "v_max": 150.0})  # the tunables: a new nominal model, the state continues
    inst.close()
    return np.array(out)


@pytest.mark.parametrize("parameters", ({}, {"v_max": 1e4, "piezo_stiffness": False}, {"damping_beta": 2e-3}))
def test_sensor_controller_voltages_equal_the_python_observer(native, python_fmus, parameters):
    py = _drive_sensor(python_fmus["SensorController"], **parameters)
    nat = _drive_sensor(native["SensorController"], **parameters)
    scale = max(1.0, np.max(np.abs(py)))
    assert np.max(np.abs(py)) > 1.0
    assert np.max(np.abs(py - nat)) <= 1e-12 * scale


# -- bad calls: the Python FMU's messages, fmi2Error, and the instance stays usable --------------------------
def _bad_calls(inst: Instance, model: str) -> list[tuple[str, int, str]]:
    """A fixed sequence of refused calls; returns (call, status, last error message) of each."""
    f = inst.fmu
    an_input = {"RotatingPipe": "v_a[1]", "SensorController": "v_s[1]"}.get(model, "q2[1]")
    an_output = "tip_lateral" if model == "RotatingPipe" else "v_a[1]"
    tunable = "v_max" if model != "PassiveController" else None
    fixed = {"RotatingPipe": "omega", "AdaptiveRobustController": "K_epsilon", "PDController": None,
             "PassiveController": None, "SensorController": "sigma_f"}[model]
    calls = [
        ("step before init", lambda: f.doStep(0.0, H)),
        ("exit without enter", lambda: f.exitInitializationMode()),
        ("set output", lambda: inst.set_values({an_output: 0.0})),
        ("unknown vr", lambda: f.setReal([99999], [0.0])),
        ("integer of a real", lambda: f.getInteger([inst.vr(an_input)])),
        ("nan input", lambda: inst.set_values({an_input: math.nan})),
        ("setup nan", lambda: f.setupExperiment(startTime=math.inf)),
    ]
    if tunable:
        calls.append(("negative tunable", lambda: inst.set_values({tunable: -1.0})))
    if model == "RotatingPipe":
        calls.append(("voltage beyond v_max", lambda: inst.set_values({"v_a[2]": 1e9})))
        calls.append(("negative flow input", lambda: inst.set_values({"U_in": -0.5})))
        calls.append(("enumeration out of range", lambda: f.setInteger([inst.vr("spinup_profile")], [5])))
    if model == "AdaptiveRobustController":
        calls.append(("zero K_D", lambda: inst.set_values({"K_D[2]": 0.0})))
    out = []

    def attempt(label, call):
        before = len(inst.messages)
        try:
            call()
            status = 0
        except FMICallException as exc:
            status = exc.status
        errors = [m for s, m in inst.messages[before:] if s >= 3]
        out.append((label, status, errors[-1] if errors else ""))

    for label, call in calls:
        attempt(label, call)
    f.reset()  # setupExperiment(inf) failed the instance: back to a fresh start
    f.setupExperiment(startTime=0.0)
    if model == "RotatingPipe":
        inst.set_values({"flow_profile": 2})
    attempt("enter twice", lambda: (f.enterInitializationMode(), f.enterInitializationMode()))
    f.exitInitializationMode()
    attempt("setup after init", lambda: f.setupExperiment(startTime=0.0))
    if fixed:
        attempt("fixed while stepping", lambda: inst.set_values({fixed: 1.5}))
    if model == "RotatingPipe":  # refused, not failed: the FMU steps on afterwards
        attempt("flow would reverse", lambda: (f.setReal([inst.vr("U_dot_in")], [-1e4]), f.doStep(0.0, H)))
        f.setReal([inst.vr("U_dot_in")], [0.0])
    attempt("zero step", lambda: f.doStep(0.0, 0.0))
    attempt("past stopTime", lambda: (f.reset(), f.setupExperiment(startTime=0.0, stopTime=0.5 * H),
                                      f.enterInitializationMode(), f.exitInitializationMode(), f.doStep(0.0, H)))
    attempt("stopTime before start", lambda: (f.reset(), f.setupExperiment(startTime=1.0, stopTime=0.5)))
    if model in ("AdaptiveRobustController", "SensorController"):  # the default law's gains, on a fresh instance
        f.reset()
        attempt("zero Lambda_dev", lambda: inst.set_values({"Lambda_dev[4]": 0.0}))
        attempt("zero sigma_s" if model == "SensorController" else "negative k_I",
                lambda: inst.set_values({"sigma_s": 0.0} if model == "SensorController" else {"k_I": -1.0}))
        attempt("mu0 above mu_max", lambda: (f.setupExperiment(startTime=0.0), f.enterInitializationMode(),
                                             inst.set_values({"mu0[1]": 0.05}), f.exitInitializationMode()))
    f.reset()
    f.setupExperiment(startTime=0.0)
    if model == "RotatingPipe":
        inst.set_values({"flow_profile": 2})
    f.enterInitializationMode()
    f.exitInitializationMode()
    attempt("nan step", lambda: f.doStep(0.0, math.nan))
    attempt("wrong time", lambda: f.doStep(0.5, H))
    f.doStep(0.0, H)  # still usable
    attempt("terminated set", lambda: (f.terminate(), inst.set_values({an_input: 0.0})))
    attempt("step after terminate", lambda: f.doStep(H, H))
    f.reset()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, H)
    assert all(math.isfinite(x) for x in f.getReal([inst.vr(an_output)]))
    return out


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_bad_calls_give_the_python_fmus_messages(native, python_fmus, model):
    results = {}
    for kind, fmus in (("python", python_fmus), ("native", native)):
        inst = Instance(fmus[model], kind)
        results[kind] = _bad_calls(inst, model)
        inst.close()
    for (label, status_py, msg_py), (_, status_nat, msg_nat) in zip(results["python"], results["native"]):
        assert status_nat == 3, (label, msg_nat)
        assert status_py == 3, (label, msg_py)
        assert msg_nat == msg_py, label
        assert msg_nat


def _driven(fmu: Path) -> np.ndarray:
    """The plant driven from outside (hub and flow inputs, a tip force, jumps), a tunable change mid-run."""
    inst = Instance(fmu, "driven")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set_values({"spinup_profile": 4, "flow_profile": 2, "Omega_in": 0.1, "U_in": 0.3, "F_tip": 0.2})
    names = ["tip_lateral", "tip_axial", "q2[1]", "q1_dot[2]", "Omega", "Omega_dot", "theta", "hub_torque"]
    out = [inst.reals(names)]
    inst.fmu.exitInitializationMode()
    out.append(inst.reals(names))
    for k in range(600):
        t = k * H
        inst.set_values({"v_a[1]": 50.0 * math.sin(k * 1e-2), "Omega_in": 0.1 + 0.5 * t,
                         "Omega_dot_in": 0.5 if k % 200 else 0.7, "U_in": 0.3 + 0.2 * math.sin(t),
                         "U_dot_in": 0.2 * math.cos(t), "F_tip": 0.2 if k < 300 else -0.1})
        inst.step(H)
        out.append(inst.reals(names))
        if k == 400:
            inst.set_values({"damping_beta": 1e-3})
            out.append(inst.reals(names))
    assert not inst.errors()
    inst.close()
    return np.array(out)


def test_plant_driven_inputs_and_hub_torque_equal_the_python_plant(native, python_fmus):
    py, nat = _driven(python_fmus["RotatingPipe"]), _driven(native["RotatingPipe"])
    peak = np.max(np.abs(py), axis=0)
    assert np.all(peak[[0, 2, 7]] > 0)
    assert np.all(np.abs(py - nat) <= 1e-12 * np.maximum(peak, 1e-300))


@pytest.mark.parametrize("model", ("AdaptiveRobustController", "RotatingPipe"))
def test_build_time_parameter_other_value_is_refused_by_name(native, model):
    inst = Instance(native[model], "fixed")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set_values({"L": 1.0})  # the built value is accepted (a tool setting the seed's parameter list)
    expect_error(inst, lambda: inst.set_values({"L": 1.5}), "parameter 'L' = 1.5 m is not accepted; accepted: 1.0 m only",
                 "pipe-cosim build --native --set L=VALUE")
    inst.fmu.exitInitializationMode()
    inst.step(H)
    assert inst.get("L") == 1.0
    inst.close()


def test_state_bytes_of_another_fmu_are_refused(native):
    a = Instance(native["PDController"], "a").initialize()
    b = Instance(native["AdaptiveRobustController"], "b").initialize()
    state = a.fmu.getFMUstate()
    data = a.fmu.serializeFMUstate(state)
    expect_error(b, lambda: b.fmu.deSerializeFMUstate(data), "are not a state serialized by this FMU")
    expect_error(a, lambda: a.fmu.deSerializeFMUstate(data[:-1]), f"the {len(data) - 1} bytes are not a state",
                 f"the {len(data)} bytes")
    restored = a.fmu.deSerializeFMUstate(data)
    a.fmu.setFMUstate(restored)
    a.step(H)
    for inst in (a, b):
        inst.close()


def test_null_instance_is_an_error_not_a_crash(native, tmp_path):
    import ctypes

    unzip = Path(extract(str(native["PDController"]), unzipdir=str(tmp_path / "fmu")))
    lib = ctypes.CDLL(str(unzip / "binaries" / "linux64" / "PDController.so"))
    for name in ("fmi2DoStep", "fmi2EnterInitializationMode", "fmi2Terminate", "fmi2Reset"):
        getattr(lib, name).restype = ctypes.c_int
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    assert lib.fmi2DoStep(None, 0.0, 1e-3, 1) == 3
    for name in ("fmi2EnterInitializationMode", "fmi2Terminate", "fmi2Reset"):
        getattr(lib, name).argtypes = [ctypes.c_void_p]
        assert getattr(lib, name)(None) == 3
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    lib.fmi2FreeInstance(None)
    lib.fmi2Instantiate.restype = ctypes.c_void_p
    assert lib.fmi2Instantiate(b"x", 1, b"wrong-guid", b"", None, 0, 0) is None  # no callbacks: NULL, no crash


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_pipe_cosim_check_passes(native, model):
    results = run_checks(native[model])
    failed = [(r.id, r.detail) for r in results if r.status == "fail"]
    assert not failed


def test_bad_pointers_and_categories_are_errors_not_crashes(native, tmp_path):
    """NULL arrays with nvr > 0, NULL state pointers, unknown log categories: fmi2Error with a message."""
    import ctypes

    inst = Instance(native["RotatingPipe"], "pointers").initialize()
    c = inst.fmu.component
    lib = inst.fmu.dll  # the raw functions (FMPy's wrappers raise on fmi2Error)

    class Raw:
        def __getattr__(self, name):
            fn = getattr(lib, name)
            fn.restype = ctypes.c_int
            return lambda *args: fn(*[ctypes.c_void_p(a) if a is c else a for a in args])
    f = Raw()
    null = ctypes.POINTER(ctypes.c_uint)()
    before = len(inst.messages)
    assert f.fmi2GetReal(c, null, 3, (ctypes.c_double * 3)()) == 3
    assert f.fmi2SetReal(c, null, 2, None) == 3
    assert f.fmi2GetFMUstate(c, None) == 3
    assert f.fmi2SetFMUstate(c, None) == 3
    assert f.fmi2SerializedFMUstateSize(c, None, None) == 3
    assert f.fmi2DeSerializeFMUstate(c, None, 10, None) == 3
    categories = (ctypes.c_char_p * 1)(b"logNoSuchThing")
    assert f.fmi2SetDebugLogging(c, 1, 1, categories) == 3
    errors = [m for s, m in inst.messages[before:] if s == 3]
    assert len(errors) == 7 and "category 'logNoSuchThing' is not accepted" in errors[-1]
    assert f.fmi2FreeFMUstate(c, None) == 0  # nothing to free
    inst.step(H)  # still usable
    assert math.isfinite(inst.get("tip_lateral"))
    inst.close()


def test_set_builds_a_variant_equal_to_the_python_fmu_with_that_value(python_fmus, tmp_path):
    from harness.packaging.native_fmu import build_native_fmu

    variant = build_native_fmu("PDController", tmp_path, settings={"piezo_length": 0.3, "v_max": 150.0})
    md = {v.name: v for v in read_model_description(str(variant)).modelVariables}
    assert float(md["piezo_length"].start) == 0.3 and float(md["v_max"].start) == 150.0
    py = _drive(python_fmus["PDController"], piezo_length=0.3, v_max=150.0)
    nat = _drive(variant)
    assert np.max(np.abs(py - nat)) <= 1e-12 * np.max(np.abs(py))
    assert np.max(np.abs(nat)) == 150.0  # saturated at the variant's default v_max


def test_cli_messages_without_a_compiler_and_for_set_without_native(tmp_path, capsys):
    import os

    from harness.cli import main as cli_main

    assert cli_main(["build", "--set", "L=1.2", "--out", str(tmp_path)]) == 2
    assert "--set applies to the native FMUs" in capsys.readouterr().err
    old = os.environ.get("CC")
    os.environ["CC"] = str(tmp_path / "no-such-cc")
    try:
        assert cli_main(["build", "--native", "--out", str(tmp_path)]) == 2
    finally:
        if old is None:
            del os.environ["CC"]
        else:
            os.environ["CC"] = old
    err = capsys.readouterr().err
    assert "no C compiler found" in err and "the Python FMUs in dist/ do not need it" in err
    assert not (tmp_path / "native").exists()


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_random_call_sequences_never_crash(native, model):
    """3000 random FMI calls (bad values, wrong states, corrupted and truncated state bytes) in a child process."""
    import sys

    script = Path(__file__).with_name("native_fuzz.py")
    proc = subprocess.run([sys.executable, str(script), str(native[model]), "7", "3000"], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "no other status, no crash" in proc.stdout
