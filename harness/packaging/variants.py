"""Build variants of the native and FMI 3.0 FMUs, and picking the one whose compiled-in values fit a scenario.

The native FMUs compile in the parameters that change the shape functions or the integrals (geometry, materials,
the patch; harness/packaging/native_fmu.py): each accepts only its built value. ``pipe-cosim build`` therefore
also writes one variant per entry of ``VARIANTS`` into a sub-folder of the same name (``dist/native/layers-1m/``,
``dist/fmi3/layers-1m/``), built with those values as ``--set``; the shipped scenarios need nothing else
(tests/test_native_variants.py checks that every scenario fits the default build or a variant).

``pick_variant(path, parameters)``: for a project FMU ``<dir>/<Model>.fmu`` and the parameter values a scenario
sets, the first of ``<dir>/<Model>.fmu``, ``<dir>/<variant>/<Model>.fmu`` (in name order) whose compiled-in values
all equal the scenario's. The match is read from each FMU's own model description (a compiled-in parameter is a
parameter whose description says "compiled into this native FMU"; its start is the built value), so a variant
built by hand with ``pipe-cosim build --native --set ... --out <dir>/NAME`` is found too (any depth below <dir>).
A Python FMU compiles nothing in and is returned as it is.
"""
from __future__ import annotations

from pathlib import Path

from harness.errors import ScenarioError

#: name -> the --set values of the variant (the layers-1m scenarios: full-length layers)
VARIANTS: dict[str, dict[str, float]] = {"layers-1m": {"piezo_x0": 0.0, "piezo_length": 1.0}}
MARK = "compiled into this native FMU"
_CACHE: dict[tuple[str, float], dict[str, str]] = {}


def compiled_in(path) -> dict[str, str]:
    """{name: start text} of the parameters compiled into an FMU (empty for a Python FMU); cached per file."""
    import zipfile
    from xml.etree import ElementTree as ET

    path = Path(path)
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _CACHE:
        root = ET.fromstring(zipfile.ZipFile(path).read("modelDescription.xml"))
        out = {}
        for v in root.find("ModelVariables"):
            if v.get("causality") == "parameter" and MARK in (v.get("description") or ""):
                start = v.get("start")
                if start is None:  # FMI 2.0: the start is on the type element
                    start = next((c.get("start") for c in v if c.get("start") is not None), None)
                if start is not None:
                    out[v.get("name")] = start
        _CACHE[key] = out
    return _CACHE[key]


def _same(start: str, value) -> bool:
    if start in ("true", "false"):
        return value.lower() == start if isinstance(value, str) else bool(value) == (start == "true")
    try:
        return float(start) == float(value)
    except (TypeError, ValueError):
        return str(value) == start


def mismatches(path, parameters: dict) -> list[tuple[str, object, str]]:
    """(name, scenario value, compiled-in value) of every compiled-in parameter the scenario sets otherwise."""
    fixed = compiled_in(path)
    return [(k, v, fixed[k]) for k, v in parameters.items() if k in fixed and not _same(fixed[k], v)]


def pick_variant(path, parameters: dict) -> Path:
    """The FMU of ``path``'s model whose compiled-in values fit ``parameters`` (module docstring)."""
    path = Path(path)
    wrong = mismatches(path, parameters)
    if not wrong:
        return path
    for candidate in sorted(path.parent.glob(f"**/{path.name}")):  # native variants only (a Python FMU has none)
        if candidate != path and compiled_in(candidate) and not mismatches(candidate, parameters):
            return candidate
    name, value, built = wrong[0]
    flag = "--fmi3" if path.parent.name == "fmi3" else "--native"
    sets = " ".join(f"--set {k}={v}" for k, v, _ in wrong)
    raise ScenarioError(
        f"{name} = {value!r} is compiled into {path} as {built}, and no variant under {path.parent}/ has it; build one "
        f"there with pipe-cosim build {flag} {sets} --out {path.parent}/NAME (or run the Python FMUs)")


