"""Native FMUs: plain C FMI 2.0 co-simulation FMUs that need no Python at run time (issue 10, section 2).

``build_native_fmu`` writes ``<out>/<Model>.fmu`` whose ``binaries/linux64/<Model>.so`` is compiled here with
the system C compiler from the repository's C sources:

- ``fmu_common/native/fmi2_cosim.c``: the FMI 2.0 API, once for every model (``fmu_model.h``);
- the model file: ``fmu_controller/native/{passive,pd,adaptive_robust}.c`` or ``fmu_plant/native/rotating_pipe.c``
  (on the compiled kernel ``fmu_plant/kernel/``);
- ``model_config.h``, generated here: the variable table, the value-reference arrays and the model data
  (the controllers' pseudo-inverse of the nominal actuator matrix, the plant's kernel tensors).

The variable table, the model description and the documentation page come from the same ``Port`` list as
the Python FMU of the same name (the Python slave class is instantiated here to get it, exactly as the
Python build does), so names, value references, units, descriptions, ranges and defaults agree. What differs
is declared: parameters that change the shape functions or the integrals (geometry, materials, the patch)
are compiled in. They stay parameters with variability ``fixed`` and min = max = the built value, and only
that value is accepted (a tool that sets the seed's parameter list gets a clear error instead of a missing
variable; FMI 2.0 has no constant parameters). ``--set NAME=VALUE`` builds another variant. The FMU also
carries its C sources (``sources/``), so it can be rebuilt for another platform.
"""
from __future__ import annotations

import hashlib
import math
import os
import re
import shutil
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from harness.packaging.build import MODELS, default_source_root
from harness.packaging.compiler import NativeBuildError, compile_binary
from harness.packaging.description import documentation_page, extend_model_description
from harness.packaging.metadata import AUTHOR, PROJECT_VERSION, BuildError

#: Scalars that stay settable at run time in the native plant (the kernel takes them as runtime scalars
#: or they only enter the hub profile / the saturation bound); every other plant parameter is compiled in.
PLANT_RUNTIME = ("U", "omega", "t_spinup", "spinup_profile", "flow_profile", "v_max", "damping_beta",
                 "piezo_stiffness")  # a kernel data set per value is compiled in (harness/native_plant.py)
#: The controllers' nominal plant parameters are compiled in (they define the actuator matrix) except v_max,
#: piezo_stiffness, U and damping_beta: the patch basis's functions are the modes of the nominal structure, so K_pea
#: differs with and without the layers' stiffness, and a data set per value is compiled in (as the plant's kernel
#: data); the default law's and the observer's nominal model is polynomial in U and damping_beta, whose coefficients
#: are compiled in (harness/packaging/native_controller.py). PD has neither U nor damping_beta.
CONTROLLER_RUNTIME = ("v_max", "piezo_stiffness", "U", "damping_beta")

MODEL_SOURCES = {
    "RotatingPipe": ("fmu_plant/native/rotating_pipe.c",),
    "AdaptiveRobustController": ("fmu_controller/native/adaptive_robust.c",),
    "PDController": ("fmu_controller/native/pd.c",),
    "PassiveController": ("fmu_controller/native/passive.c",),
    "SensorController": ("fmu_controller/native/sensor.c",),
}
COMMON_SOURCES = ("fmu_common/native/fmi2_cosim.c",)
INCLUDE_DIRS = ("fmu_common/native", "fmu_controller/native", "fmu_plant/native", "fmu_plant/kernel")


def find_compiler(compiler: str | None = None) -> str:
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc or not shutil.which(cc):
        raise NativeBuildError(
            "no C compiler found (looked for $CC, cc, gcc): the native FMUs (dist/native/) are compiled C and "
            "cannot be built without one; install one (Debian/Ubuntu: apt-get install gcc) or pass --cc; the "
            "Python FMUs in dist/ do not need it")
    return cc


def fmi_include() -> Path:
    import fmpy

    return Path(fmpy.__file__).resolve().parent / "c-code"


