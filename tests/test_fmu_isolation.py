"""Module isolation (pythonfmu issue NTNU-IHB/PythonFMU#228): in one FMPy process, our FMUs built from two
different versions of the project code plus a foreign pythonfmu FMU that bundles its own module named
``fmu_plant`` (and its own ``pythonfmu``) each run their own code.

The scenario runs in a fresh Python process that never imports the project, so that nothing but the FMUs
themselves decides which ``fmu_plant`` is imported; the numbers are checked here against the pure code.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import zipfile
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmu_support import PLANT_COMPARED, PurePlant, built_fmus

from fmu_plant import PlantParameters
from harness.packaging.build import build_fmus

MARKER_A = 'CODE_MARKER = f"pipe-cosim {VERSION}"'
MARKER_B = 'CODE_MARKER = "pipe-cosim isolation copy B"'

FOREIGN_SLAVE = '''
from pythonfmu import Fmi2Slave, Real, Fmi2Causality


class ForeignSlave(Fmi2Slave):
    """A third-party pythonfmu FMU whose own code is a module named like ours."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.register_variable(Real("marker", causality=Fmi2Causality.output, getter=self.marker))

    def marker(self):
        import fmu_plant  # its own fmu_plant, bundled next to this file
        return fmu_plant.MARKER

    def do_step(self, current_time, step_size):
        return True
'''

SCENARIO = '''
import json, os, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

def load(path, name):
    md = read_model_description(path)
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    f.instantiate(loggingOn=True)
    f.setupExperiment(startTime=0.0); f.enterInitializationMode(); f.exitInitializationMode()
    return f, {v.name: v.valueReference for v in md.modelVariables}

paths = json.loads(sys.argv[1])
compared = json.loads(sys.argv[2])
out = {}
plant_a, vr = load(paths["plant_a"], "plant_a")            # ours first ...
foreign, fvr = load(paths["foreign"], "foreign")           # ... then the foreign FMU ...
out["foreign_marker_first"] = foreign.getReal([fvr["marker"]])[0]
plant_b, _ = load(paths["plant_b"], "plant_b")             # ... then our other version
ctrl_a, cvr = load(paths["ctrl_a"], "ctrl_a")
ctrl_b, _ = load(paths["ctrl_b"], "ctrl_b")
shared, _ = load(paths["plant_shared"], "plant_shared")  # negative control: B's code under A's names
out["plant_shared_code"] = shared.getString([vr["fmu_code"]])[0].decode()
for key, (f, v) in {"plant_a": (plant_a, vr), "plant_b": (plant_b, vr), "ctrl_a": (ctrl_a, cvr),
                    "ctrl_b": (ctrl_b, cvr)}.items():
    out[key + "_code"] = f.getString([v["fmu_code"]])[0].decode()
rows = {"plant_a": [], "plant_b": []}
for k in range(50):
    volts = [100.0 * np.sin(0.1 * k), -50.0]
    for key, f in (("plant_a", plant_a), ("plant_b", plant_b)):
        f.setReal([vr["v_a[1]"], vr["v_a[2]"]], volts)
        f.doStep(k * 2e-3, 2e-3)
        rows[key].append(f.getReal([vr[n] for n in compared]))
    foreign.doStep(k * 2e-3, 2e-3)
    for f in (ctrl_a, ctrl_b):
        f.doStep(k * 2e-3, 2e-3)
