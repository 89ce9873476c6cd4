"""FMI 3.0 co-simulation FMUs on the native C route (issue 11, section 2): ``dist/fmi3/<Model>.fmu``.

Why the native route and not pythonfmu3: the FMI 3.0 FMUs share the compiled kernel and the model files of
the native FMI 2.0 FMUs (``fmu_plant/native``, ``fmu_controller/native``; only the API layer differs,
``fmu_common/native/fmi3_cosim.c`` instead of ``fmi2_cosim.c``), they run without Python (a pythonfmu3 FMU
needs the importer to have a matching Python with numpy and scipy), and FMI 3.0 arrays are plain C arrays
over the model's value table. Same Port list, same defaults, same messages, same numbers as the native 2.0
FMUs (``harness/packaging/native_fmu.py`` provides the ports with the build-time values, the variable
table and the model data; nothing is forked here).

What this module adds: the FMI 3.0 view of the Port list (``fmi3_variables``): every run ``q1[1]`` ..
``q1[n]`` whose elements share type, causality, variability, unit and range becomes one array variable
``q1`` with a ``<Dimension>`` (a run whose elements differ, such as ``gamma[k]`` with a unit per element,
stays scalars of the same names: the naming convention is ``flat``); ``n_modes`` becomes a structural
parameter (UInt64, variability ``fixed``, min = max = the built n: the number of modes sizes the compiled
model data, so only that value is accepted), referenced by the dimensions of q1, q2, q1_dot, q2_dot (a
controller gets it as a variable of its own); ``n_channels`` a UInt64 constant referenced by v_a, v_s;
``time`` the independent variable. A scalar keeps its FMI 2.0 value reference, an array takes the one of
its first element, the added variables come after. From that view: ``fmi3_config.h`` for the C layer,
the FMI 3.0 ``modelDescription.xml`` and the documentation page.
"""
from __future__ import annotations

import hashlib
import html
import os
import re
import shutil
import sys
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

from harness.packaging.build import MODELS, default_source_root
from harness.packaging.description import _types_element, _units_element, documentation_page
from harness.packaging.metadata import AUTHOR, COPYRIGHT, LICENSE, PROJECT_VERSION, BuildError
from harness.packaging.native_fmu import (INCLUDE_DIRS, MODEL_SOURCES, NativeBuildError, _c_double, _c_string,
                                          _headers, find_compiler, fmi_include, model_config, native_ports,
                                          parse_settings, platform_binaries, report_built, variable_names,
                                          write_fmu_archive)

FMI3_SOURCES = ("fmu_common/native/fmi3_cosim.c",)
#: FMI 3.0 platform tuples of the binaries (FMI 3.0 section 2.5.1.1)
PLATFORMS = {"linux64": ("x86_64-linux", ".so"), "win64": ("x86_64-windows", ".dll")}
#: arrays whose size is the number of modes (their Dimension references n_modes)
MODE_ARRAYS = ("q1", "q2", "q1_dot", "q2_dot")
CHANNEL_ARRAYS = ("v_a", "v_s")
_F3_TYPES = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Enumeration", "Boolean": "Boolean",
             "String": "String"}
_C_TYPES = {"Float64": "F3_FLOAT64", "Int32": "F3_INT32", "Enumeration": "F3_INT64", "UInt64": "F3_UINT64",
            "Boolean": "F3_BOOLEAN", "String": "F3_STRING"}
_ELEMENT = re.compile(r"(.+)\[(\d+)\]")


@dataclass
class F3Variable:
    """One FMI 3.0 variable: a scalar port, an array over a run of ports, or one the layer adds."""

    name: str
    vr: int
    type: str  # Float64, Int32, Enumeration, UInt64, Boolean, String
    causality: str
    variability: str
    description: str
    ports: list = field(default_factory=list)  # the FMI 2.0 ports it covers (element order)
    first: int | str = 0  # index of the first port, or "time" / "constant"
    unit: str | None = None
    start: list | None = None
    initial: str | None = None
    low: float | None = None
    high: float | None = None
    enumeration: object = None
    dimension: tuple | None = None  # ("valueReference", vr) or ("start", n)
    structural: bool = False
    constant: float = 0.0
    accepted: str = ""

    @property
    def count(self) -> int:
        return max(1, len(self.ports))

    @property
    def is_array(self) -> bool:
        return self.dimension is not None