# ---------------------------------------------------------------------------------------------------
# the port list, as the Python FMU has it, with the build-time values
def python_slave(model: str, n_modes: int):
    """An instance of the Python FMU's slave class from the project source (for its ports and to_xml)."""
    import importlib

    spec = MODELS[model]
    base = getattr(importlib.import_module(spec.module), spec.cls)
    cls = type(model, (base,), {"n_modes": int(n_modes), "fmu_guid": ""})
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-native-") as tmp:
        return cls(instance_name="pipe-cosim-native-build", resources=tmp)


def variable_names(models, n_modes: int) -> set[str]:
    """The variable names of the Python FMUs of ``models`` (None: all), whose ports the native FMUs share."""
    return {p.name for m in (models or MODELS) for p in python_slave(m, n_modes).ports}


def _value_text(port, value) -> str:
    if port.type == "Enumeration":
        return f"{value} ({port.enumeration.items[value - 1]})"
    if port.type == "Boolean":
        return "true" if value else "false"
    unit = f" {port.unit}" if port.unit else ""
    return f"{value!r}{unit}"


def native_ports(model: str, n_modes: int = 3, settings: dict | None = None):
    """(slave, ports, fixed names) for the native build: the Python FMU's ports with the --set values as
    starts, and the build-time parameters marked (``port.only_start``) and described as such."""
    from fmu_plant.parameters import PlantParameters

    slave = python_slave(model, n_modes)
    ports = slave.ports
    by_name = {p.name: p for p in ports}
    settings = dict(settings or {})
    for name, value in settings.items():
        port = by_name.get(name)
        if port is None or port.causality != "parameter":
            accepted = ", ".join(p.name for p in ports if p.causality == "parameter")
            raise NativeBuildError(f"--set {name}: {model} has no parameter {name!r}; accepted: {accepted}")
        if port.type == "Enumeration" and isinstance(value, str):
            if value not in port.enumeration.items:
                raise NativeBuildError(f"--set {name}={value} is not accepted; accepted: "
                                       + ", ".join(port.enumeration.items))
            value = port.enumeration.items.index(value) + 1
        try:
            value = slave.check_value(port, value)
        except ValueError as exc:
            raise NativeBuildError(f"--set {name}: {exc}") from None
        port.start = value
        slave._values[name] = value
    if model != "PassiveController":  # the whole physical parameter set must be valid (r_in < r_out, ...)
        from fmu_plant.fmi.plant import ENUMERATIONS

        physical = {p.name: slave._values[p.name] for p in ports if p.name in PlantParameters.__dataclass_fields__}
        physical = {k: (ENUMERATIONS[k].items[int(v) - 1] if k in ENUMERATIONS else v) for k, v in physical.items()}
        try:
            PlantParameters().replace(**physical)
        except ValueError as exc:
            raise NativeBuildError(f"--set: {exc}") from None
    runtime = PLANT_RUNTIME if model == "RotatingPipe" else CONTROLLER_RUNTIME
    fixed = []
    for p in ports:
        p.only_start = False
        p.accepted = p.range_text()
        if p.causality == "parameter" and p.name in PlantParameters.__dataclass_fields__ and p.name not in runtime:
            fixed.append(p.name)
            p.only_start = True
            text = _value_text(p, p.start)
            if p.type == "Real":
                p.low = p.high = float(p.start)
                p.low_open = p.high_open = False
            p.accepted = (f"{text} only (compiled into this native FMU; pipe-cosim build --native --set "
                          f"{p.name}=VALUE builds another)")
            p.description = (f"{p.description.split('; accepted:')[0]}; compiled into this native FMU: only {text} is "
                             f"accepted (pipe-cosim build --native --set {p.name}=VALUE builds another)")
    code = by_name.get("fmu_code")
    if code is not None:
        code.start = f"pipe-cosim {PROJECT_VERSION} native C"
        code.description = "Identifies the FMU's code: pipe-cosim version, native C build"
        slave._values["fmu_code"] = code.start
    return slave, ports, fixed


