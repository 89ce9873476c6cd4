"""The project as users install it (issue 11): a wheel built from the checkout, installed into a fresh venv outside
the checkout, builds the FMUs and runs a scenario; the wheel holds every subpackage and data file; one version
string; a build on a machine without a C compiler says what it left out and what to install."""
from __future__ import annotations

import os
import subprocess
import sys
import venv
import zipfile
from importlib.metadata import version
from pathlib import Path

import pytest
from fmpy import read_model_description

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fmu_common", "fmu_plant", "fmu_controller", "harness")


def _clean_env(**extra) -> dict:
    """The environment of a user's shell: none of our variables, no venv, no PYTHONPATH."""
    env = {k: v for k, v in os.environ.items()
           if not k.startswith(("PYTHON", "PIPECOSIM", "VIRTUAL_ENV", "PYTEST")) and k != "CC"}
    env.update(extra)
    return env


def _source_files() -> tuple[set[str], set[str]]:
    """(packages, data files) of the checkout that a wheel must carry, as paths inside the wheel."""
    packages, data = set(), set()
    for top in PACKAGES:
        for f in (ROOT / top).rglob("*"):
            rel = f.relative_to(ROOT).as_posix()
            if "__pycache__" in rel or not f.is_file():
                continue
            if f.name == "__init__.py":
                packages.add(f.parent.relative_to(ROOT).as_posix())
            elif f.suffix in (".json", ".c", ".h"):
                data.add(rel)
    return packages, data


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out),
                    str(ROOT)], check=True, cwd=out)
    (path,) = out.glob("pipe_cosim-*.whl")
    return path


def test_the_wheel_carries_every_subpackage_and_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    packages, data = _source_files()
    assert {"fmu_plant/fmi", "fmu_common", "harness/cosim", "harness/packaging"} <= packages  # the list is real
    missing = sorted(p for p in packages if f"{p}/__init__.py" not in names) + sorted(d for d in data if d not in names)
    assert not missing, f"not in {wheel.name}: {missing}"
    assert f"pipe_cosim-{version('pipe-cosim')}.dist-info/METADATA" in names


def test_wheel_in_a_fresh_venv_builds_and_runs(wheel, tmp_path):
    """pip install of the wheel (dependencies from the package index) into a venv outside the checkout; then
    `pipe-cosim build` and a short `pipe-cosim run` from a folder that is not the checkout."""
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    bin_dir = env_dir / "bin"
    env = _clean_env(PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    subprocess.run([str(bin_dir / "python"), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(wheel)],
                   check=True, env=env, cwd=tmp_path)
    work = tmp_path / "user"
    work.mkdir()
    build = subprocess.run([str(bin_dir / "pipe-cosim"), "build"], env=env, cwd=work, capture_output=True, text=True)
    assert build.returncode == 0, build.stdout + build.stderr
    plant = work / "dist" / "RotatingPipe.fmu"
    md = read_model_description(str(plant))
    assert md.version == version("pipe-cosim") and md.generationTool.startswith(f"pipe-cosim {version('pipe-cosim')}")
    run = subprocess.run([str(bin_dir / "pipe-cosim"), "run", "appendix-w1-u0.5-ar", "--stop", "0.2", "--no-figures",
                          "--no-progress"], env=env, cwd=work, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert (work / "results" / "appendix-w1-u0.5-ar" / "metrics.json").is_file()
    # the installed code ran, not the checkout's
    where = subprocess.run([str(bin_dir / "python"), "-c", "import harness; print(harness.__file__)"], env=env,
                           cwd=work, capture_output=True, text=True, check=True).stdout
    assert str(env_dir) in where and str(ROOT) not in where


def test_one_version_string():
    """pyproject.toml is the one source: the package metadata, the FMUs' code marker and slave version."""
    import fmu_common
    from fmu_common.slave import GuardedSlave
    from harness.packaging.build import freeze_version
    from harness.packaging.metadata import PROJECT_VERSION

    v = version("pipe-cosim")
    assert fmu_common.VERSION == PROJECT_VERSION == GuardedSlave.version == v
    assert fmu_common.CODE_MARKER == f"pipe-cosim {v}"
    source = (ROOT / "fmu_common" / "__init__.py").read_text()
    frozen = freeze_version(source)
    assert f"VERSION = {v!r}" in frozen and "VERSION = _version()" not in frozen


def _python_only_path(tmp_path) -> str:
    """A PATH with python and nothing else (no cc, no gcc)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "python").symlink_to(sys.executable)
    return str(bin_dir)


def test_build_without_a_compiler_says_what_it_left_out(tmp_path):
    env = _clean_env(PATH=_python_only_path(tmp_path), PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "harness", "build", "--out", str(tmp_path / "dist"),
                           "--model", "PassiveController"], env=env, capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "no C compiler found" in proc.stderr and "apt-get install gcc" in proc.stderr
    fmu = tmp_path / "dist" / "PassiveController.fmu"
    with zipfile.ZipFile(fmu) as z:  # pythonfmu's own binary, not our shim
        assert not any("fmi2_status_shim" in n for n in z.namelist())
        assert "binaries/linux64/PassiveController.so" in z.namelist()


def test_a_named_compiler_that_does_not_exist_is_an_error(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "harness", "build", "--out", str(tmp_path / "dist"),
                           "--model", "PassiveController", "--cc", "/nonexistent/cc"],
                          env=_clean_env(PATH=os.environ["PATH"], PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "'/nonexistent/cc' (from --cc) not found" in proc.stderr and "apt-get install gcc" in proc.stderr
    assert not (tmp_path / "dist" / "PassiveController.fmu").exists()