def _same(ports) -> bool:
    key = lambda p: (p.type, p.causality, p.variability, p.unit, p.low, p.high, p.low_open, p.high_open,  # noqa: E731
                     p.initial, getattr(p, "only_start", False))
    return len({key(p) for p in ports}) == 1


def _array_description(prefix: str, ports) -> str:
    """An array's description from its elements': element j's text with its index j written k, if that makes
    them all the same; else their common beginning and each element's rest."""
    texts = [re.sub(rf"(?<![\w.]){j}(?![\d.])", "k", p.description) for j, p in enumerate(ports, 1)]
    n = len(ports)
    tail = f"; array of {n} elements, element k is the FMI 2.0 variable {prefix}[k]"
    if len(set(texts)) == 1:
        return texts[0] + tail
    descriptions = [p.description for p in ports]
    common = os.path.commonprefix(descriptions)
    cut = max(common.rfind(" "), 0)
    head = common[:cut].rstrip(" ,;(")
    rest = "; ".join(f"[{j}] {d[cut:].strip()}" for j, d in enumerate(descriptions, 1))
    return f"{head}: {rest}{tail}"


def fmi3_variables(ports, n_modes: int) -> list[F3Variable]:
    """The FMI 3.0 variables over a native FMU's Port list (value reference = port index for scalars)."""
    out: list[F3Variable] = []
    runs: dict[str, list[int]] = {}
    for k, p in enumerate(ports):
        m = _ELEMENT.fullmatch(p.name)
        if m:
            runs.setdefault(m.group(1), []).append(k)
    arrays = {prefix: ks for prefix, ks in runs.items()
              if ks == list(range(ks[0], ks[0] + len(ks))) and _same([ports[k] for k in ks])}
    start_of = {ks[0]: prefix for prefix, ks in arrays.items()}
    in_array = {k for ks in arrays.values() for k in ks}
    extra = len(ports)
    time_vr, n_modes_vr = extra, None
    by_name = {p.name: k for k, p in enumerate(ports)}
    if "n_modes" in by_name:
        n_modes_vr = by_name["n_modes"]
    else:
        n_modes_vr = extra + 1
    n_channels_vr = by_name.get("n_channels")
    out.append(F3Variable("time", time_vr, "Float64", "independent", "continuous", "Simulation time", first="time",
                          unit="s"))
    for k, p in enumerate(ports):
        if k in in_array and k not in start_of:
            continue
        if k in start_of:
            prefix = start_of[k]
            members = [ports[i] for i in arrays[prefix]]
            if prefix in MODE_ARRAYS and len(members) == n_modes:
                dimension = ("valueReference", n_modes_vr)
            elif prefix in CHANNEL_ARRAYS and n_channels_vr is not None:
                dimension = ("valueReference", n_channels_vr)
            else:
                dimension = ("start", len(members))
            out.append(_from_ports(prefix, k, members, dimension))
            continue
        if p.name == "n_modes":
            out.append(_n_modes(k, n_modes, p.description, first=k))
            continue
        v = _from_ports(p.name, k, [p], None)
        if p.name == "n_channels":
            v.type = "UInt64"
        out.append(v)
    if "n_modes" not in by_name:  # declared before the arrays whose size it is (fmusim 0.0.39 needs that order)
        out.insert(1, _n_modes(n_modes_vr, n_modes, f"Number n of trial functions for each of s and w2 of the plant "
                               f"this controller is built for: the size of q1, q2, q1_dot, q2_dot; fixed at build "
                               f"time: this FMU has n = {n_modes}", first="constant"))
    return out


def _n_modes(vr: int, n: int, description: str, first) -> F3Variable:
    accepted = (f"{n} only (the number of modes is compiled into this FMU; pipe-cosim build --modes N builds "
                f"another)")
    return F3Variable("n_modes", vr, "UInt64", "structuralParameter", "fixed",
                      f"{description.split('; fixed at build time')[0]}; structural parameter: it sizes the arrays "
                      f"q1, q2, q1_dot, q2_dot; accepted: {accepted}",
                      first=first, start=[n], initial="exact", low=n, high=n, structural=True, constant=float(n),
                      accepted=accepted)