def build_variants(out: Path, args, build, validate, label: str, known: set[str]) -> int:
    """``pipe-cosim build``: each of VARIANTS into ``out/<name>/`` with ``build`` (the native or FMI 3.0 builder of
    ``args.model``), each FMU checked by ``validate``; ``known``: the names of the variables of the FMUs built
    (a variant none of whose parameters they have is skipped). Returns the status (0, 1: problems, 2: a failed
    build)."""
    import sys

    from harness.packaging.metadata import BuildError

    status = 0
    for name, values in VARIANTS.items():
        if not set(values) & known:  # e.g. PassiveController alone: nothing of it is compiled in differently
            continue
        try:
            built = build(out / name, args.modes, args.model or None, values, args.cc)
        except BuildError as exc:
            print(f"pipe-cosim build: error: variant {name}: {exc}", file=sys.stderr)
            return 2
        text = ", ".join(f"{k} = {v:g}" for k, v in values.items())
        for path in built:
            problems = validate(str(path))
            print(f"{path}  ({label}, variant {name}: {text}): "
                  + ("validate_fmu: no problems" if not problems else f"validate_fmu: {len(problems)} problem(s)"))
            for p in problems:
                print(f"    {p}")
            status = max(status, 1 if problems else 0)
    return status


# -- variants built on demand (pipe-cosim run's FMUChooser.variant, pipe-cosim sweep's workers) ----------------
def variant_key(model: str, compiled: dict) -> str:
    """The folder name ``<Model>-<hash>`` of the variant of ``model`` built with ``compiled`` (values as floats where
    they are numbers): the same values give the same folder, so a variant is built once and shared by every run
    and sweep point that needs it."""
    import hashlib

    key = (model, tuple(sorted(compiled.items())))
    return f"{model}-{hashlib.sha1(repr(key).encode()).hexdigest()[:10]}"


def variant_path(native_dir, model: str, compiled: dict) -> Path:
    """``<native_dir>/variants/<Model>-<hash>/<Model>.fmu``."""
    return Path(native_dir) / "variants" / variant_key(model, compiled) / f"{model}.fmu"


def ensure_variant(native_dir, model: str, compiled: dict, build, win64: bool = True,
                   fresh_after: float = 0.0) -> tuple[Path, float]:
    """The variant of ``model`` built with ``compiled`` (``variant_path``), built when missing or older than
    ``fresh_after`` (a time stamp: the newest source it is built from); returns (path, seconds spent building, 0
    when it existed). ``win64=False`` builds the linux64 binary only (a sweep's variant runs here). The object files
    of the sources that do not depend on the values (the FMI API layer, the kernel) are compiled once and reused
    (``native_fmu.compile_binary(cache_objects=True)``).

    Safe when several processes want the same variant at once: each builds into a temporary folder beside it and
    moves the finished FMU into place with one atomic ``os.replace``, under a per-variant lock file (``fcntl``; a
    process that waited for the lock finds the winner's FMU and builds nothing). Without the lock (a file system
    that has none), two builds may run, and the second replaces the first by an identical FMU, never half a file.
    ``build(out_dir, settings, win64)`` builds the FMU into ``out_dir`` (``native_fmu.variant_builder(model)``);
    ``BuildError`` when that fails."""
    import os
    import shutil
    import tempfile
    import time

    path = variant_path(native_dir, model, compiled)

    def fresh() -> bool:
        try:
            return path.stat().st_mtime >= fresh_after
        except FileNotFoundError:
            return False

    if fresh():
        return path, 0.0
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = None
    try:
        import fcntl

        lock = open(path.parent.parent / f".{path.parent.name}.lock", "w")
        fcntl.flock(lock, fcntl.LOCK_EX)
    except (ImportError, OSError):
        pass
    try:
        if fresh():  # another process built it while this one waited for the lock
            return path, 0.0
        t0 = time.perf_counter()
        tmp = Path(tempfile.mkdtemp(prefix=f".build-{path.parent.name}-", dir=path.parent.parent))
        try:
            build(tmp, dict(compiled), win64)
            os.replace(tmp / path.name, path)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return path, time.perf_counter() - t0
    finally:
        if lock is not None:
            lock.close()  # releases the lock
