"""`pipe-cosim build`: FMI quality of the four FMUs (validate_fmu, the FMI 2.0 schema, units, structure) and
what each FMU carries (bundled code under a unique name, requirements, documentation, binaries)."""
from __future__ import annotations

import importlib.metadata
import re
import zipfile
from html.parser import HTMLParser
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from fmu_support import MODELS, N_MODES, Instance, built_fmus
from lxml import etree

from fmu_controller.laws import default_gains
from fmu_plant.parameters import PARAMETER_SPECS, PlantParameters
from harness.cli import main as cli_main
from harness.packaging.build import rewrite_imports


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def model_xml(fmu: Path) -> etree._Element:
    with zipfile.ZipFile(fmu) as z:
        return etree.fromstring(z.read("modelDescription.xml"))


@pytest.mark.parametrize("model", MODELS)
def test_validate_fmu_reports_nothing(fmus, model):
    assert validate_fmu(str(fmus[model])) == []


@pytest.mark.parametrize("model", MODELS)
def test_model_description_is_valid_against_the_fmi2_schema(fmus, model):
    xsd = Path(fmpy.__file__).parent / "schema" / "fmi2" / "fmi2ModelDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    root = model_xml(fmus[model])
    assert schema.validate(root), schema.error_log


@pytest.mark.parametrize("model", MODELS)
def test_units_descriptions_initials_and_structure(fmus, model):
    md = read_model_description(str(fmus[model]))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, f"{v.name} has no declared unit"
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert outputs and all(v.initial == "calculated" and v.start is None for v in outputs)
    assert [u.variable.name for u in md.outputs] == [v.name for v in outputs]
    assert [u.variable.name for u in md.initialUnknowns] == [v.name for v in outputs]
    assert all(v.start is not None for v in md.modelVariables if v.causality in ("input", "parameter"))
    de = md.defaultExperiment
    assert (de.startTime, de.stopTime, de.stepSize) == ("0.0", "20.0", "0.001")
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.canHandleVariableCommunicationStepSize
    assert md.description  # the model's own description
    assert next(v for v in md.modelVariables if v.name == "fmu_code").variability == "constant"


def test_plant_ports_parameters_and_defaults(fmus):
    md = read_model_description(str(fmus["RotatingPipe"]))
    var = {v.name: v for v in md.modelVariables}
    n = N_MODES
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    assert inputs == ["v_a[1]", "v_a[2]", "Omega_in", "Omega_dot_in", "U_in", "U_dot_in", "F_tip"]
    expected_outputs = (["v_s[1]", "v_s[2]"] + [f"{c}[{k}]" for c in ("q1", "q2") for k in range(1, n + 1)]
                        + [f"{c}[{k}]" for c in ("q1_dot", "q2_dot") for k in range(1, n + 1)]
                        + ["tip_lateral", "tip_axial", "Omega", "Omega_dot", "theta", "hub_torque"])
    assert [v.name for v in md.modelVariables if v.causality == "output"] == expected_outputs
    assert all(u.dependencies == [] for u in md.outputs)  # no direct feedthrough
    defaults = PlantParameters()
    for spec in PARAMETER_SPECS:
        v = var[spec.name]
        assert v.causality == "parameter" and v.initial == "exact"
        if spec.kind == "real":
            assert float(v.start) == getattr(defaults, spec.name) and (v.unit or "") == spec.unit
        elif spec.kind == "choice":
            assert v.type == "Enumeration" and [i.name for i in v.declaredType.items] == list(spec.choices)
            assert v.declaredType.items[int(v.start) - 1].name == getattr(defaults, spec.name)
        else:
            assert v.type == "Boolean"
    assert {v.name for v in md.modelVariables if v.variability == "tunable"} == {
        "U", "v_max", "damping_beta", "max_internal_step"}
    assert var["max_internal_step"].start == "0.001" and var["max_internal_step"].unit == "s"
    assert var["n_modes"].start == str(n) and var["n_modes"].variability == "constant"
    assert f"n = {n}" in var["n_modes"].description