def _from_ports(name: str, index: int, members, dimension) -> F3Variable:
    p = members[0]
    ftype = _F3_TYPES[p.type]
    starts = None if p.start is None else [q.start for q in members]
    low = p.low if p.low is not None and not p.low_open else None
    high = p.high if p.high is not None and not p.high_open else None
    description = p.description if dimension is None else _array_description(name, members)
    return F3Variable(name, index, ftype, p.causality, p.variability, description, ports=list(members), first=index,
                      unit=p.unit, start=starts, initial=p.initial, low=low, high=high, enumeration=p.enumeration,
                      dimension=dimension)


# ---------------------------------------------------------------------------------------------------
# fmi3_config.h
def fmi3_config(variables: list[F3Variable]) -> str:
    lines = ["/* fmi3_config.h: the FMI 3.0 variables of this native FMU (generated by pipe-cosim build). */",
             "#ifndef PIPECOSIM_FMI3_CONFIG_H", "#define PIPECOSIM_FMI3_CONFIG_H", '#include "fmi3_variables.h"',
             "static const f3_variable F3_VARIABLES[] = {"]
    for v in variables:
        first = {"time": "F3_TIME", "constant": "F3_CONSTANT"}.get(v.first, str(v.first))
        lines.append(f"    {{{_c_string(v.name)}, {v.vr}u, {_C_TYPES[v.type]}, {first}, {v.count}, "
                     f"{int(v.structural)}, {_c_double(v.constant)}, {_c_string(v.accepted)}}},")
    lines.append("};")
    max_vr = max(v.vr for v in variables)
    index = [-1] * (max_vr + 1)
    for k, v in enumerate(variables):
        if index[v.vr] != -1:
            raise BuildError(f"FMI 3.0 value reference {v.vr} given twice ({variables[index[v.vr]].name}, {v.name})")
        index[v.vr] = k
    lines += [f"#define F3_N_VARIABLES {len(variables)}", f"#define F3_MAX_VR {max_vr}",
              f"#define F3_MAX_COUNT {max(v.count for v in variables)}",
              "static const int F3_INDEX[F3_MAX_VR + 1] = {" + ", ".join(map(str, index)) + "};", "#endif"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------
# modelDescription.xml (FMI 3.0)
def _text(x, ftype: str) -> str:
    if ftype == "Boolean":
        return "true" if x else "false"
    if ftype == "Float64":
        return repr(float(x))
    return str(int(x))


def model_description(model: str, description: str, variables: list[F3Variable], ports, guid: str, slave,
                      cc_name: str) -> bytes:
    from datetime import datetime, timezone

    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model, "description": description, "instantiationToken": guid,
        "author": AUTHOR, "version": PROJECT_VERSION, "copyright": COPYRIGHT, "license": LICENSE,
        "generationTool": f"pipe-cosim {PROJECT_VERSION} build (FMI 3.0, native C, {cc_name})",
        "generationDateAndTime": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "variableNamingConvention": "flat"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model, "needsExecutionTool": "false", "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUState": "true", "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "providesPerElementDependencies": "false",
        "canHandleVariableCommunicationStepSize": "true", "maxOutputDerivativeOrder": "0",
        "providesIntermediateUpdate": "false", "mightReturnEarlyFromDoStep": "false",
        "canReturnEarlyAfterIntermediateUpdate": "false", "hasEventMode": "false",
        "providesEvaluateDiscreteStates": "false"})
    units = _units_element([p for p in ports if p.unit] + [type("P", (), {"unit": "s"})()])
    root.append(units)
    types = _types_element(ports)
    if types is not None:
        for st in list(types):  # FMI 2.0 SimpleType/Enumeration -> FMI 3.0 EnumerationType
            types.remove(st)
            et = ET.SubElement(types, "EnumerationType", name=st.get("name"), description=st.get("description"))
            for item in st.find("Enumeration"):
                ET.SubElement(et, "Item", item.attrib)
        root.append(types)
    cats = ET.SubElement(root, "LogCategories")
    for name, text in (("logStatusWarning", "Warnings"), ("logStatusDiscard", "Discarded calls"),
                       ("logStatusError", "Errors: refused calls and values, failed steps (always logged)"),
                       ("logStatusFatal", "Fatal errors"), ("logAll", "Everything, including debug messages")):
        ET.SubElement(cats, "Category", name=name, description=text)
    de = type(slave).default_experiment
    ET.SubElement(root, "DefaultExperiment", {"startTime": repr(float(de.start_time)),
                                              "stopTime": repr(float(de.stop_time)),
                                              "stepSize": repr(float(de.step_size))})
    mv = ET.SubElement(root, "ModelVariables")
    for v in variables:
        attrib = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                  "causality": v.causality, "variability": v.variability}
        if v.initial and v.causality not in ("input", "independent"):
            attrib["initial"] = v.initial
        if v.type == "Enumeration":
            attrib["declaredType"] = v.enumeration.name
        if v.unit and v.type == "Float64":
            attrib["unit"] = v.unit
        if v.low is not None and v.type in ("Float64", "Int32", "UInt64"):
            attrib["min"] = _text(v.low, "Float64" if v.type == "Float64" else "Int")
        if v.high is not None and v.type in ("Float64", "Int32", "UInt64"):
            attrib["max"] = _text(v.high, "Float64" if v.type == "Float64" else "Int")
        tag = v.type
        el = ET.SubElement(mv, tag, attrib)
        if v.start is not None and v.initial != "calculated":
            if v.type == "String":
                ET.SubElement(el, "Start", value=str(v.start[0]))
            else:
                el.set("start", " ".join(_text(x, "Float64" if v.type == "Float64" else v.type) for x in v.start))
        if v.dimension is not None:
            ET.SubElement(el, "Dimension", {v.dimension[0]: str(v.dimension[1])})
    # ModelStructure: outputs with their direct dependencies (value references of the variables holding them)
    owner = {}
    for v in variables:
        for p in v.ports:
            owner[p.name] = v.vr
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    for tag in ("Output", "InitialUnknown"):
        for v in outputs:
            p = v.ports[0]
            deps = p.dependencies if tag == "Output" else p.initial_dependencies
            attrib = {"valueReference": str(v.vr)}
            if tag == "InitialUnknown" and p.initial not in ("calculated", "approx", None):
                continue
            if deps is not None:
                refs = []
                for name in deps:
                    if owner[name] not in refs:
                        refs.append(owner[name])
                attrib["dependencies"] = " ".join(map(str, refs))
            ET.SubElement(ms, tag, attrib)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