# ---------------------------------------------------------------------------------------------------
# generated C
def _c_string(text: str) -> str:
    out = []
    for byte in text.encode():
        char = chr(byte)
        out.append(char if 32 <= byte < 127 and char not in '"\\?' else f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _c_double(x) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise NativeBuildError(f"cannot compile the non-finite number {x!r} into a native FMU")
    return repr(x)


_TYPES = {"Real": "FMU_REAL", "Integer": "FMU_INTEGER", "Enumeration": "FMU_ENUMERATION", "Boolean": "FMU_BOOLEAN",
          "String": "FMU_STRING"}


def _identifier(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name).strip("_")


def variable_table(ports) -> str:
    """C source of VARIABLES[] and the VR_* macros/arrays for a port list (value reference = index)."""
    lines = ["static const fmu_variable VARIABLES[] = {"]
    for k, p in enumerate(ports):
        if p.value_reference != k:
            raise NativeBuildError(f"variable {p.name!r} has value reference {p.value_reference}, expected {k}")
        numeric = p.type != "String"
        start = (1.0 if p.start else 0.0) if p.type == "Boolean" else (float(p.start) if numeric and p.start is not None
                                                                     else 0.0)
        fields = [
            f".name = {_c_string(p.name)}", f".type = {_TYPES[p.type]}",
            f".causality = FMU_{p.causality.upper()}", f".variability = FMU_{p.variability.upper()}",
            f".unit = {_c_string(p.unit) if p.unit else 'NULL'}", f".start = {_c_double(start)}",
            f".start_string = {_c_string(str(p.start)) if p.type == 'String' else 'NULL'}",
            f".has_low = {int(p.low is not None)}", f".low_open = {int(bool(p.low_open))}",
            f".has_high = {int(p.high is not None)}", f".high_open = {int(bool(p.high_open))}",
            f".low = {_c_double(p.low) if p.low is not None else '0.0'}",
            f".high = {_c_double(p.high) if p.high is not None else '0.0'}",
            f".n_items = {len(p.enumeration.items) if p.enumeration else 0}",
            f".only_start = {int(getattr(p, 'only_start', False))}",
            f".accepted = {_c_string(getattr(p, 'accepted', p.range_text()))}",
        ]
        lines.append("    {" + ", ".join(fields) + "},")
    lines.append("};")
    lines.append(f"#define N_VARIABLES {len(ports)}")
    arrays: dict[str, list[tuple[int, int]]] = {}
    for k, p in enumerate(ports):
        m = re.fullmatch(r"(.+)\[(\d+)\]", p.name)
        if m:
            arrays.setdefault(m.group(1), []).append((int(m.group(2)), k))
        lines.append(f"#define VR_{_identifier(p.name)} {k}")
    for prefix, items in arrays.items():
        items.sort()
        if [i for i, _ in items] != list(range(1, len(items) + 1)):
            raise NativeBuildError(f"the variables {prefix}[...] are not numbered 1..{len(items)}")
        lines.append(f"static const size_t VR_{_identifier(prefix)}[{len(items)}] = "
                     "{" + ", ".join(str(k) for _, k in items) + "};")
    return "\n".join(lines)


def _matrix(name: str, a) -> str:
    rows = ["{" + ", ".join(_c_double(x) for x in row) + "}" for row in a]
    return f"static const double {name}[{len(a)}][{len(a[0])}] = {{\n    " + ",\n    ".join(rows) + "\n};"


def model_config(model: str, slave, ports, guid: str, n_modes: int) -> str:
    """model_config.h of one native FMU."""
    from fmu_plant.model import PipeModel

    parts = [f"/* model_config.h of the native {model} FMU, generated by pipe-cosim build --native. */",
             "#ifndef PIPECOSIM_MODEL_CONFIG_H", "#define PIPECOSIM_MODEL_CONFIG_H", '#include "fmu_model.h"',
             f"#define MODEL_IDENTIFIER {_c_string(model)}", f"#define MODEL_GUID {_c_string(guid)}",
             f"#define N_MODES {int(n_modes)}", f"#define N_CHANNELS {PipeModel.N_CHANNELS}",
             variable_table(ports)]
    if model in ("AdaptiveRobustController", "PDController"):
        import numpy as np

        from fmu_controller.laws import nominal_actuator_matrix
        from fmu_plant.fmi.plant import plant_parameters

        # the Python FMU's K_pea from the (built) nominal parameters, in its basis, for either piezo_stiffness
        params = plant_parameters(slave._values, slave.nominal)
        parts.append("#define HAS_K_PINV 1")
        for stiff in (False, True):
            K = nominal_actuator_matrix(params.replace(piezo_stiffness=stiff), slave.n_modes, slave.basis)
            parts.append(_matrix(f"K_PINV_{'STIFF' if stiff else 'BARE'}", np.linalg.pinv(K).tolist()))
    if model in ("AdaptiveRobustController", "SensorController"):
        from harness.packaging.native_controller import controller_data

        parts.append(controller_data(slave, observer=model == "SensorController"))
    if model == "RotatingPipe":
        from harness.packaging.native_plant import plant_config

        parts.append(plant_config(slave, ports, n_modes))
    parts.append("#endif")
    return "\n".join(parts) + "\n"


# ---------------------------------------------------------------------------------------------------
def model_sources(model: str, source_root: Path) -> list[Path]:
    files = [source_root / f for f in COMMON_SOURCES + MODEL_SOURCES[model]]
    if model == "RotatingPipe":
        from harness.packaging.native_plant import kernel_sources

        files += kernel_sources(source_root)
    return files


def _headers(source_root: Path) -> list[Path]:
    return sorted(h for d in INCLUDE_DIRS for h in (source_root / d).glob("*.h"))


def build_native_fmu(model: str, out_dir, n_modes: int = 3, settings: dict | None = None, compiler: str | None = None,
                     source_root: Path | None = None, win64_compiler: str | None = None, win64: bool = True,
                     cache_objects: bool = False) -> Path:
    """Build one native FMU into out_dir/<model>.fmu and return its path (``win64=False``: the linux64 binary only,
    no mingw-w64 cross-build; e.g. a sweep's plant variant, which runs on this machine; ``cache_objects``: see
    ``compile_binary``)."""
    if model not in MODELS:
        raise NativeBuildError(f"model {model!r} is not accepted; accepted: {', '.join(MODELS)}")
    cc = find_compiler(compiler)
    source_root = Path(source_root or default_source_root())
    slave, ports, fixed = native_ports(model, n_modes, settings)
    sources = model_sources(model, source_root)
    headers = _headers(source_root)
    digest = hashlib.sha256(f"{model}|n={n_modes}|native|v1".encode())
    for f in sorted(set(sources + headers)):
        digest.update(f.relative_to(source_root).as_posix().encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
    for p in ports:
        digest.update(f"{p.name}={p.start!r}|{p.description}".encode())
    tag = digest.hexdigest()[:12]
    guid = str(uuid.uuid5(uuid.NAMESPACE_URL, f"https://pipe-cosim/native-fmu/{model}/{tag}"))
    config = model_config(model, slave, ports, guid, n_modes)
    runtime = [p.name for p in ports if p.causality == "parameter" and p.name not in fixed]

    options = {"needsExecutionTool": False, "canHandleVariableCommunicationStepSize": True,
               "canInterpolateInputs": False, "canBeInstantiatedOnlyOncePerProcess": False,
               "canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
    slave.guid = guid
    xml = slave.to_xml(options)
    extend_model_description(xml, ports, f"{type(slave).description} (native C build)")
    for sv, p in zip(xml.find("ModelVariables"), ports):  # pythonfmu wrote the descriptions registered at start
        sv.set("description", p.description)
    xml.set("generationTool", f"pipe-cosim {PROJECT_VERSION} build --native (C, {Path(cc).name})")
    xml.set("author", AUTHOR)
    files = ET.SubElement(xml.find("CoSimulation"), "SourceFiles")  # tools that compile FMUs (FMPy) find them
    for f in sources + (["plant_data.c"] if model == "RotatingPipe" else []):
        ET.SubElement(files, "File", name=Path(f).name)
    ET.indent(xml)
    md = ET.tostring(xml, encoding="UTF-8", xml_declaration=True)
    doc = documentation_page(model, slave, ports, n_modes, tag, guid, None,
                             native={"fixed": fixed, "runtime": runtime, "sources": [f.name for f in sources]})

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-native-") as tmp:
        gen = Path(tmp) / "generated"
        gen.mkdir()
        (gen / "model_config.h").write_text(config)
        generated = [gen / "model_config.h"]
        if model == "RotatingPipe":
            from harness.packaging.native_plant import plant_data_sources

            data = plant_data_sources(slave, ports, n_modes, gen)
            sources = sources + data
            generated += data + [gen / "plant_data.h"]
        includes = [gen, *[source_root / d for d in INCLUDE_DIRS], fmi_include()]
        win_cc = (win64_compiler or shutil.which("x86_64-w64-mingw32-gcc")) if win64 else None
        binaries = platform_binaries(model, sources, includes, Path(tmp), cc, win_cc, cache_objects=cache_objects)
        return write_fmu_archive(
            out_dir / f"{model}.fmu", md, doc, binaries, sources + headers + generated,
            ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
            f"C sources of the native {model} FMU (pipe-cosim {PROJECT_VERSION}). Rebuild the binary with\n"
            f"  cc -O2 -std=c99 -shared -fPIC -I. {' '.join(f.name for f in sources)} -o {model}.so -lm\n"
            "model_config.h is generated by pipe-cosim build --native (variable table and model data).\n")


def platform_binaries(model: str, sources, includes, tmp: Path, cc: str, win_cc: str | None,
                      dirs: tuple[str, str] = ("linux64", "win64"), cache_objects: bool = False) -> dict[str, Path]:
    """{archive path: compiled file} of an FMU's binaries: the linux64 shared library and, with a mingw-w64
    compiler ``win_cc``, the win64 DLL, compiled into ``tmp``; ``dirs``: the folder names under binaries/ of the
    two platforms in the FMU's FMI version (2.0: linux64, win64; 3.0: x86_64-linux, x86_64-windows)."""
    out = {f"binaries/{dirs[0]}/{model}.so": compile_binary(sources, includes, tmp / f"{model}.so", cc,
                                                             cache_objects=cache_objects)}
    if win_cc:
        out[f"binaries/{dirs[1]}/{model}.dll"] = compile_binary(sources, includes, tmp / f"{model}.dll", win_cc,
                                                                target="win64", cache_objects=cache_objects)
    return out


def report_built(paths, validate, label: str, n_modes: int) -> int:
    """``pipe-cosim build``'s line per built FMU (size, n, ``label``, the platforms of its binaries) and
    ``validate(path)``'s problems under it; 1 if any FMU has a problem, else 0."""
    status = 0
    for path in paths:
        problems = validate(path)
        binaries = sorted(n.split("/")[1] for n in zipfile.ZipFile(path).namelist() if n.startswith("binaries/")
                          and not n.endswith("/"))
        print(f"{path}  ({path.stat().st_size // 1024} KiB, n = {n_modes}, {label}: {', '.join(binaries)}): "
              + ("validate_fmu: no problems" if not problems else f"validate_fmu: {len(problems)} problem(s)"))
        for p in problems:
            print(f"    {p}")
            status = 1
    return status


def write_fmu_archive(target: Path, model_description: str, documentation: str, binaries: dict, sources,
                      fmi_headers, readme: str) -> Path:
    """The FMU zip of a native build (FMI 2.0 or 3.0): model description, documentation page, ``binaries``
    (archive name -> file), the C ``sources`` and the standard's ``fmi_headers`` under sources/ with ``readme``;
    written beside ``target`` and moved into place, so a failed build never leaves half an FMU."""
    part = target.with_name(f".{target.name}.part")
    with zipfile.ZipFile(part, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", model_description)
        z.writestr("documentation/index.html", documentation)
        for name, path in binaries.items():
            z.write(path, name)
        for f in sorted(set(sources)):
            z.write(f, f"sources/{f.name}")
        fmi = fmi_include()
        for h in fmi_headers:
            z.write(fmi / h, f"sources/{h}")
        z.writestr("sources/README.txt", readme)
    os.replace(part, target)
    return target


def build_native_fmus(out_dir="dist/native", n_modes: int = 3, models=None, settings: dict | None = None,
                      compiler: str | None = None, win64: bool = True, cache_objects: bool = False) -> list[Path]:
    names = list(models or MODELS)
    settings = dict(settings or {})
    known = set()
    for model in names:
        known |= {p.name for p in python_slave(model, n_modes).ports if p.causality == "parameter"}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise NativeBuildError(f"--set {unknown[0]}: no FMU of this build has a parameter {unknown[0]!r}; accepted: "
                               + ", ".join(sorted(known)))
    built = []
    for model in names:
        slave = python_slave(model, n_modes)
        mine = {k: v for k, v in settings.items() if k in slave.port}  # --set applies where the name exists
        built.append(build_native_fmu(model, out_dir, n_modes, mine, compiler, win64=win64,
                                      cache_objects=cache_objects))
    return built


def variant_builder(model: str, n_modes: int = 3):
    """The ``build(out_dir, settings, win64)`` of ``variants.ensure_variant`` for ``model``: ``build_native_fmus``
    of that model with the objects that do not depend on the values reused (``compile_binary``)."""
    def build(out_dir, settings: dict, win64: bool):
        return build_native_fmus(out_dir, n_modes, [model], settings=settings, win64=win64, cache_objects=True)
    return build


def parse_settings(texts) -> dict:
    """--set NAME=VALUE list -> {name: value} (numbers as float, true/false, enumeration items as text)."""
    out = {}
    for text in texts or ():
        name, sep, raw = text.partition("=")
        if not sep or not name.strip():
            raise NativeBuildError(f"--set {text!r} is not accepted; accepted: NAME=VALUE")
        raw = raw.strip()
        low = raw.lower()
        if low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = float(raw)
            except ValueError:
                value = raw
        out[name.strip()] = value
    return out


def run_native_build(args, required: bool) -> int:
    """The native part of ``pipe-cosim build`` (``required``: --native was given, so no compiler is an error)."""
    from fmpy.validation import validate_fmu

    from fmu_controller.laws import ControlLawError, default_gains

    out = Path(args.out) / "native"
    if {"AdaptiveRobustController", "PDController"} & set(args.model or MODELS):
        try:  # as the Python build: the gains are tuned per mode count
            default_gains(args.modes)
        except ControlLawError as exc:
            print(f"pipe-cosim build: error: {exc}; the plant and PassiveController build for any n "
                  f"(--model RotatingPipe --model PassiveController)", file=sys.stderr)
            return 2
    try:
        settings = parse_settings(args.set)
        find_compiler(args.cc)
    except NativeBuildError as exc:
        if required or args.set:
            print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
            return 2
        print(f"pipe-cosim build: note: native FMUs not built: {exc}", file=sys.stderr)
        return 0
    try:
        paths = build_native_fmus(out, args.modes, args.model or None, settings, args.cc)
    except BuildError as exc:
        print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
        return 2
    status = report_built(paths, lambda path: validate_fmu(str(path)), "native C", args.modes)
    if {"RotatingPipe", "AdaptiveRobustController"} <= {p.stem for p in paths}:
        from harness.errors import HarnessError
        from harness.packaging.ssp import DEFAULT_SCENARIO, write_ssp

        try:
            ssp = write_ssp(out, fmu_dir=out)
        except HarnessError as exc:  # the FMUs are built; say what failed
            print(f"pipe-cosim build: error: writing the native SSP failed: {exc}", file=sys.stderr)
            return 2
        print(f"{ssp}  ({ssp.stat().st_size // 1024} KiB): SSP 1.0 of the native pair, seed case {DEFAULT_SCENARIO}")
    if not settings:  # the variants the shipped scenarios need
        from harness.packaging.variants import build_variants

        status = max(status, build_variants(out, args, build_native_fmus, validate_fmu, "native C", variable_names(args.model, args.modes)))
    return status