def test_controller_ports_and_gains(fmus):
    n = N_MODES
    inputs = [f"{c}[{k}]" for c in ("q1", "q2") for k in range(1, n + 1)] + \
             [f"{c}[{k}]" for c in ("q1_dot", "q2_dot") for k in range(1, n + 1)]
    g = default_gains(n)["adaptive_robust"]
    for model in ("AdaptiveRobustController", "PDController", "PassiveController"):
        md = read_model_description(str(fmus[model]))
        var = {v.name: v for v in md.modelVariables}
        ins = inputs + (["Omega", "Omega_dot"] if model == "AdaptiveRobustController" else [])  # the default law's hub
        assert [v.name for v in md.modelVariables if v.causality == "input"] == ins
        assert [v.name for v in md.modelVariables if v.causality == "output"] == ["v_a[1]", "v_a[2]"]
        deps = [[d.name for d in u.dependencies] for u in md.outputs]
        assert deps == ([[] , []] if model == "PassiveController" else [ins, ins])
        if model == "AdaptiveRobustController":
            assert [float(var[f"K_D[{k}]"].start) for k in range(1, 2 * n + 1)] == list(g["K_D"])
            assert var["K_D[1]"].unit == "N.s/m" and var["Lambda[1]"].unit == "1/s"
            assert [var[f"gamma[{k}]"].unit for k in (1, 2, 3)] == ["N/m", "N/m2", "N/m3"]
            assert var["epsilon0"].unit == "W" and var["mu0[3]"].variability == "fixed"
            assert var["piezo_x0"].start == "0.4" and var["v_max"].variability == "tunable"
            assert var["law"].start == "1" and var["slew"].unit == "V/s" and var["K_D_dev[4]"].unit == "N.s/m"
        if model == "PDController":
            assert var["kp[1]"].unit == "N/m" and var["kd[1]"].unit == "N.s/m"


@pytest.mark.parametrize("model", MODELS)
def test_fmu_carries_its_code_requirements_documentation_and_binaries(fmus, model):
    with zipfile.ZipFile(fmus[model]) as z:
        names = z.namelist()
        entry = z.read("resources/slavemodule.txt").decode().strip()
        requirements = z.read("resources/requirements.txt").decode()
        doc = z.read("documentation/index.html").decode()
        xml = z.read("modelDescription.xml").decode()
    assert entry.startswith(model + "_")
    package = "pipecosim_" + entry.split("_")[-1]
    assert f"resources/{entry}.py" in names and f"resources/{package}/fmu_plant/model.py" in names
    assert f"resources/{package}/pythonfmu/fmi2slave.py" in names
    assert (f"resources/{package}/fmu_controller/laws.py" in names) == (model != "RotatingPipe")
    tops = {n.split("/")[1] for n in names if n.startswith("resources/") and n.count("/") >= 2}
    assert tops == {package}, "every bundled module lives under the unique package"
    assert "numpy" in requirements and "scipy" in requirements
    assert f"binaries/linux64/{model}.so" in names and "binaries/linux64/libpythonfmu-export.so" in names
    assert f"binaries/win64/{model}.dll" in names
    md = read_model_description(str(fmus[model]))
    for v in md.modelVariables:
        assert f"<code>{v.name}</code>" in doc
    assert "Khajehpour" in doc and "Latin American Journal of Solids and Structures" in doc
    assert "numpy" in doc and f"n = {N_MODES}" in doc and md.guid in doc and package in xml


class _Tables(HTMLParser):
    """Every table row of an HTML page as its cells' text, and the page's whole text."""

    def __init__(self):
        super().__init__()
        self.rows, self.text, self._row, self._cell = [], [], None, None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None

    def handle_data(self, data):
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)


ROOT = Path(__file__).resolve().parent.parent
SEED_CITATION = ('S. Khajehpour and V. Azadi, "Vibration suppression of a rotating flexible cantilever pipe conveying '
                 'fluid using piezoelectric layers", Latin American Journal of Solids and Structures 12 (2015) '
                 '1042-1060')


