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
   code. On Linux the FMU's binary is a small C shim (``harness/packaging/native/fmi2_status_shim.c``, compiled with
   the system C compiler) in front of pythonfmu's library: it turns an error the Python side logs into
   the call's fmi2Error. Without a C compiler, and on win64 (pythonfmu's DLL as is), errors still come
   with their log message but as fmi2Discard (fmi2DoStep) or not at all (fmi2Set*).
3. The model description is pythonfmu's ``to_xml()`` extended with UnitDefinitions, TypeDefinitions
   (enumerations), units and ranges on variables, ModelStructure Outputs/InitialUnknowns with their
   dependencies, exact (repr) start values, the model's description and capability flags, all from the
   same ``Port`` list the slave uses at run time.

The FMU also carries ``resources/requirements.txt`` and ``documentation/index.html`` (ports, parameters,
units, defaults, sources). The plant FMU carries the compiled plant kernel (fmu_plant/kernel, built with
the same C compiler) next to its binding, and the kernel's C sources; it loads the library through ctypes
and falls back to compiling the sources, then to the numpy model, where the library cannot be loaded. The
AdaptiveRobustController and PDController FMUs carry the compiled control laws (fmu_controller/kernel: the
native controllers' C behind a small entry point) with their sources and the same fallbacks to the numpy laws.

The model description and documentation page are in ``description``, the status shim in ``shim``, the
project metadata in ``metadata``.
"""
from __future__ import annotations

import ast
import hashlib
import importlib
import os
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from harness.packaging.compiler import find_compiler
from harness.packaging.description import MODEL_OPTIONS, documentation_page, extend_model_description
from harness.packaging.metadata import BUNDLED_TOPS, PROJECT_VERSION, PYTHON_REQUIREMENT, REQUIREMENTS, BuildError
from harness.packaging.shim import INNER_LIBRARY, StatusShim, compile_status_shim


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
    ModelSpec("SensorController", "fmu_controller.fmu", "SensorControllerSlave",
              ("fmu_common", "fmu_plant", "fmu_controller")),
    ModelSpec("PassiveController", "fmu_controller.fmu", "PassiveControllerSlave",
              ("fmu_common", "fmu_plant", "fmu_controller")),
)}


# ---------------------------------------------------------------------------------------------------
# bundled code
def default_source_root() -> Path:
    """The folder holding the packages fmu_plant, fmu_controller, ...: found without importing fmu_plant (which
    imports scipy, a second that pipe-cosim run's check of stale FMUs would wait for). The packages are installed
    together (one distribution, one checkout), so it is the folder that holds this ``harness`` package when that
    folder has fmu_plant; not whatever ``fmu_plant`` comes first on sys.path (a process that has loaded another
    pythonfmu FMU may have a foreign module of that name there, and spawned workers inherit the path)."""
    import importlib.util

    root = Path(__file__).resolve().parents[2]
    if (root / "fmu_plant" / "__init__.py").is_file():
        return root
    spec = importlib.util.find_spec("fmu_plant")
    if spec is None or spec.origin is None:
        raise ModuleNotFoundError("fmu_plant")
    return Path(spec.origin).resolve().parent.parent


def _pythonfmu_dir() -> Path:
    import pythonfmu

    return Path(pythonfmu.__file__).resolve().parent


#: The C files besides fmu_controller/kernel/ that the compiled laws of the controller FMUs are built from
#: (fmu_controller/kernel/binding.py SOURCES), bundled so that a controller FMU can compile them where it runs.
LAW_SOURCES = ("fmu_controller/native/adaptive_robust.c", "fmu_controller/native/feedforward.h",
               "fmu_controller/native/controller.h", "fmu_controller/native/pd.c", "fmu_common/native/fmu_model.h")
#: The controller FMUs whose laws run compiled (fmu_controller/kernel): the library is bundled into them.
LAW_MODELS = ("AdaptiveRobustController", "PDController")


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
            if (f.suffix == ".py" or (f.suffix == ".json" and f.parent.name == "data")
                    or (f.suffix in (".c", ".h") and f.parent.name == "kernel")):
                files[rel.as_posix()] = f.read_bytes()
    if "fmu_controller" in packages:  # the native controllers' C that the compiled laws are built from
        for rel in LAW_SOURCES:
            files[rel] = (source_root / rel).read_bytes()
    if "fmu_common/__init__.py" in files:  # the FMU reports the version it was built from
        files["fmu_common/__init__.py"] = freeze_version(files["fmu_common/__init__.py"].decode("utf-8")).encode("utf-8")
    pfmu = _pythonfmu_dir()
    for f in sorted(pfmu.glob("*.py")):  # pythonfmu's Python package, as pythonfmu's builder bundles it
        files[f"pythonfmu/{f.name}"] = f.read_bytes()
    return files


def freeze_version(source: str) -> str:
    """``fmu_common/__init__.py`` with ``VERSION`` as the literal version of this build."""
    line = "VERSION = _version()\n"
    if source.count(line) != 1:
        raise BuildError("fmu_common/__init__.py: expected one line 'VERSION = _version()' to write the version into")
    return source.replace(line, f"VERSION = {PROJECT_VERSION!r}  # written by pipe-cosim build\n")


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
ENTRY_TEMPLATE = '''"""pythonfmu entry module of the {model} FMU, generated by `pipe-cosim build` (build {tag}).

pythonfmu imports this module by the name in slavemodule.txt and instantiates the class below; the code
lives in the bundled package {package}, whose unique name keeps it apart from any other FMU's code.
"""
from {package}.fmu_common.slave import keep_namespace
from {package}.{module} import {cls} as Fmi2Slave  # pythonfmu's loader looks for a class derived from Fmi2Slave

keep_namespace(globals())  # pythonfmu 0.7.0 drops a reference to this namespace per instantiation


class {model}(Fmi2Slave):
    n_modes = {n_modes}
    basis = "{basis}"
    fmu_guid = "{guid}"
'''


def _describe(resources: Path, entry: str, model: str, package: str):
    """Instantiate the staged slave in this process: model description and port list (then forget the modules).
    No bytecode is written while it is imported: the staged folder becomes the FMU's resources, and a
    ``__pycache__`` of this interpreter's version has no place in an FMU (nor does $PYTHONDONTWRITEBYTECODE of the
    building shell decide what the FMU holds)."""
    sys.path.insert(0, str(resources))
    dont_write = sys.dont_write_bytecode
    sys.dont_write_bytecode = True
    try:
        module = importlib.import_module(entry)
        instance = getattr(module, model)(instance_name="pipe-cosim-build", resources=str(resources))
        return instance, instance.to_xml(MODEL_OPTIONS)
    finally:
        sys.dont_write_bytecode = dont_write
        sys.path.remove(str(resources))
        for name in [m for m in sys.modules if m == entry or m == package or m.startswith(package + ".")]:
            del sys.modules[name]
        importlib.invalidate_caches()


def build_fmu(model: str, out_dir: Path, n_modes: int = 3, source_root: Path | None = None,
              shim: StatusShim | None = None, kernel: Path | None = None, basis: str = "auto",
              laws: Path | None = None) -> Path:
    """Build one FMU into out_dir/<model>.fmu and return its path (``kernel``: the compiled plant kernel,
    bundled into the plant FMU; ``laws``: the compiled control laws for n_modes, bundled into the controllers
    of ``LAW_MODELS``; ``basis`` resolved: auto -> patch)."""
    spec = MODELS[model]
    basis = _resolved_basis(basis)
    source_root = Path(source_root or default_source_root())
    files = _collect(source_root, spec.packages)
    if kernel is not None and model == "RotatingPipe":
        files[f"fmu_plant/kernel/{kernel.name}"] = kernel.read_bytes()
    if laws is not None and model in LAW_MODELS:
        files[f"fmu_controller/kernel/{laws.name}"] = laws.read_bytes()
    digest = hashlib.sha256(f"{model}|n={n_modes}|basis={basis}|shim={shim is not None}|v1".encode())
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
            model=model, tag=tag, package=package, module=spec.module, cls=spec.cls, n_modes=int(n_modes), basis=basis,
            guid=guid))
        (resources / "slavemodule.txt").write_text(entry)
        (resources / "requirements.txt").write_text(
            f"# Python {PYTHON_REQUIREMENT} with:\n" + "\n".join(REQUIREMENTS) + "\n")

        instance, xml = _describe(resources, entry, model, package)
        if str(instance.guid) != guid:
            raise BuildError("the slave did not take the build's GUID")
        extend_model_description(xml, instance.ports, type(instance).description)
        ET.indent(xml)
        md = ET.tostring(xml, encoding="UTF-8", xml_declaration=True)
        doc = documentation_page(model, instance, instance.ports, n_modes, tag, guid,
                                 shim.runtime if shim else None)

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
                z.write(shim.path, f"binaries/linux64/{model}.so")
                z.write(linux, f"binaries/linux64/{INNER_LIBRARY}")
            elif linux.is_file():
                z.write(linux, f"binaries/linux64/{model}.so")
            win = binaries / "win64" / "pythonfmu-export.dll"
            if win.is_file():
                z.write(win, f"binaries/win64/{model}.dll")
        os.replace(tmp_target, target)
    return target


def _resolved_basis(basis: str) -> str:
    from fmu_plant.basis import BASES, resolve_basis

    try:
        return resolve_basis(basis)
    except ValueError:
        raise BuildError(f"basis {basis!r} is not accepted; accepted: one of {', '.join(BASES)}") from None


def build_fmus(out_dir="dist", n_modes: int = 3, models=None, source_root=None, compiler: str | None = None,
               basis: str = "auto"):
    """Build the FMUs (default: all four) into out_dir for one basis and n; return their paths.

    The plant and the full-state controllers of one call share (basis, n_modes): a consistent set. A
    controller with gains needs a tuned set for them in fmu_controller/data/gains.json (BuildError if not).
    """
    if isinstance(n_modes, bool) or not isinstance(n_modes, int) or not 1 <= n_modes <= 20:
        raise BuildError(f"n_modes = {n_modes!r} is not accepted; accepted: an integer in [1, 20]")
    basis = _resolved_basis(basis)
    names = list(models or MODELS)
    unknown = [m for m in names if m not in MODELS]
    if unknown:
        raise BuildError(f"model {unknown[0]!r} is not accepted; accepted: {', '.join(MODELS)}")
    out_dir = Path(out_dir)
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-shim-") as tmp:
        shim = compile_status_shim(Path(tmp), compiler)
        if set(names) & GAIN_MODELS:
            _check_gains(n_modes, basis)
        kernel = compile_kernel(Path(tmp), compiler) if "RotatingPipe" in names else None
        laws = compile_laws(Path(tmp), n_modes, compiler) if set(names) & set(LAW_MODELS) else None
        return [build_fmu(m, out_dir, n_modes, source_root, shim, kernel, basis, laws) for m in names]


def compile_laws(out_dir: Path, n_modes: int, compiler: str | None = None) -> Path | None:
    """The controllers' compiled laws (fmu_controller/kernel) for n_modes in out_dir, or None with a note if they
    cannot be built (the controller FMUs then compile them where they run, or run the numpy laws)."""
    from fmu_controller.kernel import binding

    cc = find_compiler(compiler)
    if cc is None:
        print("pipe-cosim build: note: no C compiler: the controller FMUs get no compiled laws (they compile the "
              "bundled sources where they run if a compiler is there, else run the numpy laws)", file=sys.stderr)
        return None
    try:
        return binding.compile_library(n_modes, out_dir, cc=cc)
    except binding.LawLibraryUnavailable as exc:
        print(f"pipe-cosim build: note: the controller FMUs get no compiled laws (they will run the numpy laws): "
              f"{exc}", file=sys.stderr)
        return None


def compile_kernel(out_dir: Path, compiler: str | None = None) -> Path | None:
    """The plant kernel compiled into out_dir (fmu_plant/kernel) with the build's compiler (``find_compiler``),
    or None with a note if it cannot be built (the plant FMU then compiles it where it runs, or runs numpy)."""
    from fmu_plant.kernel import binding

    cc = find_compiler(compiler)
    if cc is None:
        print("pipe-cosim build: note: no C compiler: the plant FMU gets no compiled kernel (it compiles the "
              "bundled kernel sources where it runs if a compiler is there, else runs the numpy model)",
              file=sys.stderr)
        return None
    try:
        return binding.compile_library(out_dir, cc=cc)
    except binding.KernelUnavailable as exc:
        print(f"pipe-cosim build: note: the plant FMU gets no compiled kernel (it will run the numpy model): {exc}",
              file=sys.stderr)
        return None


def _validate(path: Path) -> list[str]:
    from fmpy.validation import validate_fmu

    return validate_fmu(str(path))


#: The FMUs whose gains act on the plant's coordinates (they need a tuned set for the build's basis and n).
GAIN_MODELS = {"AdaptiveRobustController", "PDController"}


def _check_gains(n_modes: int, basis: str) -> None:
    from fmu_controller.laws import ControlLawError, default_gains

    try:
        default_gains(n_modes, basis)
    except ControlLawError as exc:
        raise BuildError(f"{exc}; the plant and PassiveController build for any basis and n "
                         f"(--model RotatingPipe --model PassiveController)") from None


def run_build(args) -> int:
    """The ``build`` sub-command."""
    wanted = args.model or list(MODELS)
    try:  # checked before anything is built: the gains are tuned per basis and mode count
        if set(wanted) & GAIN_MODELS:
            _check_gains(args.modes, _resolved_basis(args.basis))
        paths = build_fmus(args.out, args.modes, args.model or None, compiler=args.cc, basis=args.basis)
    except BuildError as exc:
        print(f"pipe-cosim build: error: {exc}", file=sys.stderr)
        return 2
    status = 0
    for path in paths:
        problems = _validate(path)
        print(f"{path}  ({path.stat().st_size // 1024} KiB, basis {_resolved_basis(args.basis)}, n = {args.modes}): "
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
    """``out_dir/PipeControlSystem.ssp`` (harness/packaging/ssp.py) from the RotatingPipe and AdaptiveRobustController
    FMUs just built (``built``: their paths), for the first seed case; None when this build did not make both."""
    names = {Path(p).stem for p in built}
    if not {"RotatingPipe", "AdaptiveRobustController"} <= names:
        return None
    from harness.errors import HarnessError
    from harness.packaging.ssp import write_ssp

    try:
        return write_ssp(out_dir)
    except HarnessError as exc:
        raise BuildError(f"writing the SSP failed: {exc}") from None


def add_build_arguments(parser) -> None:
    parser.add_argument("--modes", type=int, default=3, metavar="N",
                        help="number of trial functions n for each of s and w2, fixed per build (1..20, default 3)")
    from fmu_plant.basis import BASES

    parser.add_argument("--basis", default="auto", choices=BASES, metavar="NAME",
                        help="trial functions of the plant coordinates, fixed per build, shared by the plant and the "
                             "full-state controllers: " + ", ".join(BASES) + " (default auto = patch, converged)")
    parser.add_argument("--out", default="dist", metavar="DIR", help="output directory (default dist/)")
    parser.add_argument("--model", action="append", choices=list(MODELS), metavar="NAME",
                        help="build only this FMU (repeatable): " + ", ".join(MODELS))
    parser.add_argument("--cc", default=None, metavar="CC",
                        help="C compiler for the compiled parts and the native FMUs (default: $CC, else cc or gcc on PATH)")
    parser.add_argument("--native", action="store_true",
                        help="build only the native FMUs (plain C, no Python at run time) into OUT/native/; "
                             "without it they are built after the Python FMUs when a C compiler is found")
    parser.add_argument("--fmi3", action="store_true",
                        help="build only the FMI 3.0 co-simulation FMUs (plain C, arrays, n_modes a structural "
                             "parameter) into OUT/fmi3/; without it they are built after the native ones when a C "
                             "compiler is found (with --native: both)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                        help="with --native: build the native FMUs with this parameter value compiled in "
                             "(geometry, materials, patch) or as the default (repeatable)")