# ---------------------------------------------------------------------------------------------------
# documentation page: the native page with the FMI 3.0 build paragraph, behaviour and the array table
def _fmi3_page(page: str, model: str, variables, n_modes: int, guid: str, binaries) -> str:
    e = html.escape
    built = f"""<p>FMI 3.0 co-simulation FMU built by <code>pipe-cosim build</code> {e(PROJECT_VERSION)}: plain C (the native
FMI 2.0 FMU's model code and data under the FMI 3.0 layer <code>fmi3_cosim.c</code>; binaries
{", ".join(f"<code>binaries/{e(b)}</code>" for b in binaries)}; the C sources are in <code>sources/</code>).
Number of trial functions: <b>n = {n_modes}</b>, the structural parameter <code>n_modes</code> (fixed at build
time: only {n_modes} is accepted). instantiationToken <code>{e(guid)}</code>.</p>"""
    page = re.sub(r"<p>FMI 2\.0 co-simulation FMU built by.*?</p>", lambda m: built, page, count=1, flags=re.S)
    page = page.replace("an FMI 2.0 importer", "an FMI 3.0 importer")
    page = page.replace("fmi2Error naming the variable", "fmi3Error naming the variable")
    page = page.replace("pipe-cosim build --native --set", "pipe-cosim build --fmi3 --set")
    behaviour = f"""<h2>Behaviour</h2>
<ul>
<li>Co-simulation without event mode (hasEventMode = false): Instantiated, optionally ConfigurationMode (to set
<code>n_modes</code>, built value only), InitializationMode (<code>fmi3EnterInitializationMode</code> takes the start
time), StepMode (<code>fmi3DoStep</code>), Terminated; <code>fmi3Reset</code> returns to Instantiated with every
value at its start.</li>
<li>Bad values (NaN, Inf, out of range, a voltage beyond v_max, a zero or negative step, a diverging state) give
fmi3Error with a message naming the variable (an array element as <code>v_a[1]</code>), the value and the accepted
range. A rejected value leaves the previous one in place; after a failed step or initialisation the FMU refuses
further steps until fmi3Reset or fmi3SetFMUState.</li>
<li>Arrays are read and written whole (<code>nValues</code> = the sum of the sizes); enumerations as Int64;
<code>n_modes</code> and <code>n_channels</code> as UInt64.</li>
<li>fmi3GetFMUState/fmi3SetFMUState save and restore the whole state as deep copies; fmi3SerializeFMUState writes
it as bytes (header with the instantiation token and the sizes, then the exact binary state; other bytes are
refused).</li>
<li>Fixed parameters can be set up to fmi3ExitInitializationMode, tunable ones and inputs also in StepMode.</li>
<li>Not provided (fmi3Error with the reason): Model Exchange, Scheduled Execution, event mode, clocks, directional
and adjoint derivatives, output derivatives, intermediate update. <code>pipe-cosim check</code> exercises the calls,
the call sequence, determinism, the FMU state functions and variable steps.</li>
</ul>
<h2>Arrays</h2>
<table><tr><th>name</th><th>value reference</th><th>causality</th><th>size</th><th>elements (FMI 2.0 names)</th></tr>
{"".join(f"<tr><td><code>{e(v.name)}</code></td><td>{v.vr}</td><td>{e(v.causality)}</td><td>"
         + (f"n_modes = {v.count}" if v.dimension[0] == "valueReference" and v.name in MODE_ARRAYS else
            f"n_channels = {v.count}" if v.dimension[0] == "valueReference" else str(v.count))
         + f"</td><td>{e(', '.join(p.name for p in v.ports))}</td></tr>" for v in variables if v.is_array)}
</table>
<p>The table below lists the FMI 2.0 element names; in this FMU the variables with the names of the table above
are arrays, each element described there.</p>
"""
    page = re.sub(r"<h2>Behaviour</h2>.*?</ul>\n", lambda m: behaviour, page, count=1, flags=re.S)
    return page


