"""The FMI status shim of the Python FMUs' linux64 binary (``native/fmi2_status_shim.c``): the Python
runtime it records and its compilation with the system C compiler.
"""
from __future__ import annotations

import site
import subprocess
from dataclasses import dataclass
import sys
import sysconfig
from pathlib import Path

from harness.packaging.compiler import NO_COMPILER, find_compiler
from harness.packaging.metadata import BuildError

SHIM_SOURCE = Path(__file__).with_name("native") / "fmi2_status_shim.c"
INNER_LIBRARY = "libpythonfmu-export.so"  # INNER_NAME in the shim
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


@dataclass(frozen=True)
class StatusShim:
    """A compiled status shim and the Python runtime it records (found once per build)."""

    path: Path
    runtime: dict[str, str]


def compile_status_shim(work_dir: Path, compiler: str | None = None) -> StatusShim | None:
    """Compile the FMI status shim for linux64; None where that is not possible (reason on stderr)."""
    if not sys.platform.startswith("linux"):
        print("pipe-cosim build: the FMI status shim is built on Linux only; linux64 gets pythonfmu's library",
              file=sys.stderr)
        return None
    cc = find_compiler(compiler)
    if cc is None:
        print(f"pipe-cosim build: warning: {NO_COMPILER}", file=sys.stderr)
        return None
    import fmpy

    include = Path(fmpy.__file__).resolve().parent / "c-code"
    out = work_dir / "fmi2_status_shim.so"
    cmd = [*cc, "-O2", "-std=c99", "-shared", "-fPIC", "-fvisibility=hidden", f"-I{include}"]
    runtime = python_runtime()
    cmd += [f"-D{name}={_c_string(value)}" for name, value in runtime.items()]
    cmd += [str(SHIM_SOURCE), "-o", str(out), "-ldl", "-lpthread"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling the FMI status shim failed ({' '.join(cmd)}):\n{proc.stderr}")
    return StatusShim(out, runtime)


