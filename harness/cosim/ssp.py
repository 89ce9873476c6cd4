"""SSP 1.0 system descriptions: the format's constants and the reader of any SSP for ``pipe-cosim run --system
FILE.ssp`` (the writer of ``dist/PipeControlSystem.ssp`` is ``harness.packaging.ssp``).

The archive holds ``SystemStructure.ssd`` (components, connectors, connections, default experiment), the FMUs
under ``resources/`` and one parameter set per component (``resources/<component>.ssv``). The writer keeps to
the part of SSP 1.0 that OSP libcosim also parses (its ``ssp_parser`` reads element names with their literal
prefixes ``ssd:``, ``ssc:``, ``ssv:`` and ``osp:``): no units, no enumeration types, the fixed step in libcosim's
``osp:FixedStepAlgorithm`` annotation of the default experiment.

The reader maps the SSD onto the harness's own objects (``harness.cosim.system.Connection``, the ``--set`` pairs of
``System.resolve_settings``, a ``Scenario`` for step and stop time); ``harness.studies.run`` runs it with the usual
``MasterAlgorithm``. What it does not support (linear or map transformations, connections to the system's own
connectors, nested systems, a start time other than 0) is rejected with a message naming it.
"""
from __future__ import annotations

import shutil
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

from harness.cosim.fmi import read_variables
from harness.cosim.fmi3 import read_variables3
from harness.cosim.system import Connection
from harness.errors import ScenarioError
from harness.values import finite_number

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
OSP_ANNOTATION = "com.opensimulationplatform"
SSD_NAME = "SystemStructure.ssd"
SYSTEM_NAME = "PipeControlSystem"
#: The scenario of harness/data/scenarios.json the SSP reproduces: the first seed case (omega = 1 rad/s,
#: U = 0.5 m/s, seed-appendix configuration, adaptive-robust controller).
DEFAULT_SCENARIO = "appendix-w1-u0.5-ar"
FMU_TYPE = "application/x-fmu-sharedlibrary"
_VALUE_TAGS = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


class SSPError(ScenarioError):
    """An SSP file that cannot be run; the message names the file and the part."""


def _q(tag: str) -> str:
    prefix, _, name = tag.partition(":")
    return f"{{{NS[prefix]}}}{name}"


@dataclass
class SSPSystem:
    """An SSP mapped onto the harness: components (extracted FMUs), connections, parameters, experiment."""

    name: str
    path: Path
    description: str = ""
    components: list = field(default_factory=list)  # [(component name, FMU path)], in SSD order
    connections: list = field(default_factory=list)  # [harness.cosim.system.Connection]
    parameters: list = field(default_factory=list)  # [("component.NAME", value)]
    start_time: float = 0.0
    stop_time: float | None = None
    step: float | None = None
    plant: str = ""  # the component recorded (the one with outputs tip_lateral and tip_axial)
    _tmp: str | None = None

    def close(self) -> None:
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._tmp = None


def _attr(el, key: str, where: str) -> str:
    value = el.get(key)
    if value is None or not value.strip():
        raise SSPError(f"{where}: attribute {key!r} is missing")
    return value


def _float(el, key: str, where: str, default=None):
    text = el.get(key)
    return default if text is None else finite_number(text, f"{where}: {key} =", SSPError)


def _parameter_set(pset, where: str) -> list[tuple[str, object]]:
    if pset is None or pset.tag != _q("ssv:ParameterSet"):
        raise SSPError(f"{where}: expected an ssv:ParameterSet")
    out = []
    params = pset.find("ssv:Parameters", NS)
    for p in params if params is not None else []:
        pname = _attr(p, "name", where)
        typed = next(iter(p), None)
        kind = typed.tag.rpartition("}")[2] if typed is not None else ""
        if typed is None or typed.tag.partition("}")[0][1:] != NS["ssv"] or \
                kind not in ("Real", "Integer", "Boolean", "String", "Enumeration"):
            raise SSPError(f"{where}: parameter {pname!r} has no value of type ssv:Real, ssv:Integer, ssv:Boolean, "
                           "ssv:String or ssv:Enumeration")
        text = _attr(typed, "value", f"{where}, parameter {pname!r}")
        if kind == "Real":
            value = _float(typed, "value", f"{where}, parameter {pname!r}")
        elif kind == "Boolean":
            if text.strip() not in ("true", "false", "1", "0"):
                raise SSPError(f"{where}, parameter {pname!r}: value {text!r}; accepted: true, false, 1, 0")
            value = text.strip() in ("true", "1")
        elif kind == "Integer":
            try:
                value = int(text)
            except ValueError:
                raise SSPError(f"{where}, parameter {pname!r}: value {text!r} is not an integer") from None
        else:  # String, or an Enumeration item name (FMUInstance.convert takes it)
            value = text
        out.append((pname, value))
    return out