# ---------------------------------------------------------------------------------------------------
def build_fmi3_fmu(model: str, out_dir, n_modes: int = 3, settings: dict | None = None, compiler: str | None = None,
                   source_root: Path | None = None, win64_compiler: str | None = None) -> Path:
    """Build one FMI 3.0 FMU into out_dir/<model>.fmu and return its path."""
    if model not in MODELS:
        raise NativeBuildError(f"model {model!r} is not accepted; accepted: {', '.join(MODELS)}")
    cc = find_compiler(compiler)
    source_root = Path(source_root or default_source_root())
    slave, ports, fixed = native_ports(model, n_modes, settings)
    for p in ports:  # the compiled-in parameters' texts name this build's option
        p.accepted = getattr(p, "accepted", p.range_text()).replace("build --native --set", "build --fmi3 --set")
        p.description = p.description.replace("build --native --set", "build --fmi3 --set")
    code = next((p for p in ports if p.name == "fmu_code"), None)
    if code is not None:
        code.start = f"pipe-cosim {PROJECT_VERSION} native C FMI 3.0"
        slave._values["fmu_code"] = code.start
    sources = [source_root / f for f in FMI3_SOURCES + MODEL_SOURCES[model]]
    if model == "RotatingPipe":
        from harness.packaging.native_plant import kernel_sources

        sources += kernel_sources(source_root)
    headers = _headers(source_root)
    digest = hashlib.sha256(f"{model}|n={n_modes}|fmi3|v1".encode())
    for f in sorted(set(sources + headers)):
        digest.update(f.relative_to(source_root).as_posix().encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    for p in ports:
        digest.update(f"{p.name}={p.start!r}|{p.description}".encode())
    tag = digest.hexdigest()[:12]
    guid = "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"https://pipe-cosim/fmi3-fmu/{model}/{tag}")) + "}"
    variables = fmi3_variables(ports, n_modes)
    config = model_config(model, slave, ports, guid, n_modes)
    f3config = fmi3_config(variables)
    md = model_description(model, f"{type(slave).description} (FMI 3.0, native C build)", variables, ports, guid,
                           slave, Path(cc).name)
    runtime = [p.name for p in ports if p.causality == "parameter" and p.name not in fixed]
    win_cc = shutil.which("x86_64-w64-mingw32-gcc") if win64_compiler is None else win64_compiler  # "": none
    binaries = [f"{PLATFORMS['linux64'][0]}/{model}.so"] + ([f"{PLATFORMS['win64'][0]}/{model}.dll"] if win_cc else [])
    doc = documentation_page(model, slave, ports, n_modes, tag, guid, None,
                             native={"fixed": fixed, "runtime": runtime, "sources": [f.name for f in sources]})
    doc = _fmi3_page(doc, model, variables, n_modes, guid, binaries)

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-fmi3-") as tmp:
        gen = Path(tmp) / "generated"
        gen.mkdir()
        (gen / "model_config.h").write_text(config)
        (gen / "fmi3_config.h").write_text(f3config)
        generated = [gen / "model_config.h", gen / "fmi3_config.h"]
        if model == "RotatingPipe":
            from harness.packaging.native_plant import plant_data_sources

            data = plant_data_sources(slave, ports, n_modes, gen)
            sources = sources + data
            generated += data + [gen / "plant_data.h"]
        includes = [gen, *[source_root / d for d in INCLUDE_DIRS], fmi_include()]
        binaries = platform_binaries(model, sources, includes, Path(tmp), cc, win_cc,
                                     (PLATFORMS["linux64"][0], PLATFORMS["win64"][0]))
        return write_fmu_archive(
            out_dir / f"{model}.fmu", md, doc, binaries, sources + headers + generated,
            ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
            f"C sources of the FMI 3.0 {model} FMU (pipe-cosim {PROJECT_VERSION}). Rebuild the binary with\n"
            f"  cc -O2 -std=c99 -shared -fPIC -I. {' '.join(f.name for f in sources)} -o {model}.so -lm\n"
            "model_config.h and fmi3_config.h are generated by pipe-cosim build (variable tables, model data).\n")


def build_fmi3_fmus(out_dir="dist/fmi3", n_modes: int = 3, models=None, settings: dict | None = None,
                    compiler: str | None = None, win64: bool = True) -> list[Path]:
    """The FMI 3.0 FMUs (default: all four) into out_dir (``win64``: also the x86_64-windows binary where
    mingw-w64 is found)."""
    from harness.packaging.native_fmu import python_slave

    names = list(models or MODELS)
    settings = dict(settings or {})
    built = []
    for model in names:
        mine = {k: v for k, v in settings.items() if k in python_slave(model, n_modes).port}
        built.append(build_fmi3_fmu(model, out_dir, n_modes, mine, compiler, win64_compiler=None if win64 else ""))
    return built


def validate_fmi3(path) -> list[str]:
    """FMPy's checks of an FMI 3.0 FMU: schema validation while reading, then validate_fmu's rules."""
    from fmpy.validation import validate_fmu

    return validate_fmu(str(path))


def run_fmi3_build(args, required: bool) -> int:
    """The FMI 3.0 part of ``pipe-cosim build`` (``required``: --fmi3 was given, so no compiler is an error)."""
    out = Path(args.out) / "fmi3"
    try:
        settings = parse_settings(args.set)
        find_compiler(args.cc)
    except NativeBuildError as exc:
        if required:
            print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
            return 2
        print(f"pipe-cosim build: note: FMI 3.0 FMUs not built: {exc}", file=sys.stderr)
        return 0
    try:
        paths = build_fmi3_fmus(out, args.modes, args.model or None, settings, args.cc)
    except BuildError as exc:
        print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
        return 2
    status = report_built(paths, validate_fmi3, "FMI 3.0, native C", args.modes)
    if {"RotatingPipe", "AdaptiveRobustController"} <= {p.stem for p in paths}:
        from harness.errors import HarnessError
        from harness.packaging.ssp import write_ssp

        try:
            ssp = write_ssp(out, fmu_dir=out)  # dist/fmi3/PipeControlSystem.ssp, as dist/native/ has its own
        except HarnessError as exc:
            print(f"pipe-cosim build: error: writing the FMI 3.0 SSP failed: {exc}", file=sys.stderr)
            return 2
        print(f"{ssp}  ({ssp.stat().st_size // 1024} KiB): SSP 1.0 of the FMI 3.0 pair (pipe-cosim run --system "
              f"{ssp})")
    if not settings:  # the variants the shipped scenarios need
        from harness.packaging.variants import build_variants

        status = max(status, build_variants(out, args, build_fmi3_fmus, validate_fmi3, "FMI 3.0, native C",
                                            variable_names(args.model, args.modes)))
    return status
