"""Writing SSP 1.0 archives: ``dist/PipeControlSystem.ssp``, the closed loop of a scenario's plant and controller
FMUs, as ``pipe-cosim build`` writes it. The format's constants and the reader are in ``harness.cosim.ssp``; the
writer keeps to the part of SSP 1.0 that OSP libcosim also parses (see there).

``fmus`` picks the set the SSP references: ``python`` (dist/, the default), ``native`` (dist/native/) or ``fmi3``
(dist/fmi3/, written as dist/PipeControlSystem-fmi3.ssp). SSP 1.0 has no array connectors: between two FMI 3.0
FMUs an array is one connector and one connection by the array's name (``plant.q1 -> controller.q1``, typed
``ssc:Real``), which ``harness.cosim.ssp`` reads back element by element; libcosim does not load FMI 3.0.
"""
from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from harness.cosim.fmi import FMUInstance, read_variables
from harness.cosim.fmi3 import read_variables3
from harness.cosim.ssp import (_VALUE_TAGS, DEFAULT_SCENARIO, FMU_TYPE, OSP_ANNOTATION, SSD_NAME, SYSTEM_NAME, SSPError,
                               _q)
from harness.cosim.system import System, connect_by_name
from harness.packaging.metadata import PROJECT_VERSION


class _Described:
    """An FMU known by its model description only (for System.check/resolve_settings before any instance)."""

    variable = FMUInstance.variable
    names = FMUInstance.names
    convert = FMUInstance.convert

    def __init__(self, path: Path, name: str):
        from fmpy import read_model_description

        self.path, self.name = Path(path), name
        self.md = read_model_description(str(path))
        self.model_name = self.md.modelName
        self.fmi3 = self.md.fmiVersion.startswith("3.")
        self.variables, self.arrays = read_variables3(self.md) if self.fmi3 else (read_variables(self.md), {})


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


#: the FMU sets an SSP can reference: folder under the build's output folder, suffix of the SSP's name
FMU_SETS = {"python": ("", ""), "native": ("native", "-native"), "fmi3": ("fmi3", "-fmi3")}


def _array_connections(comps, connections):
    """Connections as SSP connectors: element connections between two FMI 3.0 arrays, all elements in order,
    become one connection of the arrays; everything else stays as it is."""
    by_name = {c.name: c for c in comps}
    out, seen = [], set()
    for c in connections:
        src, dst = by_name[c.source], by_name[c.target]
        a, b = src.variables[c.output], dst.variables[c.input]
        arr_a, arr_b = getattr(a, "array", None), getattr(b, "array", None)
        if arr_a and arr_b:
            key = (c.source, arr_a, c.target, arr_b)
            if key in seen:
                continue
            members = [x for x in connections if (x.source, x.target) == (c.source, c.target)
                       and getattr(src.variables[x.output], "array", None) == arr_a]
            size = src.arrays[arr_a].size
            if size == dst.arrays[arr_b].size and [src.variables[x.output].index for x in members] == list(range(size)) \
                    and [dst.variables[x.input].index for x in members] == list(range(size)):
                seen.add(key)
                out.append(type(c)(c.source, arr_a, c.target, arr_b))
                continue
        for comp, port in ((src, a), (dst, b)):
            if getattr(port, "array", None):
                raise SSPError(f"{comp.name}.{port.name} is an element of the FMI 3.0 array {port.array}; SSP 1.0 "
                               "connects whole arrays only (between two FMI 3.0 FMUs)")
        out.append(c)
    return out