def load_ssp(path) -> SSPSystem:
    """Read and check an SSP file (or a folder holding SystemStructure.ssd); the FMUs are extracted to a
    temporary folder that ``SSPSystem.close()`` removes."""
    from fmpy import read_model_description

    path = Path(path)
    where = str(path)
    if not path.exists():
        raise SSPError(f"SSP file {path} not found (pipe-cosim build writes dist/{SYSTEM_NAME}.ssp)")
    tmp = tempfile.mkdtemp(prefix="pipe-cosim-ssp-")
    system = SSPSystem(path.stem, path, _tmp=tmp)
    try:
        if path.is_dir():
            root_dir = path
        else:
            try:
                with zipfile.ZipFile(path) as z:
                    z.extractall(tmp)
            except zipfile.BadZipFile:
                raise SSPError(f"{path} is not an SSP file: not a zip archive") from None
            root_dir = Path(tmp)
        ssd_path = root_dir / SSD_NAME
        if not ssd_path.is_file():
            raise SSPError(f"{where}: no {SSD_NAME} at the top of the archive")
        try:
            root = ET.parse(ssd_path).getroot()
        except ET.ParseError as exc:
            raise SSPError(f"{where}: {SSD_NAME} is not well-formed XML ({exc})") from None
        where = f"{path.name}/{SSD_NAME}"
        if root.tag != _q("ssd:SystemStructureDescription"):
            raise SSPError(f"{where}: the root element is not ssd:SystemStructureDescription of SSP 1.0 "
                           f"(namespace {NS['ssd']})")
        sys_el = root.find("ssd:System", NS)
        if sys_el is None:
            raise SSPError(f"{where}: no ssd:System")
        system.name = root.get("name") or sys_el.get("name") or path.stem
        system.description = sys_el.get("description") or ""
        variables, arrays = {}, {}  # flat view per component; an FMI 3.0 component's arrays
        elements = sys_el.find("ssd:Elements", NS)
        for el in (elements if elements is not None else []):
            if el.tag != _q("ssd:Component"):
                raise SSPError(f"{where}: element {el.tag.rpartition('}')[2]} is not supported; accepted: "
                               "ssd:Component (FMUs), no nested systems")
            cname = _attr(el, "name", f"{where}, a component")
            cwhere = f"{where}, component {cname!r}"
            if cname in variables:
                raise SSPError(f"{cwhere}: the name is used twice")
            if "." in cname:
                raise SSPError(f"{cwhere}: a component name must not contain '.' (--set COMPONENT.NAME)")
            ctype = el.get("type", FMU_TYPE)
            if ctype != FMU_TYPE:
                raise SSPError(f"{cwhere}: type {ctype!r}; accepted: {FMU_TYPE}")
            source = _attr(el, "source", cwhere)
            fmu = (ssd_path.parent / source).resolve()
            if not fmu.is_file():
                raise SSPError(f"{cwhere}: source {source!r} is not in the SSP")
            try:
                md = read_model_description(str(fmu))
            except Exception as exc:
                raise SSPError(f"{cwhere}: {source} is not a readable FMU ({exc})") from None
            fmi3 = md.fmiVersion.startswith("3.")
            if (md.fmiVersion != "2.0" and not fmi3) or md.coSimulation is None:
                raise SSPError(f"{cwhere}: {source} is not an FMI 2.0 or 3.0 co-simulation FMU")
            variables[cname], arrays[cname] = read_variables3(md) if fmi3 else (read_variables(md), {})
            system.components.append((cname, fmu))
            for binding in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
                if binding.get("prefix"):
                    raise SSPError(f"{cwhere}: ParameterBinding prefix is not supported")
                src = binding.get("source")
                if src:
                    ssv = ssd_path.parent / src
                    if not ssv.is_file():
                        raise SSPError(f"{cwhere}: parameter values {src!r} are not in the SSP")
                    try:
                        pset = ET.parse(ssv).getroot()
                    except ET.ParseError as exc:
                        raise SSPError(f"{cwhere}: {src} is not well-formed XML ({exc})") from None
                    bwhere = f"{cwhere}, {src}"
                else:
                    pset = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
                    bwhere = f"{cwhere}, inline parameter values"
                for pname, value in _parameter_set(pset, bwhere):
                    v = variables[cname].get(pname)
                    if v is None:
                        raise SSPError(f"{bwhere}: FMU {md.modelName} has no variable {pname!r}")
                    if v.causality not in ("parameter", "input") or v.variability == "constant":
                        raise SSPError(f"{bwhere}: {pname} has causality {v.causality!r} (variability "
                                       f"{v.variability!r}); only parameters and inputs can be set")
                    system.parameters.append((f"{cname}.{pname}", value))
        if not system.components:
            raise SSPError(f"{where}: the system has no components")
        for k, c in enumerate(sys_el.findall("ssd:Connections/ssd:Connection", NS), 1):
            kwhere = f"{where}, connection {k}"
            ends = [c.get(a) for a in ("startElement", "startConnector", "endElement", "endConnector")]
            if not ends[0] or not ends[2]:
                raise SSPError(f"{kwhere}: connections to the system's own connectors are not supported "
                               "(startElement and endElement are required)")
            for a, value in zip(("startConnector", "endConnector"), (ends[1], ends[3])):
                if not value:
                    raise SSPError(f"{kwhere}: attribute {a!r} is missing")
            label = f"{ends[0]}.{ends[1]} -> {ends[2]}.{ends[3]}"
            if len(c):
                raise SSPError(f"{kwhere} ({label}): transformations ({c[0].tag.rpartition('}')[2]}) are not "
                               "supported")
            if all(e in variables for e in ends[0::2]) and ends[1] in arrays[ends[0]] and ends[3] in arrays[ends[2]]:
                a, b = arrays[ends[0]][ends[1]], arrays[ends[2]][ends[3]]  # FMI 3.0 array to array
                if (a.causality, b.causality) != ("output", "input") or a.size != b.size:
                    raise SSPError(f"{kwhere} ({label}): an array connection needs an output and an input array "
                                   f"of the same size ({a.causality} of {a.size}, {b.causality} of {b.size})")
                for k in range(1, a.size + 1):
                    system.connections.append(Connection(ends[0], f"{ends[1]}[{k}]", ends[2], f"{ends[3]}[{k}]"))
                continue
            for comp, port, kind in ((ends[0], ends[1], "output"), (ends[2], ends[3], "input")):
                if comp not in variables:
                    raise SSPError(f"{kwhere} ({label}): no component {comp!r}; components: "
                                   + ", ".join(variables))
                v = variables[comp].get(port)
                if v is None:
                    raise SSPError(f"{kwhere} ({label}): component {comp!r} has no port {port!r}")
                if v.causality != kind:
                    raise SSPError(f"{kwhere} ({label}): {comp}.{port} is not an {kind} (causality "
                                   f"{v.causality!r})")
            system.connections.append(Connection(ends[0], ends[1], ends[2], ends[3]))
        exp = root.find("ssd:DefaultExperiment", NS)
        if exp is not None:
            ewhere = f"{where}, DefaultExperiment"
            system.start_time = _float(exp, "startTime", ewhere, 0.0)
            if system.start_time != 0.0:
                raise SSPError(f"{ewhere}: startTime = {system.start_time!r} is not accepted; accepted: 0")
            system.stop_time = _float(exp, "stopTime", ewhere)
            if system.stop_time is not None and system.stop_time <= 0:
                raise SSPError(f"{ewhere}: stopTime = {system.stop_time!r} is not accepted; accepted: > 0 s")
            for ann in exp.findall("ssd:Annotations/ssc:Annotation", NS):
                fixed = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NS)
                if ann.get("type") == OSP_ANNOTATION and fixed is not None:
                    system.step = _float(fixed, "baseStepSize", f"{ewhere}, osp:FixedStepAlgorithm")
                    if system.step is None or system.step <= 0:
                        raise SSPError(f"{ewhere}, osp:FixedStepAlgorithm: baseStepSize is not accepted; "
                                       "accepted: a number > 0 s")
        plants = [n for n, v in variables.items()
                  if all(getattr(v.get(p), "causality", None) == "output" for p in ("tip_lateral", "tip_axial"))]
        if len(plants) != 1:
            raise SSPError(f"{where}: expected exactly one component with outputs tip_lateral and tip_axial (the "
                           f"plant the harness records), found {len(plants)}: {', '.join(plants) or 'none'}")
        system.plant = plants[0]
        return system
    except BaseException:
        system.close()
        raise
