"""``pipe-cosim build``: package the plant and the controllers as FMI 2.0 co-simulation FMUs.

Each FMU is a pythonfmu FMU assembled here rather than by ``pythonfmu build``, because three things
must differ from what pythonfmu writes:

1. Module isolation (NTNU-IHB/PythonFMU#228). pythonfmu puts an FMU's ``resources`` on ``sys.path`` and
   imports its modules by name, so two FMUs bundling same-named modules silently share the first copy.
   Here all bundled code (``fmu_plant``, ``fmu_controller`` as needed, and pythonfmu's own Python package)
   lives in one package ``pipecosim_<tag>``, ``<tag>`` a hash of the bundled files and the build options,
   and every absolute import of those packages is rewritten to the prefixed name. The entry module
   ``<Model>_<tag>.py`` (named in ``slavemodule.txt``) imports the slave class from there. Different code
   gets different names; identical code may be shared harmlessly.
2. FMI status. pythonfmu's native layer can only return fmi2OK, fmi2Discard or fmi2Fatal for Python
   code. On Linux the FMU's binary is a small C shim (``harness/native/fmi2_status_shim.c``, compiled with
   the system C compiler) in front of pythonfmu's library: it turns an error the Python side logs into
   the call's fmi2Error. Without a C compiler, and on win64 (pythonfmu's DLL as is), errors still come
   with their log message but as fmi2Discard (fmi2DoStep) or not at all (fmi2Set*).
3. The model description is pythonfmu's ``to_xml()`` extended with UnitDefinitions, TypeDefinitions
   (enumerations), units and ranges on variables, ModelStructure Outputs/InitialUnknowns with their
   dependencies, exact (repr) start values, the model's description and capability flags, all from the
   same ``Port`` list the slave uses at run time.

The FMU also carries ``resources/requirements.txt`` and ``documentation/index.html`` (ports, parameters,
units, defaults, sources).
"""
from __future__ import annotations

import ast
import hashlib
import html
import importlib
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

PROJECT_VERSION = "0.1.0"
#: What the bundled code needs besides the Python standard library (same bounds as pyproject.toml).
REQUIREMENTS = ("numpy>=1.24", "scipy>=1.10")
PYTHON_REQUIREMENT = ">=3.10"
BUNDLED_TOPS = ("fmu_common", "fmu_plant", "fmu_controller", "pythonfmu")
SHIM_SOURCE = Path(__file__).with_name("native") / "fmi2_status_shim.c"
INNER_LIBRARY = "libpythonfmu-export.so"  # INNER_NAME in the shim
SEED = ("S. Khajehpour and V. Azadi, \"Vibration suppression of a rotating flexible cantilever pipe conveying "
        "fluid using piezoelectric layers\", Latin American Journal of Solids and Structures 12 (2015) 1042-1060")
AUTHOR = "pipe-cosim developers"
LICENSE = "MIT"
COPYRIGHT = "Copyright (c) 2026 pipe-cosim developers"  # as in LICENSE


class BuildError(RuntimeError):
    """The FMUs could not be built; the message says why."""


@dataclass(frozen=True)
class ModelSpec:
    name: str
    module: str  # dotted module of the slave class (project-relative)
    cls: str
    packages: tuple[str, ...]


MODELS: dict[str, ModelSpec] = {m.name: m for m in (
    ModelSpec("RotatingPipe", "fmu_plant.fmi.plant", "RotatingPipeSlave", ("fmu_common", "fmu_plant")),
    ModelSpec("AdaptiveRobustController", "fmu_controller.fmu", "AdaptiveRobustControllerSlave",
              ("fmu_common", "fmu_plant", "fmu_controller")),
    ModelSpec("PDController", "fmu_controller.fmu", "PDControllerSlave", ("fmu_common", "fmu_plant", "fmu_controller")),
    ModelSpec("PassiveController", "fmu_controller.fmu", "PassiveControllerSlave", ("fmu_common", "fmu_plant", "fmu_controller")),
)}


# ---------------------------------------------------------------------------------------------------
# bundled code
def default_source_root() -> Path:
    import fmu_plant

    return Path(fmu_plant.__file__).resolve().parent.parent


