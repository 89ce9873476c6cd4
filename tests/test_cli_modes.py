"""`pipe-cosim modes` CLI contract."""
import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "harness", "modes", *args], capture_output=True, text=True)


def test_json_contract():
    res = run("--json", "--set", "U=1", "--set", "omega=2")
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    assert set(data) == {"eigenvalues", "frequencies_hz", "kinds", "stable", "equilibrium"}
    ev = data["eigenvalues"]
    assert len(ev) == 6 and all(im >= 0 for _, im in ev)
    assert [im for _, im in ev] == sorted(im for _, im in ev)
    assert data["frequencies_hz"] == pytest.approx([im / (2 * 3.141592653589793) for _, im in ev])
    assert set(data["kinds"]) == {"lateral", "axial"} and data["kinds"][0] == "lateral"
    assert data["stable"] is True
    assert data["equilibrium"]["tip_lateral"] < 0  # lags the rotation (fluid Coriolis load)
    assert data["equilibrium"]["tip_axial"] != 0


def test_modes_option_and_flutter_reported_unstable():
    res = run("--json", "--modes", "6", "--set", "omega=0", "--set", "spinup_profile=constant",
              "--set", "U=40", "--set", "piezo_length=0")
    data = json.loads(res.stdout)
    assert len(data["eigenvalues"]) == 12 and data["stable"] is False


@pytest.mark.parametrize("args, text", [(["--set", "Ux=1"], "Ux"), (["--set", "r_in=0.03"], "r_in"),
                                        (["--set", "U=nan"], "'U'"), (["--modes", "0"], "n_modes")])
def test_bad_input_exits_nonzero_with_message(args, text):
    res = run(*args)
    assert res.returncode != 0 and text in res.stderr and "Traceback" not in res.stderr


def test_human_readable_table():
    res = run("--modes", "2")
    assert res.returncode == 0 and "stable" in res.stdout and "lateral" in res.stdout
