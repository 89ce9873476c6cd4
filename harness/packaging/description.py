"""The model description extensions (units, types, ranges, ModelStructure, metadata) and the
documentation page of an FMU, both from the same ``Port`` list the slave uses at run time.
"""
from __future__ import annotations

import html
from xml.etree import ElementTree as ET

from harness.packaging.metadata import (AUTHOR, COPYRIGHT, LICENSE, PROJECT_VERSION, PYTHON_REQUIREMENT, REQUIREMENTS,
                                        SEED, BuildError)
from harness.packaging.shim import python_runtime

#: The co-simulation capability flags of our Python FMUs (pythonfmu's ``to_xml`` options).
MODEL_OPTIONS = {"needsExecutionTool": True, "canHandleVariableCommunicationStepSize": True,
                 "canInterpolateInputs": False, "canBeInstantiatedOnlyOncePerProcess": False,
                 "canGetAndSetFMUstate": True, "canSerializeFMUstate": True}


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


def _basis_html(instance) -> str:
    basis = getattr(type(instance), "basis", None)
    if basis is None or not any(p.name == "basis" for p in instance.ports):
        return ""
    return (f", trial-function basis <b>{html.escape(basis)}</b> (constant variable <code>basis</code>; "
            "a full-state controller's gains must be for the plant's basis and n)")


def documentation_page(model: str, instance, ports, n_modes: int, tag: str, guid: str, shim: bool) -> str:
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
build; constant variable <code>n_modes</code>){_basis_html(instance)}. GUID <code>{e(guid)}</code>; bundled code package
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
<li>Capabilities: {", ".join(f"{k}={str(v).lower()}" for k, v in MODEL_OPTIONS.items())}.</li>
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