@pytest.mark.parametrize("model", MODELS)
def test_documentation_page_and_metadata_are_complete(fmus, model):
    """documentation/index.html: every variable with causality, variability, type, unit, start and description as in
    the model description; requirements; the seed's citation; the metadata (author, version, license, copyright)."""
    with zipfile.ZipFile(fmus[model]) as z:
        page = z.read("documentation/index.html").decode()
        requirements = [r for r in z.read("resources/requirements.txt").decode().splitlines()
                        if r and not r.startswith("#")]
    parsed = _Tables()
    parsed.feed(page)
    text = " ".join("".join(parsed.text).split())
    rows = {r[0]: r for r in parsed.rows if len(r) == 7 and r[0] != "name"}
    md = read_model_description(str(fmus[model]))
    assert set(rows) == {v.name for v in md.modelVariables}
    for v in md.modelVariables:
        name, causality, variability, typ, unit, start, description = rows[v.name]
        assert (causality, variability, typ) == (v.causality, v.variability, v.type), v.name
        assert unit == (v.unit or ""), v.name
        assert description == " ".join(v.description.split()), v.name
        if v.start is None:
            assert start == "", v.name
        elif v.type == "Real":
            assert float(start) == float(v.start), v.name
        elif v.type == "Integer":
            assert int(start) == int(v.start), v.name
        elif v.type == "Boolean":
            assert start == v.start, v.name  # "true" / "false"
        elif v.type == "Enumeration":
            k = int(v.start)
            assert start == f"{v.declaredType.items[k - 1].name} ({k})", v.name
        else:
            assert start == repr(v.start), v.name
    assert all(v.unit for v in md.modelVariables if v.type == "Real" and v.causality == "parameter")
    for r in requirements:
        assert r in text, r
    assert "Python >=3.10" in text and SEED_CITATION in text
    # metadata: the package's version, the LICENSE file's license and copyright line
    version = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    license_lines = (ROOT / "LICENSE").read_text().splitlines()
    copyright_line = next(line for line in license_lines if line.startswith("Copyright"))
    assert license_lines[0] == "MIT License"
    root = model_xml(fmus[model])
    assert root.get("author") == "pipe-cosim developers"
    assert root.get("version") == version == importlib.metadata.version("pipe-cosim")
    assert root.get("license") == "MIT" and root.get("copyright") == copyright_line
    assert root.get("generationTool").startswith(f"pipe-cosim {version} build (PythonFMU ")
    assert len(root.get("description")) > 40 and " ".join(root.get("description").split()) in text
    assert (f"Author: pipe-cosim developers. Version {version}. License: MIT. {copyright_line}." in text)


def test_build_command_with_other_mode_count(tmp_path):
    assert cli_main(["build", "--modes", "2", "--out", str(tmp_path), "--model", "RotatingPipe"]) == 0
    fmu = tmp_path / "RotatingPipe.fmu"
    md = read_model_description(str(fmu))
    names = {v.name for v in md.modelVariables}
    assert "q2[2]" in names and "q2[3]" not in names
    assert next(v for v in md.modelVariables if v.name == "n_modes").start == "2"
    inst = Instance(fmu, "n2", unzip_dir=fmpy.extract(str(fmu), unzipdir=str(tmp_path / "x"))).initialize()
    inst.step(1e-2)
    assert inst.get("Omega") > 0 and np.isfinite(inst.get("tip_lateral"))
    inst.close()


def test_rewrite_imports_prefixes_only_the_bundled_packages():
    source = (
        "from __future__ import annotations\n"
        "import numpy as np\n"
        "from fmu_plant.model import PipeModel\n"
        "import fmu_plant.parameters as P\n"
        "import os, fmu_controller.laws\n"
        "from . import errors\n"
        "def f():\n"
        "    from fmu_plant.model import PipeModel  # inside a function\n"
        "    from pythonfmu import Fmi2Slave\n"
        "    return PipeModel\n")
    out = rewrite_imports(source, "pipecosim_abc")
    assert "from pipecosim_abc.fmu_plant.model import PipeModel\n" in out
    assert "import pipecosim_abc.fmu_plant.parameters as P\n" in out
    assert "import os; import pipecosim_abc.fmu_controller.laws; from pipecosim_abc import fmu_controller\n" in out
    assert "    from pipecosim_abc.fmu_plant.model import PipeModel  # inside a function\n" in out
    assert "    from pipecosim_abc.pythonfmu import Fmi2Slave\n" in out
    assert "import numpy as np\n" in out and "from . import errors\n" in out
    compile(out, "x", "exec")