def _pythonfmu_dir() -> Path:
    import pythonfmu

    return Path(pythonfmu.__file__).resolve().parent


def _collect(source_root: Path, packages) -> dict[str, bytes]:
    """Relative path -> content of every file to bundle: the packages' .py and data/*.json, pythonfmu's .py."""
    files: dict[str, bytes] = {}
    for pkg in packages:
        root = source_root / pkg
        if not (root / "__init__.py").is_file():
            raise BuildError(f"package {pkg!r} not found under {source_root}")
        for f in sorted(root.rglob("*")):
            rel = f.relative_to(source_root)
            if "__pycache__" in rel.parts or not f.is_file():
                continue
            if f.suffix == ".py" or (f.suffix == ".json" and f.parent.name == "data"):
                files[rel.as_posix()] = f.read_bytes()
    pfmu = _pythonfmu_dir()
    for f in sorted(pfmu.glob("*.py")):  # pythonfmu's Python package, as pythonfmu's builder bundles it
        files[f"pythonfmu/{f.name}"] = f.read_bytes()
    return files


def rewrite_imports(source: str, package: str, tops=BUNDLED_TOPS) -> str:
    """Rewrite absolute imports of the bundled top-level packages to ``package.<top>`` (relative ones stay)."""
    tree = ast.parse(source)
    data = source.encode("utf-8")
    starts = [0]
    for line in data.splitlines(keepends=True):
        starts.append(starts[-1] + len(line))
    edits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and \
                node.module.split(".")[0] in tops:
            names = ", ".join(a.name + (f" as {a.asname}" if a.asname else "") for a in node.names)
            new = f"from {package}.{node.module} import {names}"
        elif isinstance(node, ast.Import) and any(a.name.split(".")[0] in tops for a in node.names):
            parts = []
            for a in node.names:
                top = a.name.split(".")[0]
                if top not in tops:
                    parts.append(f"import {a.name}" + (f" as {a.asname}" if a.asname else ""))
                elif a.asname:
                    parts.append(f"import {package}.{a.name} as {a.asname}")
                else:  # `import top.sub` binds `top`
                    if "." in a.name:
                        parts.append(f"import {package}.{a.name}")
                    parts.append(f"from {package} import {top}")
            new = "; ".join(parts)
        else:
            continue
        a = starts[node.lineno - 1] + node.col_offset
        b = starts[node.end_lineno - 1] + node.end_col_offset
        edits.append((a, b, new.encode("utf-8")))
    for a, b, new in sorted(edits, reverse=True):
        data = data[:a] + new + data[b:]
    out = data.decode("utf-8")
    for node in ast.walk(ast.parse(out)):  # nothing left that would import another FMU's copy
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            assert node.module.split(".")[0] not in tops, node.module
        elif isinstance(node, ast.Import):
            assert all(a.name.split(".")[0] not in tops for a in node.names)
    return out


# ---------------------------------------------------------------------------------------------------
# native status shim
def python_runtime() -> dict[str, str]:
    """The Python this build runs in, recorded in the shim for importers that have no Python of their own.

    PIPECOSIM_LIBPYTHON(_PATH): the shared libpython (soname, and its full path); PIPECOSIM_PYTHON_VERSION:
    major.minor; PIPECOSIM_SITE_DIRS: the site-packages directories (':'-separated) holding numpy and scipy;
    PIPECOSIM_PYTHON_HOME: the installation prefix (sys.base_prefix), the fallback for Py_SetPythonHome.
    Empty values where the interpreter has no shared libpython (a static build): the importer must then be a
    Python process or set PIPECOSIM_LIBPYTHON.
    """
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    shared = ".so" in soname and (Path(libdir) / soname).is_file()
    import numpy
    import scipy

    sites = []
    for module in (numpy, scipy):  # where they really are, first; then the interpreter's site directories
        sites.append(str(Path(module.__file__).resolve().parent.parent))
    sites += [str(Path(d).resolve()) for d in site.getsitepackages() if Path(d).is_dir()]
    return {
        "PIPECOSIM_LIBPYTHON": soname if shared else "",
        "PIPECOSIM_LIBPYTHON_PATH": str(Path(libdir, soname).resolve()) if shared else "",
        "PIPECOSIM_PYTHON_VERSION": f"{sys.version_info.major}.{sys.version_info.minor}",
        "PIPECOSIM_SITE_DIRS": ":".join(dict.fromkeys(sites)),
        "PIPECOSIM_PYTHON_HOME": str(Path(sys.base_prefix).resolve()),
    }


