"""Our FMUs in a C importer with no Python in its process (issue: pythonfmu's Linux binary leaves the Python C
API undefined, NTNU-IHB/PythonFMU#202). tests/native/fmi2_host.c opens the FMU binary with
dlopen(RTLD_LAZY | RTLD_LOCAL) in a clean environment (no PYTHONPATH, PYTHONHOME, LD_PRELOAD, virtualenv), runs
instantiate, setup, initialization, 300 doStep calls with getReal, terminate and free; each FMU's output
trajectory must equal FMPy's run of the same sequence in this (Python) process bit for bit."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import fmpy
import pytest
from fmpy import extract, read_model_description
from fmu_support import Instance, built_fmus

HOST_SOURCE = Path(__file__).parent / "native" / "fmi2_host.c"
STEPS, H = 300, 1e-3
# per FMU: the output compared, and inputs held constant (the controllers get a deflected, moving pipe)
CASES = {
    "RotatingPipe": ("tip_lateral", {"v_a[1]": 40.0, "v_a[2]": -25.0}),
    "AdaptiveRobustController": ("v_a[1]", {"q2[1]": 2e-3, "q2[2]": -1e-4, "q2_dot[1]": 1e-2}),
    "PDController": ("v_a[2]", {"q2[1]": 2e-3, "q2_dot[1]": 1e-2}),
    "PassiveController": ("v_a[1]", {"q2[1]": 2e-3}),
}


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    assert cc, "a C compiler (cc or gcc) is needed to build the test importer"
    exe = tmp_path_factory.mktemp("host") / "fmi2_host"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-std=c99", "-O1", f"-I{include}", str(HOST_SOURCE), "-o", str(exe), "-ldl"], check=True)
    return exe


def clean_env(**extra) -> dict:
    """What a C tool started from a desktop or a plain shell has: no Python-related variables at all, and the
    system's PATH, whose python3 (if any) need not be the Python the FMU was built with (on this project's
    machines /usr/bin/python3 is Debian's 3.11, the FMUs are built with another 3.11: the interpreter must not
    take its standard library from the python3 on PATH)."""
    keep = {k: os.environ[k] for k in ("HOME", "LANG", "TMPDIR") if k in os.environ}
    return {"PATH": "/usr/local/bin:/usr/bin:/bin", **keep, **extra}


def run_host(host: Path, fmu: Path, unzip: Path, out: str, inputs: dict, env: dict, steps: int = STEPS):
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    args = [str(host), str(binary), md.guid, (unzip / "resources").as_uri(), str(steps), repr(H), str(vr[out])]
    args += [f"{vr[name]}={value!r}" for name, value in inputs.items()]
    return subprocess.run(args, capture_output=True, text=True, timeout=300, env=env)


def fmpy_reference(fmu: Path, out: str, inputs: dict) -> list[float]:
    inst = Instance(fmu, "reference")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set_values(inputs)
    inst.fmu.exitInitializationMode()
    values = []
    for k in range(STEPS):
        inst.set_values(inputs)
        inst.fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        values.append(inst.get(out))
    inst.close()
    return values


@pytest.mark.parametrize("model", list(CASES))
def test_fmu_runs_in_a_c_importer_without_python(fmus, host, tmp_path, model):
    fmu = fmus[model]
    out, inputs = CASES[model]
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    proc = run_host(host, fmu, unzip, out, inputs, clean_env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "python in process before load: no"
    assert lines[-1] == "python in process after run: yes"  # the FMU brought it, with global visibility
    assert not [line for line in lines if line.startswith("status ")], proc.stdout
    values = [float(line.split()[2]) for line in lines if line.startswith("out ")]
    assert len(values) == STEPS
    assert values == fmpy_reference(fmu, out, inputs)
    if model == "RotatingPipe":
        assert values[-1] != 0.0
    # a zero communication step is rejected with fmi2Error (3) and a message, not a crash
    assert "zero step status 3" in lines
    assert any(line.startswith("log 3: ") and "communicationStepSize = 0.0 s is not accepted" in line
               for line in lines), proc.stdout


def test_bad_input_in_a_c_importer_is_fmi2_error(fmus, host, tmp_path):
    fmu = fmus["RotatingPipe"]
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    proc = run_host(host, fmu, unzip, "tip_lateral", {"v_a[1]": 1e9}, clean_env(), steps=2)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "status fmi2SetReal 3" in proc.stdout.splitlines()
    assert "'v_a[1]' = 1000000000.0 V is not accepted" in proc.stdout


@pytest.mark.parametrize("variable, value, fragments", [
    ("PIPECOSIM_LIBPYTHON", "/nonexistent/libpython3.11.so.1.0",
     ["no Python runtime for this FMU", "/nonexistent/libpython3.11.so.1.0", "PIPECOSIM_LIBPYTHON"]),
    ("PIPECOSIM_LIBPYTHON", "libc.so.6", ["no Python runtime for this FMU", "libc.so.6: not a Python runtime"]),
    ("PIPECOSIM_PYTHONPATH", "{site}", ["cannot import numpy and scipy", "{site}", "PIPECOSIM_PYTHONPATH"]),
])
def test_no_matching_python_is_a_logged_error_not_a_crash(fmus, host, tmp_path, variable, value, fragments):
    # a site directory whose .pth hides numpy: the embedded interpreter then cannot import it, as in a Python
    # installation without numpy (this machine's base Python has numpy, so a missing directory is not enough)
    site = tmp_path / "site-packages"
    site.mkdir()
    (site / "hide_numpy.pth").write_text("import sys; sys.modules['numpy'] = None\n")
    value, fragments = value.format(site=site), [f.format(site=site) for f in fragments]
    fmu = fmus["RotatingPipe"]
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    proc = run_host(host, fmu, unzip, "tip_lateral", {}, clean_env(**{variable: value}), steps=1)
    assert proc.returncode == 1, proc.stdout + proc.stderr  # the host's "instantiate failed", not a signal
    lines = proc.stdout.splitlines()
    assert lines[-1] == "instantiate failed"
    log = [line for line in lines if line.startswith("log 3: ")]
    assert len(log) == 1, proc.stdout
    for fragment in fragments:
        assert fragment in log[0]


def test_override_with_the_same_python_works(fmus, host, tmp_path):
    """PIPECOSIM_LIBPYTHON / PIPECOSIM_PYTHONPATH pointing at this interpreter's runtime are used as given."""
    from harness.packaging.shim import python_runtime

    rt = python_runtime()
    fmu = fmus["RotatingPipe"]
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    env = clean_env(PIPECOSIM_LIBPYTHON=rt["PIPECOSIM_LIBPYTHON_PATH"], PIPECOSIM_PYTHONPATH=rt["PIPECOSIM_SITE_DIRS"])
    proc = run_host(host, fmu, unzip, "tip_lateral", {"v_a[1]": 40.0}, env, steps=5)
    assert proc.returncode == 0 and "\nstatus " not in proc.stdout, proc.stdout + proc.stderr
    assert len([line for line in proc.stdout.splitlines() if line.startswith("out ")]) == 5