out.update(rows)
out["foreign_marker_last"] = foreign.getReal([fvr["marker"]])[0]
out["fmu_plant_module"] = sys.modules["fmu_plant"].__file__
out["pythonfmu_module"] = sys.modules["pythonfmu"].__file__
out["our_modules"] = sorted({m.split(".")[0] for m in sys.modules if m.startswith("pipecosim_")})
print(json.dumps(out), flush=True)
# The foreign (plain pythonfmu 0.7.0) FMU can corrupt the heap in its exit-time destructors; the results
# are printed, so leave without running them.
os._exit(0)
'''


@pytest.fixture(scope="module")
def fmu_versions(tmp_path_factory):
    main = built_fmus(tmp_path_factory)
    root = Path(__file__).resolve().parent.parent
    src_b = tmp_path_factory.mktemp("source_b")
    for pkg in ("fmu_common", "fmu_plant", "fmu_controller"):
        shutil.copytree(root / pkg, src_b / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    init = src_b / "fmu_common" / "__init__.py"
    text = init.read_text()
    assert MARKER_A in text
    init.write_text(text.replace(MARKER_A, MARKER_B))
    out_b = tmp_path_factory.mktemp("fmus_b")
    b = {p.stem: p for p in build_fmus(out_b, 3, ["RotatingPipe", "AdaptiveRobustController"], source_root=src_b)}

    from pythonfmu import FmuBuilder

    src_f = tmp_path_factory.mktemp("foreign_src")
    (src_f / "foreign_slave.py").write_text(FOREIGN_SLAVE)
    (src_f / "fmu_plant").mkdir()
    (src_f / "fmu_plant" / "__init__.py").write_text('"""Not pipe-cosim: a foreign module of the same name."""\n'
                                                   "MARKER = 42.0\n")
    saved_path = list(sys.path)  # pythonfmu's builder puts the script's folder (a foreign fmu_plant) on sys.path
    try:
        foreign = FmuBuilder.build_FMU(src_f / "foreign_slave.py", dest=tmp_path_factory.mktemp("foreign"),
                                       project_files=[src_f / "fmu_plant"])
    finally:
        sys.path[:] = saved_path
    shared = tmp_path_factory.mktemp("shared") / "RotatingPipe.fmu"
    rename_bundle(b["RotatingPipe"], main["RotatingPipe"], shared)
    return {"plant_a": main["RotatingPipe"], "ctrl_a": main["AdaptiveRobustController"],
            "plant_b": b["RotatingPipe"], "ctrl_b": b["AdaptiveRobustController"], "foreign": Path(foreign),
            "plant_shared": shared}


def entry_name(fmu: Path) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("resources/slavemodule.txt").decode().strip()


def rename_bundle(source: Path, like: Path, target: Path) -> None:
    """Copy of the FMU ``source`` whose module names are those of ``like``: what pythonfmu does by default
    (same module names in two FMUs), to show that the check below would see shared code."""
    old, new = entry_name(source).split("_")[-1], entry_name(like).split("_")[-1]
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.startswith("resources/") and not item.filename.endswith(".so"):
                data = data.replace(old.encode(), new.encode())
            zout.writestr(item.filename.replace(old, new), data)


def test_each_fmu_uses_its_own_bundled_code(fmu_versions):
    paths = {k: str(v) for k, v in fmu_versions.items()}
    proc = subprocess.run([sys.executable, "-c", textwrap.dedent(SCENARIO), json.dumps(paths),
                           json.dumps(PLANT_COMPARED)], capture_output=True, text=True, timeout=180,
                          cwd=str(fmu_versions["foreign"].parent))
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])

    def code_package(fmu):
        return next(v.start for v in read_model_description(str(fmu)).modelVariables if v.name == "fmu_code")

    # each of our FMUs reports the code marker of the source it was built from and its own package
    assert out["plant_a_code"] == code_package(fmu_versions["plant_a"])
    assert f"pipe-cosim {version('pipe-cosim')} [" in out["plant_a_code"]
    assert out["plant_b_code"] == code_package(fmu_versions["plant_b"])
    assert out["plant_b_code"].startswith("pipe-cosim isolation copy B [")
    assert out["ctrl_b_code"].startswith("pipe-cosim isolation copy B [")
    assert len({out[k] for k in ("plant_a_code", "plant_b_code", "ctrl_a_code", "ctrl_b_code")}) == 4
    assert len(out["our_modules"]) == 4  # four bundles, four unique packages
    # negative control: B's code under A's module names silently runs A's code (PythonFMU#228)
    assert out["plant_shared_code"] == out["plant_a_code"]
    # the foreign FMU got its own fmu_plant and pythonfmu, before and after ours were loaded
    assert out["foreign_marker_first"] == 42.0 and out["foreign_marker_last"] == 42.0
    assert "/resources/fmu_plant/" in out["fmu_plant_module"] and "pipecosim_" not in out["fmu_plant_module"]
    assert "pipecosim_" not in out["pythonfmu_module"]
    # and both versions of our plant computed exactly what the pure code computes
    pure = PurePlant(PlantParameters())
    for k, (a, b) in enumerate(zip(out["plant_a"], out["plant_b"])):
        pure.step(2e-3, [100.0 * np.sin(0.1 * k), -50.0])
        assert np.array_equal(a, pure.outputs()) and np.array_equal(b, pure.outputs())
