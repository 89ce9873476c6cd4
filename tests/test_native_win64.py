"""The native FMUs' win64 binaries (cross-compiled with mingw-w64 by pipe-cosim build) run under wine.

tests/native/fmi2_host.c, cross-compiled for win64, loads binaries/win64/<Model>.dll with LoadLibrary and runs
300 steps of 1 ms with inputs held; the output trajectory must equal the linux64 binary's in the same host to
1e-12 relative (the same C sources; only libm differs) and the zero step must be refused with fmi2Error.

Needs Debian's mingw-w64 and wine (apt-get install mingw-w64 wine); without them the test is skipped and says
so, and docs/interop.md's win64 row is then untested on that machine.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from native_support import NATIVE_MODELS, clean_env, compile_host

MINGW = shutil.which("x86_64-w64-mingw32-gcc")
WINE = shutil.which("wine")
pytestmark = pytest.mark.skipif(not (MINGW and WINE), reason="win64 check needs mingw-w64 and wine "
                                "(apt-get install mingw-w64 wine)")
from test_native_fmus import HOST_CASES  # noqa: E402

STEPS, H = 300, 1e-3


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    d = tmp_path_factory.mktemp("hosts")
    return compile_host(d), compile_host(d, MINGW, "fmi2_host.exe")


def _run(cmd, env):
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    return [float(line.split()[2]) for line in lines if line.startswith("out ")], lines


@pytest.mark.parametrize("model", NATIVE_MODELS)
def test_win64_binary_under_wine_equals_linux64(native, hosts, tmp_path, model):
    linux_host, win_host = hosts
    fmu = native[model]
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    out, inputs = HOST_CASES[model]
    unzip = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    dll = unzip / "binaries" / "win64" / f"{model}.dll"
    assert dll.is_file(), "pipe-cosim build found mingw-w64 but wrote no win64 binary"
    tail = [md.guid, "file:///unused", str(STEPS), repr(H), str(vr[out])]
    tail += [f"{vr[name]}={value!r}" for name, value in inputs.items()]
    expected, _ = _run([str(linux_host), str(unzip / "binaries" / "linux64" / f"{model}.so"), *tail], clean_env())
    env = clean_env(WINEDEBUG="-all", WINEPREFIX=os.environ.get("WINEPREFIX", str(Path.home() / ".wine")))
    # an absolute Windows path: LoadLibrary searches the host's directory first for a bare relative one
    got, lines = _run([WINE, str(win_host), "Z:" + str(dll).replace("/", "\\"), *tail], env)
    assert len(got) == STEPS and len(expected) == STEPS
    scale = max(1e-300, max(abs(x) for x in expected))
    assert max(abs(a - b) for a, b in zip(got, expected)) <= 1e-12 * scale
    assert "zero step status 3" in lines