def write_ssp(out_dir, fmu_dir=None, scenario: str = DEFAULT_SCENARIO, name: str | None = None,
              fmus: str = "python") -> Path:
    """``out_dir/<name>.ssp`` for the closed loop of ``scenario`` with the plant and controller FMUs of the set
    ``fmus`` (python, native or fmi3: from out_dir, out_dir/native, out_dir/fmi3, or from fmu_dir); name default
    PipeControlSystem, PipeControlSystem-native, PipeControlSystem-fmi3."""
    from harness.studies.scenarios import load, open_inputs

    if fmus not in FMU_SETS:
        raise SSPError(f"fmus = {fmus!r} is not accepted; accepted: {', '.join(FMU_SETS)}")
    out_dir = Path(out_dir)
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else out_dir / FMU_SETS[fmus][0]
    name = name or SYSTEM_NAME + FMU_SETS[fmus][1]
    s = load()[scenario]
    comps = []
    for comp, ref in (("plant", s.plant), ("controller", s.controller)):
        path = fmu_dir / f"{ref}.fmu"
        if not path.is_file():
            raise SSPError(f"writing {name}.ssp: {path} not found (build the FMUs first)")
        comps.append(_Described(path, comp))
    connections = connect_by_name(comps)
    fed = {(c.target, c.input) for c in connections}
    system = System(comps, connections, open_inputs(s.unconnected, comps[0], fed))
    system.check()
    values = system.resolve_settings(s.settings(), strict=True)

    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=name,
                      generationTool=f"pipe-cosim {PROJECT_VERSION} build")
    sys_el = ET.SubElement(root, _q("ssd:System"), name=name,
                           description=f"Closed loop of scenario {scenario}: {s.description}")
    elements = ET.SubElement(sys_el, _q("ssd:Elements"))
    written = _array_connections(comps, system.connections)
    used = {(c.source, c.output) for c in written} | {(c.target, c.input) for c in written}
    ssv_files = {}
    for comp in comps:
        el = ET.SubElement(elements, _q("ssd:Component"), name=comp.name, type=FMU_TYPE,
                           source=f"resources/{comp.path.name}")
        connectors = ET.SubElement(el, _q("ssd:Connectors"))
        ports = [v for v in comp.variables.values() if not getattr(v, "array", None)] + list(comp.arrays.values())
        for v in ports:
            if (comp.name, v.name) in used:
                con = ET.SubElement(connectors, _q("ssd:Connector"), name=v.name, kind=v.causality)
                ET.SubElement(con, _q(f"ssc:{_VALUE_TAGS[v.type]}"))
        if values[comp.name]:
            ssv = f"resources/{comp.name}.ssv"
            bindings = ET.SubElement(el, _q("ssd:ParameterBindings"))
            ET.SubElement(bindings, _q("ssd:ParameterBinding"), source=ssv)
            pset = ET.Element(_q("ssv:ParameterSet"), version="1.0", name=f"{comp.name} of {scenario}")
            params = ET.SubElement(pset, _q("ssv:Parameters"))
            for pname, value in values[comp.name].items():
                vtype = comp.variables[pname].type
                if vtype not in _VALUE_TAGS:  # libcosim panics on ssv:Enumeration
                    raise SSPError(f"writing {name}.ssp: {comp.name}.{pname} is an {vtype}; the SSP writer "
                                   "accepts Real, Integer, Boolean and String parameters")
                p = ET.SubElement(params, _q("ssv:Parameter"), name=pname)
                ET.SubElement(p, _q(f"ssv:{_VALUE_TAGS[vtype]}"), value=_fmt(value))
            ET.indent(pset)
            ssv_files[ssv] = ET.tostring(pset, encoding="UTF-8", xml_declaration=True)
    connections = ET.SubElement(sys_el, _q("ssd:Connections"))
    for c in written:
        ET.SubElement(connections, _q("ssd:Connection"), startElement=c.source, startConnector=c.output,
                      endElement=c.target, endConnector=c.input)
    exp = ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime="0.0", stopTime=repr(float(s.stop_time)))
    ann = ET.SubElement(ET.SubElement(exp, _q("ssd:Annotations")), _q("ssc:Annotation"), type=OSP_ANNOTATION)
    ET.SubElement(ET.SubElement(ann, _q("osp:Algorithm")), _q("osp:FixedStepAlgorithm"),
                  baseStepSize=repr(float(s.step)))
    ET.indent(root)

    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{name}.ssp"
    part = out_dir / f".{name}.ssp.part"
    with zipfile.ZipFile(part, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_NAME, ET.tostring(root, encoding="UTF-8", xml_declaration=True))
        for comp in comps:
            z.write(comp.path, f"resources/{comp.path.name}")
        for arc, data in ssv_files.items():
            z.writestr(arc, data)
    part.replace(target)
    return target


