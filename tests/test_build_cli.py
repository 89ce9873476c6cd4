"""`pipe-cosim build` argument errors: clear message and exit status 2, no traceback, nothing built."""
import subprocess
import sys


def test_controllers_without_tuned_gains_for_this_mode_count(tmp_path):
    res = subprocess.run([sys.executable, "-m", "harness", "build", "--modes", "4", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2
    assert "no tuned default gains" in res.stderr and "--model RotatingPipe" in res.stderr
    assert "basis 'patch' with n_modes = 4" in res.stderr and "tools/tune_gains.py" in res.stderr
    assert "Traceback" not in res.stderr
    assert not list(tmp_path.glob("*.fmu"))


def test_unknown_basis(tmp_path):
    res = subprocess.run([sys.executable, "-m", "harness", "build", "--basis", "fourier", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "--basis" in res.stderr and "fourier" in res.stderr
    assert "Traceback" not in res.stderr and not list(tmp_path.glob("*.fmu"))


def test_native_fmus_only_in_the_default_basis(tmp_path):
    res = subprocess.run([sys.executable, "-m", "harness", "build", "--basis", "seed", "--native", "--out",
                          str(tmp_path)], capture_output=True, text=True)
    assert res.returncode == 2 and "--basis seed" in res.stderr and "'patch' only" in res.stderr
    assert "Traceback" not in res.stderr and not list(tmp_path.rglob("*.fmu"))


def test_the_source_root_is_ours_with_a_foreign_fmu_plant_first_on_sys_path(tmp_path):
    """A process that has loaded another pythonfmu FMU may have a foreign module named fmu_plant first on sys.path
    (pythonfmu's builder puts a script's folder there, and spawned workers inherit it): the native builds must
    still find this project's C sources."""
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "fmu_plant").mkdir()
    (tmp_path / "fmu_plant" / "__init__.py").write_text("MARKER = 1\n")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from harness.packaging.build import default_source_root; "
            "print(default_source_root())")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    root = Path(proc.stdout.strip())
    assert root != tmp_path and (root / "fmu_common" / "native" / "fmi2_cosim.c").is_file()
    assert root == Path(__file__).resolve().parent.parent
