"""Helpers of the native-FMU tests: one native build per test session, the C host, a clean environment."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import fmpy

from harness.packaging.native_fmu import build_native_fmus

NATIVE_MODELS = ("RotatingPipe", "AdaptiveRobustController", "PDController", "PassiveController", "SensorController")
HOST_SOURCE = Path(__file__).parent / "native" / "fmi2_host.c"
_BUILDS: dict[str, dict[str, Path]] = {}


def native_fmus(tmp_path_factory, models=NATIVE_MODELS) -> dict[str, Path]:
    """The four native FMUs (n = 3, default parameters), built once per test session."""
    if "main" not in _BUILDS:
        out = tmp_path_factory.mktemp("native")
        _BUILDS["main"] = {p.stem: p for p in build_native_fmus(out, 3, models)}
    return _BUILDS["main"]


def compile_host(out_dir: Path, cc: str | None = None, exe: str = "fmi2_host") -> Path:
    cc = cc or shutil.which("cc") or shutil.which("gcc")
    assert cc, "a C compiler (cc or gcc) is needed to build the test importer"
    target = out_dir / exe
    include = Path(fmpy.__file__).parent / "c-code"
    libs = [] if exe.endswith(".exe") else ["-ldl"]
    subprocess.run([cc, "-std=c99", "-O1", f"-I{include}", str(HOST_SOURCE), "-o", str(target), *libs], check=True)
    return target


def clean_env(**extra) -> dict:
    """No Python-related variables at all (what a C tool started from a plain shell has)."""
    keep = {k: os.environ[k] for k in ("HOME", "LANG", "TMPDIR") if k in os.environ}
    return {"PATH": "/usr/local/bin:/usr/bin:/bin", **keep, **extra}
