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
