"""Finding the C compiler that ``pipe-cosim build`` compiles with (the status shim, the plant kernel, the native FMUs).

Order: ``--cc``, then ``$CC``, then ``cc`` and ``gcc`` on PATH. A compiler that was named but does not exist is an
error (the user asked for it); no compiler at all is not: the build then makes what needs none and says what it
left out and what to install (``NO_COMPILER``).

``compile_binary``: the native FMUs' binaries (linux64, win64 with mingw-w64), optionally from object files kept
in a per-user cache (a sweep's plant variants).
"""
from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import subprocess
import uuid
from pathlib import Path

from harness.packaging.metadata import BuildError

#: What to install, for the message of a build without a compiler.
INSTALL_HINT = ("install a C compiler (Debian/Ubuntu: apt-get install gcc; Fedora: dnf install gcc; macOS: "
                "xcode-select --install) or name one with --cc or $CC")
#: What a build without a C compiler leaves out.
NO_COMPILER = ("no C compiler found (cc, gcc): the Python FMUs get pythonfmu's own binary, which reports errors as "
               "fmi2Discard or log messages instead of fmi2Error, and the native FMUs that need no Python are not "
               "built; " + INSTALL_HINT)


def find_compiler(explicit: str | None = None) -> list[str] | None:
    """The compiler command (program and its own arguments, e.g. ``$CC = "gcc -m64"``), or None when there is none."""
    named, source = (explicit, "--cc") if explicit else (os.environ.get("CC"), "$CC")
    if named:
        words = shlex.split(named)
        program = shutil.which(words[0]) if words else None
        if program is None:
            raise BuildError(f"C compiler {named!r} (from {source}) not found; {INSTALL_HINT}")
        return [program, *words[1:]]
    found = shutil.which("cc") or shutil.which("gcc")
    return [found] if found else None


class NativeBuildError(BuildError):
    """A native FMU could not be built (no compiler, a failed compile, a bad --set value)."""


def compile_binary(sources, include_dirs, out: Path, cc: str, target: str = "linux64",
                   cache_objects: bool = False) -> Path:
    """Compile the native FMU binary; NativeBuildError with the compiler's output when that fails.

    ``cache_objects``: compile each source to an object file kept in the per-user cache (``object_cache_dir``),
    keyed by a hash of the compiler, the flags, the source and every header it includes (``_quoted_includes``);
    a source that includes a header generated for this FMU (a folder named ``generated``: the values compiled
    in) is compiled each time. So the FMI API layer and the kernel (about 1.4 s of the plant's 1.7 s) are compiled
    once; one command compiles the rest and links it with them, in the sources' order, with the same compiler and
    flags as the one command below: the same linux64 binary, byte for byte (a win64 DLL carries its link time, so
    no two builds of it are byte-identical). A sweep's plant variants build this way."""
    compile_flags = ["-O2", "-std=c99"]
    link_flags = ["-shared"]
    if target == "linux64":
        compile_flags += ["-fPIC", "-fvisibility=hidden"]
        link_flags += ["-Wl,-z,defs"]
    else:  # win64 (mingw-w64): no libgcc DLLs needed at run time
        link_flags += ["-static-libgcc", "-Wl,--no-undefined"]
    includes = [f"-I{d}" for d in include_dirs]
    if not cache_objects:
        cmd = [cc, *compile_flags, *link_flags, *includes, *map(str, sources), "-o", str(out), "-lm"]
        _run_compiler(cmd)
        return out
    cache = object_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    generated = {Path(d).resolve() for d in include_dirs if Path(d).name == "generated"}
    objects = []
    for src in map(Path, sources):
        files = _quoted_includes(src, [Path(d) for d in include_dirs])
        if any(f.resolve().parent in generated for f in files):  # made for this FMU (the values): compiled below
            objects.append(src)
            continue
        digest = hashlib.sha256("\0".join([_compiler_identity(cc), target, *compile_flags]).encode())
        for f in files:
            digest.update(f.name.encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
        obj = cache / f"{src.stem}-{digest.hexdigest()[:24]}.o"
        if not obj.is_file():
            part = obj.with_name(f".{obj.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.part")
            _run_compiler([cc, *compile_flags, *includes, "-c", str(src), "-o", str(part)])
            os.replace(part, obj)  # two builds compiling the same object at once: either one is the same object
        objects.append(obj)
    # one command compiles the sources of this FMU and links them with the cached objects, in the sources' order
    _run_compiler([cc, *compile_flags, *link_flags, *includes, *map(str, objects), "-o", str(out), "-lm"])
    return out


def _quoted_includes(source: Path, include_dirs: list[Path]) -> list[Path]:
    """``source`` and every header it includes with ``#include "..."``, transitively, found as the compiler finds
    them (the source's folder, then the -I folders); a conditional include counts too (a superset: safe for a
    cache key). System headers (``<...>``) belong to the compiler (its identity is in the key)."""
    import re

    pattern = re.compile(r'^\s*#\s*include\s*"([^"]+)"', re.M)
    seen: dict[Path, None] = {}
    todo = [source]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen[f] = None
        for name in pattern.findall(f.read_text(errors="replace")):
            for d in [f.parent, *include_dirs]:
                candidate = d / name
                if candidate.is_file():
                    todo.append(candidate)
                    break
    return sorted(seen, key=str)


def object_cache_dir() -> Path:
    """Object files of the native builds that reuse them (``compile_binary(cache_objects=True)``): beside the
    kernel's cache, ``$PIPE_COSIM_CACHE`` or ~/.cache/pipe-cosim."""
    from fmu_plant.kernel.binding import cache_dir

    return cache_dir() / "native-objects"


_IDENTITIES: dict[str, str] = {}


def _compiler_identity(cc: str) -> str:
    """The compiler's resolved path and ``--version`` text (another compiler: other objects)."""
    if cc not in _IDENTITIES:
        proc = subprocess.run([cc, "--version"], capture_output=True, text=True)
        _IDENTITIES[cc] = f"{shutil.which(cc) or cc}\n{proc.stdout}"
    return _IDENTITIES[cc]


def _run_compiler(cmd) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"compiling the native FMU failed ({' '.join(cmd)}):\n{proc.stderr}")
    return proc