def _c_string(text: str) -> str:
    """A C string literal of any text (octal escapes for everything but plain printable ASCII)."""
    out = []
    for byte in text.encode():
        char = chr(byte)
        out.append(char if 32 <= byte < 127 and char not in '"\\?' else f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def compile_status_shim(work_dir: Path, compiler: str | None = None) -> Path | None:
    """Compile the FMI status shim for linux64; None where that is not possible (reason on stderr)."""
    if not sys.platform.startswith("linux"):
        print("pipe-cosim build: the FMI status shim is built on Linux only; linux64 gets pythonfmu's library",
              file=sys.stderr)
        return None
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        print("pipe-cosim build: warning: no C compiler (cc) found; the FMUs report errors as fmi2Discard/log "
              "messages instead of fmi2Error", file=sys.stderr)
        return None
    import fmpy

    include = Path(fmpy.__file__).resolve().parent / "c-code"
    out = work_dir / "fmi2_status_shim.so"
    cmd = [cc, "-O2", "-std=c99", "-shared", "-fPIC", "-fvisibility=hidden", f"-I{include}"]
    cmd += [f"-D{name}={_c_string(value)}" for name, value in python_runtime().items()]
    cmd += [str(SHIM_SOURCE), "-o", str(out), "-ldl", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the FMI status shim failed ({' '.join(cmd)}):\n{proc.stderr}")
    return out


# ---------------------------------------------------------------------------------------------------
# model description
def _units_element(ports):
    from fmu_common.ports import UNITS

    el = ET.Element("UnitDefinitions")
    for unit in sorted({p.unit for p in ports if p.unit}):
        if unit not in UNITS:
            raise BuildError(f"unit {unit!r} has no entry in fmu_common.ports.UNITS")
        u = ET.SubElement(el, "Unit", name=unit)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
    return el


def _types_element(ports):
    el = ET.Element("TypeDefinitions")
    seen = {}
    for p in ports:
        if p.enumeration is not None and p.enumeration.name not in seen:
            seen[p.enumeration.name] = p.enumeration
    for name, enum in sorted(seen.items()):
        st = ET.SubElement(el, "SimpleType", name=name, description=f"Items of {name}")
        e = ET.SubElement(st, "Enumeration")
        for k, (item, text) in enumerate(zip(enum.items, enum.descriptions), 1):
            ET.SubElement(e, "Item", name=item, value=str(k), description=text)
    return el if len(el) else None


def extend_model_description(root: ET.Element, ports, description: str) -> ET.Element:
    """pythonfmu's model description with units, types, ranges, exact starts and the ModelStructure."""
    root.set("description", description)
    root.set("author", AUTHOR)
    root.set("version", PROJECT_VERSION)
    root.set("copyright", COPYRIGHT)
    root.set("license", LICENSE)
    root.set("generationTool", f"pipe-cosim {PROJECT_VERSION} build ({root.get('generationTool')})")
    cosim = root.find("CoSimulation")
    at = list(root).index(cosim) + 1
    for el in (_units_element(ports), _types_element(ports)):
        if el is not None:
            root.insert(at, el)
            at += 1
    variables = root.find("ModelVariables")
    if [sv.get("name") for sv in variables] != [p.name for p in ports]:
        raise BuildError("pythonfmu's variable list differs from the slave's port list")
    for sv, p in zip(variables, ports):
        typed = sv[0]
        if p.type == "Enumeration":
            typed.tag = "Enumeration"
            typed.set("declaredType", p.enumeration.name)
        if p.type == "Real":
            if p.unit:
                typed.set("unit", p.unit)
            if p.low is not None and not p.low_open:
                typed.set("min", repr(float(p.low)))
            if p.high is not None and not p.high_open:
                typed.set("max", repr(float(p.high)))
            if "start" in typed.attrib:
                typed.set("start", repr(float(p.start)))  # pythonfmu writes 16 digits; repr round-trips exactly
    index = {p.name: k for k, p in enumerate(ports, 1)}
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    outputs = [p for p in ports if p.causality == "output"]
    if outputs:
        el = ET.SubElement(structure, "Outputs")
        for p in outputs:
            attrib = {"index": str(index[p.name])}
            if p.dependencies is not None:
                attrib["dependencies"] = " ".join(str(index[d]) for d in p.dependencies)
            ET.SubElement(el, "Unknown", attrib)
        el = ET.SubElement(structure, "InitialUnknowns")
        for p in outputs:
            if p.initial in ("calculated", "approx", None):
                attrib = {"index": str(index[p.name])}
                if p.initial_dependencies is not None:
                    attrib["dependencies"] = " ".join(str(index[d]) for d in p.initial_dependencies)
                ET.SubElement(el, "Unknown", attrib)
    return root


# ---------------------------------------------------------------------------------------------------
# documentation page
def _runtime_html(shim: bool) -> str:
    """The documentation's paragraph on importers without Python of their own (C/C++ tools)."""
    if not shim:
        return ("<p>This build has no status shim: a C/C++ importer must load libpython with global visibility "
                "before it loads the FMU (for example with <code>LD_PRELOAD</code>).</p>")
    e = html.escape
    rt = python_runtime()
    lib = rt["PIPECOSIM_LIBPYTHON_PATH"] or "none (this Python has no shared libpython)"
    sites = "".join(f"<li><code>{e(d)}</code></li>" for d in rt["PIPECOSIM_SITE_DIRS"].split(":") if d)
    return f"""<h3>C/C++ importers (Linux)</h3>
<p>The linux64 binary runs in any FMI importer, including C/C++ tools that open it with <code>RTLD_LOCAL</code>
and have no Python in their process. There the binary opens the Python runtime recorded at build time with global
visibility, starts the interpreter once (it is never finalized), puts the recorded site directories on
<code>sys.path</code> and checks that numpy and scipy import. Recorded: Python {e(rt["PIPECOSIM_PYTHON_VERSION"])},
<code>{e(lib)}</code>, site directories</p><ul>{sites}</ul>
<p>Environment variables (only read when the importing process has no Python): <code>PIPECOSIM_LIBPYTHON</code>,
the path (or soname) of the libpython to load instead; <code>PIPECOSIM_PYTHONPATH</code>, site directories
(separated by <code>:</code>) to use instead of the recorded ones; <code>PIPECOSIM_PYTHONHOME</code>, the
installation prefix of that libpython (default: found from the library's location, else the recorded
<code>{e(rt["PIPECOSIM_PYTHON_HOME"])}</code>). When no matching Python is found,
<code>fmi2Instantiate</code> logs the reason with status fmi2Error and returns NULL. In a Python importer (FMPy,
libcosimpy) the importer's interpreter and its packages are used and nothing of this applies. On win64 the
binary is PythonFMU's, linked against <code>python3.dll</code>: Windows finds it on the DLL search path (a
Python 3 installation directory on <code>PATH</code>), and numpy and scipy must be installed in that Python; the
win64 binary is built by PythonFMU's project and not tested by pipe-cosim.</p>"""


def _documentation(model: str, instance, ports, n_modes: int, tag: str, guid: str, shim: bool) -> str:
    e = html.escape
    groups: dict[str, list] = {}
    for p in ports:
        groups.setdefault(p.group or "Other", []).append(p)
    rows = []
    for group, members in groups.items():
        rows.append(f"<h3>{e(group)}</h3>\n<table>\n<tr><th>name</th><th>causality</th><th>variability</th>"
                    "<th>type</th><th>unit</th><th>start / default</th><th>description</th></tr>")
        for p in members:
            if p.start is None:
                start = ""
            elif p.enumeration:
                start = p.enumeration.items[p.start - 1] + f" ({p.start})"
            elif p.type == "Boolean":
                start = "true" if p.start else "false"  # as in the model description
            else:
                start = repr(p.start)
            rows.append(f"<tr><td><code>{e(p.name)}</code></td><td>{e(p.causality)}</td><td>{e(p.variability)}</td>"
                        f"<td>{e(p.type)}</td><td>{e(p.unit or '')}</td><td>{e(start)}</td>"
                        f"<td>{e(p.description)}</td></tr>")
        rows.append("</table>")
    enums = {p.enumeration.name: p.enumeration for p in ports if p.enumeration}
    enum_html = "".join(
        f"<h3>{e(name)}</h3><table><tr><th>value</th><th>item</th><th>meaning</th></tr>"
        + "".join(f"<tr><td>{k}</td><td><code>{e(i)}</code></td><td>{e(d)}</td></tr>"
                  for k, (i, d) in enumerate(zip(en.items, en.descriptions), 1)) + "</table>"
        for name, en in sorted(enums.items()))
    reqs = ", ".join(REQUIREMENTS)
    status = ("fmi2Error, returned by the FMU's status shim (binaries/linux64)" if shim else
              "a log message with status error; this build has no status shim, so the call returns fmi2OK "
              "(fmi2Set*) or fmi2Discard (fmi2DoStep)")
    de = type(instance).default_experiment
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{e(model)}</title>
<style>body{{font-family:sans-serif;max-width:70em;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #bbb;padding:2px 6px;vertical-align:top;text-align:left}}code{{white-space:nowrap}}</style>
</head><body>
<h1>{e(model)}</h1>
<p>{e(type(instance).description)}.</p>
<p>FMI 2.0 co-simulation FMU built by <code>pipe-cosim build</code> {e(PROJECT_VERSION)} with PythonFMU.
Number of trial functions: <b>n = {n_modes}</b> for each of the stretch s and the lateral deflection w2 (fixed per
build; constant variable <code>n_modes</code>). GUID <code>{e(guid)}</code>; bundled code package
<code>pipecosim_{e(tag)}</code>.</p>
<p>Author: {e(AUTHOR)}. Version {e(PROJECT_VERSION)}. License: {e(LICENSE)}. {e(COPYRIGHT)}.</p>
<h2>Requirements</h2>
<p>Python {e(PYTHON_REQUIREMENT)} with {e(reqs)} (<code>resources/requirements.txt</code>) in the importing process;
the FMU carries its own copy of the project code and of PythonFMU's Python package. Binaries: linux64
{"(pythonfmu library behind the pipe-cosim status shim)" if shim else "(pythonfmu library)"}, win64 (pythonfmu
library).</p>
{_runtime_html(shim)}
<h2>Behaviour</h2>
<ul>
<li>Default experiment: start {de.start_time} s, stop {de.stop_time} s, step {de.step_size} s; variable
communication steps are accepted.</li>
<li>Bad values (NaN, Inf, out of range, a piezo patch outside the pipe, a zero or negative step, a diverging state)
give {status}, with a message naming the variable, the value and the accepted range. A rejected value leaves the
previous one in place; after a failed step or initialisation the FMU refuses further steps until fmi2Reset or
fmi2SetFMUstate.</li>
<li>fmi2GetFMUstate/fmi2SetFMUstate save and restore the whole state (variables, integrator or control-law internals)
as deep copies; fmi2SerializeFMUstate writes it as bytes (header with the GUID, then JSON with exact floats).</li>
<li>Fixed parameters can be set up to fmi2ExitInitializationMode, tunable ones also between steps.</li>
<li>Calls the FMI 2.0 co-simulation state machine does not allow give {status}: fmi2DoStep before
fmi2ExitInitializationMode or after fmi2Terminate, fmi2SetupExperiment after fmi2EnterInitializationMode, a second
fmi2EnterInitializationMode, fmi2ExitInitializationMode without it. <code>pipe-cosim check</code> exercises these
calls, the call sequence, determinism, the FMU state functions and variable steps at run time.</li>
<li>Capabilities: {", ".join(f"{k}={str(v).lower()}" for k, v in _model_options().items())}.</li>
</ul>
<h2>Variables</h2>
{chr(10).join(rows)}
<h2>Enumerations</h2>
{enum_html or "<p>none</p>"}
<h2>Sources</h2>
<ul><li>{e(SEED)} (the seed paper: model Eqs. 2-14 and 43, control law Eqs. 20-29).</li>
<li>The project's DESIGN.md (sections 3 and 4) and docs/model.md: the derivation, the corrections to the seed and the
documented decisions for what the seed leaves open.</li></ul>
</body></html>
"""


# ---------------------------------------------------------------------------------------------------
ENTRY_TEMPLATE = '''"""pythonfmu entry module of the {model} FMU, generated by `pipe-cosim build` (build {tag}).

pythonfmu imports this module by the name in slavemodule.txt and instantiates the class below; the code
lives in the bundled package {package}, whose unique name keeps it apart from any other FMU's code.
"""
from {package}.fmu_common.slave import keep_namespace
from {package}.{module} import {cls} as Fmi2Slave  # pythonfmu's loader looks for a class derived from Fmi2Slave

keep_namespace(globals())  # pythonfmu 0.7.0 drops a reference to this namespace per instantiation


class {model}(Fmi2Slave):
    n_modes = {n_modes}
    fmu_guid = "{guid}"
'''


def _model_options() -> dict:
    return {"needsExecutionTool": True, "canHandleVariableCommunicationStepSize": True, "canInterpolateInputs": False,
            "canBeInstantiatedOnlyOncePerProcess": False, "canGetAndSetFMUstate": True, "canSerializeFMUstate": True}


def _describe(resources: Path, entry: str, model: str, package: str):
    """Instantiate the staged slave in this process: model description and port list (then forget the modules)."""
    sys.path.insert(0, str(resources))
    try:
        module = importlib.import_module(entry)
        instance = getattr(module, model)(instance_name="pipe-cosim-build", resources=str(resources))
        return instance, instance.to_xml(_model_options())
    finally:
        sys.path.remove(str(resources))
        for name in [m for m in sys.modules if m == entry or m == package or m.startswith(package + ".")]:
            del sys.modules[name]
        importlib.invalidate_caches()


def build_fmu(model: str, out_dir: Path, n_modes: int = 3, source_root: Path | None = None,
              shim: Path | None = None) -> Path:
    """Build one FMU into out_dir/<model>.fmu and return its path."""
    spec = MODELS[model]
    source_root = Path(source_root or default_source_root())
    files = _collect(source_root, spec.packages)
    digest = hashlib.sha256(f"{model}|n={n_modes}|shim={shim is not None}|v1".encode())
    for rel, content in sorted(files.items()):
        digest.update(rel.encode() + b"\0" + hashlib.sha256(content).digest())
    tag = digest.hexdigest()[:12]
    package = f"pipecosim_{tag}"
    entry = f"{model}_{tag}"
    guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"https://pipe-cosim/fmu/{model}/{tag}"))

    with tempfile.TemporaryDirectory(prefix="pipe-cosim-build-") as tmp:
        stage = Path(tmp)
        resources = stage / "resources"
        pkg_dir = resources / package
        for rel, content in files.items():
            dest = pkg_dir / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            if rel.endswith(".py"):
                content = rewrite_imports(content.decode("utf-8"), package).encode("utf-8")
            dest.write_bytes(content)
        (pkg_dir / "__init__.py").write_text(
            f'"""Code bundled in the {model} FMU (pipe-cosim build {tag}): {", ".join(spec.packages)} and '
            f'PythonFMU\'s Python package, imported under this unique name."""\n')
        (resources / f"{entry}.py").write_text(ENTRY_TEMPLATE.format(
            model=model, tag=tag, package=package, module=spec.module, cls=spec.cls, n_modes=int(n_modes), guid=guid))
        (resources / "slavemodule.txt").write_text(entry)
        (resources / "requirements.txt").write_text(
            f"# Python {PYTHON_REQUIREMENT} with:\n" + "\n".join(REQUIREMENTS) + "\n")

        instance, xml = _describe(resources, entry, model, package)
        if str(instance.guid) != guid:
            raise BuildError("the slave did not take the build's GUID")
        extend_model_description(xml, instance.ports, type(instance).description)
        ET.indent(xml)
        md = ET.tostring(xml, encoding="UTF-8", xml_declaration=True)
        doc = _documentation(model, instance, instance.ports, n_modes, tag, guid, shim is not None)

        binaries = _pythonfmu_dir() / "resources" / "binaries"
        out_dir.mkdir(parents=True, exist_ok=True)
        target = out_dir / f"{model}.fmu"
        tmp_target = out_dir / f".{model}.fmu.part"
        with zipfile.ZipFile(tmp_target, "w", compression=zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", md)
            z.writestr("documentation/index.html", doc)
            for f in sorted(resources.rglob("*")):
                if f.is_file():
                    z.write(f, "resources/" + f.relative_to(resources).as_posix())
            linux = binaries / "linux64" / INNER_LIBRARY
            if shim is not None:
                z.write(shim, f"binaries/linux64/{model}.so")
                z.write(linux, f"binaries/linux64/{INNER_LIBRARY}")
            elif linux.is_file():
                z.write(linux, f"binaries/linux64/{model}.so")
            win = binaries / "win64" / "pythonfmu-export.dll"
            if win.is_file():
                z.write(win, f"binaries/win64/{model}.dll")
        os.replace(tmp_target, target)
    return target


def build_fmus(out_dir="dist", n_modes: int = 3, models=None, source_root=None, compiler: str | None = None):
    """Build the FMUs (default: all four) into out_dir; return their paths."""
    if isinstance(n_modes, bool) or not isinstance(n_modes, int) or not 1 <= n_modes <= 20:
        raise BuildError(f"n_modes = {n_modes!r} is not accepted; accepted: an integer in [1, 20]")
    names = list(models or MODELS)
    unknown = [m for m in names if m not in MODELS]
    if unknown:
        raise BuildError(f"model {unknown[0]!r} is not accepted; accepted: {', '.join(MODELS)}")
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-shim-") as tmp:
        shim = compile_status_shim(Path(tmp), compiler)
        return [build_fmu(m, out_dir, n_modes, source_root, shim) for m in names]


def _validate(path: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(path))


def run_build(args) -> int:
    """The ``build`` sub-command."""
    from fmu_controller.laws import ControlLawError, default_gains

    wanted = args.model or list(MODELS)
    if {"AdaptiveRobustController", "PDController"} & set(wanted):
        try:  # checked before anything is built: the gains are tuned per mode count
            default_gains(args.modes)
        except ControlLawError as exc:
            print(f"pipe-cosim build: error: {exc}; the plant and PassiveController build for any n "
                  f"(--model RotatingPipe --model PassiveController)", file=sys.stderr)
            return 2
    try:
        paths = build_fmus(args.out, args.modes, args.model or None, compiler=args.cc)
    except BuildError as exc:
        print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
        return 2
    status = 0
    for path in paths:
        problems = _validate(path)
        print(f"{path}  ({path.stat().st_size // 1024} KiB, n = {args.modes}): "
              + ("validate_fmu: no problems" if not problems else f"validate_fmu: {len(problems)} problem(s)"))
        for p in problems:
            print(f"    {p}")
            status = 1
    try:
        ssp = build_system_description(args.out, paths)
    except BuildError as exc:
        print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
        return 2
    if ssp is not None:
        from harness.cosim.ssp import DEFAULT_SCENARIO

        print(f"{ssp}  ({ssp.stat().st_size // 1024} KiB): SSP 1.0, closed loop of the seed case "
              f"{DEFAULT_SCENARIO} (pipe-cosim run --system {ssp})")
    return status


def build_system_description(out_dir, built) -> Path | None:
    """``out_dir/PipeControlSystem.ssp`` (harness/ssp.py) from the RotatingPipe and AdaptiveRobustController
    FMUs just built (``built``: their paths), for the first seed case; None when this build did not make both."""
    names = {Path(p).stem for p in built}
    if not {"RotatingPipe", "AdaptiveRobustController"} <= names:
        return None
    from harness.errors import HarnessError
    from harness.cosim.ssp import write_ssp

    try:
        return write_ssp(out_dir)
    except HarnessError as exc:
        raise BuildError(f"writing the SSP failed: {exc}") from None


def add_build_arguments(parser) -> None:
    parser.add_argument("--modes", type=int, default=3, metavar="N",
                        help="number of trial functions n for each of s and w2, fixed per build (1..20, default 3)")
    parser.add_argument("--out", default="dist", metavar="DIR", help="output directory (default dist/)")
    parser.add_argument("--model", action="append", choices=list(MODELS), metavar="NAME",
                        help="build only this FMU (repeatable): " + ", ".join(MODELS))
    parser.add_argument("--cc", default=None, metavar="CC", help="C compiler for the FMI status shim (default: cc)")
