"""`pipe-cosim check`: our four FMUs pass every runtime check; a deliberately broken foreign FMU (plain
pythonfmu, no status shim) is reported check by check, a segfault as a failed check with its signal, and the
checker itself carries on; bad arguments exit with status 2."""
from __future__ import annotations

import re
import time
import zipfile
from pathlib import Path

import pytest
from fmu_support import MODELS, built_fmus

from harness.check.catalog import CHECK_IDS, LABELS
from harness.cli import main as cli_main

FAULTY = '''
import ctypes
import math
import os
import random
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Faulty(Fmi2Slave):
    """y integrates u; PIPECOSIM_TEST_FAULT=segfault|nan|random|hang breaks it from the third step of an instance."""
    author = "pipe-cosim tests"
    description = "A deliberately broken FMU for the pipe-cosim check tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 1.0
        self.y = 0.0
        self.count = 0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        fault = os.environ.get("PIPECOSIM_TEST_FAULT", "")
        self.count += 1
        if fault == "segfault" and self.count >= 3:
            ctypes.string_at(0)  # reads address 0: SIGSEGV
        if fault == "hang" and self.count >= 3:
            time.sleep(3600)
        if fault == "nan" and self.count >= 3:
            self.y = math.nan
        elif fault == "random":
            self.y = random.random()
        else:
            self.y += self.u * step_size
        return True
'''

LINE = re.compile(r"^  (PASS|FAIL|n/a )  (.*)$")


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


@pytest.fixture(scope="module")
def faulty_fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    tmp = tmp_path_factory.mktemp("faulty")
    script = tmp / "faulty.py"
    script.write_text(FAULTY)
    return FmuBuilder.build_FMU(script, dest=tmp / "out")


@pytest.fixture(scope="module")
def c_fmu(tmp_path_factory) -> Path:
    """tests/data/dahlquist: a hand-written C FMU (no Python in it), compiled with the system C compiler."""
    import shutil
    import subprocess

    import fmpy

    src = Path(__file__).parent / "data" / "dahlquist"
    tmp = tmp_path_factory.mktemp("c_fmu")
    (tmp / "binaries" / "linux64").mkdir(parents=True)
    cc = shutil.which("cc") or shutil.which("gcc")
    assert cc, "a C compiler is needed (pipe-cosim build needs one for the status shim too)"
    subprocess.run([cc, "-O1", "-shared", "-fPIC", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    str(src / "dahlquist.c"), "-o", str(tmp / "binaries" / "linux64" / "Dahlquist.so"), "-lm"],
                   check=True)
    fmu = tmp / "Dahlquist.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(src / "modelDescription.xml", "modelDescription.xml")
        z.write(tmp / "binaries" / "linux64" / "Dahlquist.so", "binaries/linux64/Dahlquist.so")
    return fmu


def check(capsys, *argv) -> tuple[int, dict[str, tuple[str, str]], str]:
    """Run `pipe-cosim check`; (exit status, {label: (mark, text)} of the last FMU, whole output)."""
    status = cli_main(["check", *argv])
    out = capsys.readouterr().out
    lines = {}
    for line in out.splitlines():
        m = LINE.match(line)
        if m:
            label = next(v for v in sorted(LABELS.values(), key=len, reverse=True) if m.group(2).startswith(v))
            lines[label] = (m.group(1).strip(), m.group(2)[len(label):])
    return status, lines, out


def test_our_four_fmus_pass_every_check(fmus, capsys):
    # the controllers see a deflected, moving pipe (inputs held): unsaturated, non-zero outputs; the adaptive one adapts
    status, _, out = check(capsys, *[str(fmus[m]) for m in MODELS], "--set", "q2[1]=1e-4", "--set", "q2_dot[1]=1e-3")
    assert status == 0, out
    marks = [LINE.match(line).group(1).strip() for line in out.splitlines() if LINE.match(line)]
    assert len(marks) == len(MODELS) * (len(CHECK_IDS) + 1), out  # + the process-exit line
    not_applicable = [line for line in out.splitlines() if line.startswith("  n/a")]
    assert marks.count("FAIL") == 0, out
    # the only n/a: PassiveController has no fixed parameter; every capability is declared by all four
    assert not_applicable == ["  n/a   wrong state: fmi2Set* of a fixed parameter after initialization "
                              "(no fixed parameter with a start value)"], out
    assert "bit-identical" in out and "fmi2Reset and a normal start worked afterwards" in out
    assert out.count("12 inputs set to their start values or, 2 of them, to the --set values") == 2  # PD, passive
    assert out.count("14 inputs set to their start values or, 2 of them, to the --set values") == 1  # + Omega(_dot)
    assert f"pipe-cosim check: {len(MODELS)} FMU(s): {len(marks) - 1} passed, 0 failed, 1 n/a" in out


def test_a_sound_foreign_fmu_without_state_functions(faulty_fmu, capsys, monkeypatch):
    monkeypatch.delenv("PIPECOSIM_TEST_FAULT", raising=False)
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--step", "0.5")
    for label in ("FMI 2.0 call sequence", "fmi2Reset restarts the FMU", "determinism (two fresh instances)",
                  "finite outputs", "variable communication steps"):
        assert lines[label][0] == "PASS", out
    # pythonfmu's defaults: no FMU state functions declared
    assert lines["fmi2GetFMUstate/fmi2SetFMUstate round trip"] == ("n/a", " (not declared: canGetAndSetFMUstate)")
    assert lines["fmi2SerializeFMUstate/fmi2DeSerializeFMUstate into a fresh instance"][0] == "n/a"
    # a plain pythonfmu slave steps before initialization: the checker says so
    assert lines["wrong state: fmi2DoStep before initialization"] == (
        "FAIL", ": fmi2DoStep returned fmi2OK; expected fmi2Error"), out
    assert lines["wrong call: fmi2Set* of an output"] == (
        "FAIL", ": y set to its current value while stepping: fmi2SetReal returned fmi2OK; expected fmi2Error"), out
    assert status == 1


def test_a_foreign_c_fmu_passes_every_check(c_fmu, capsys):
    status, lines, out = check(capsys, str(c_fmu), "--set", "u=0.5")
    assert status == 0, out
    assert all(mark == "PASS" for mark, _ in lines.values()) and len(lines) == len(CHECK_IDS) + 1, out
    assert "k set to its start value" in lines["wrong state: fmi2Set* of a fixed parameter after initialization"][1]
    assert "20 steps of 0.05 s" in lines["FMI 2.0 call sequence"][1]  # the DefaultExperiment's stepSize
    # explicit Euler in sub-steps <= 0.01 s: the variable steps change the result, within the step-size yardstick
    assert "deviation from the uniform run 0 " not in lines["variable communication steps"][1]


def test_nan_and_nondeterminism_are_reported(faulty_fmu, capsys, monkeypatch):
    monkeypatch.setenv("PIPECOSIM_TEST_FAULT", "nan")
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--step", "0.5", "--only", "sequence",
                               "--only", "finite")
    assert status == 1
    assert lines["FMI 2.0 call sequence"][0] == "PASS", out
    assert lines["finite outputs"] == ("FAIL", ": y = nan at t = 1.5 s"), out  # 3rd step of 0.5 s from 0
    monkeypatch.setenv("PIPECOSIM_TEST_FAULT", "random")
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--step", "0.5", "--only", "sequence",
                               "--only", "reset",
                               "--only", "determinism")
    assert status == 1
    assert lines["fmi2Reset restarts the FMU"][0] == "FAIL" and "not the first run again" in out, out
    assert lines["determinism (two fresh instances)"][0] == "FAIL", out
    assert "a second fresh instance with the same inputs gives other outputs: differ at t = 0.5 s" in out


def test_a_segfault_fails_the_check_and_the_checker_carries_on(faulty_fmu, capsys, monkeypatch):
    monkeypatch.setenv("PIPECOSIM_TEST_FAULT", "segfault")
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--only", "sequence", "--only",
                               "wrong-dostep-instantiated", "--only", "finite")
    assert status == 1
    mark, text = lines["FMI 2.0 call sequence"]
    assert mark == "FAIL" and "the FMU process died with signal SIGSEGV" in text and "during this check" in text, out
    assert "faulty.py" in out  # the child's Python stack (faulthandler) names the line of the FMU's code
    # the next check ran in a new child process: a plain pythonfmu slave accepts the early step
    assert lines["wrong state: fmi2DoStep before initialization"][0] == "FAIL"
    assert "returned fmi2OK" in lines["wrong state: fmi2DoStep before initialization"][1]
    assert lines["finite outputs"][0] == "FAIL" and "SIGSEGV" in lines["finite outputs"][1]
    assert "Faulty.fmu: 0 passed, 3 failed" in out or "Faulty.fmu: 1 passed, 3 failed" in out, out  # exit line


def test_a_hanging_fmu_is_killed_after_the_timeout(faulty_fmu, capsys, monkeypatch):
    monkeypatch.setenv("PIPECOSIM_TEST_FAULT", "hang")
    started = time.perf_counter()
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--timeout", "3", "--only", "sequence")
    assert status == 1 and time.perf_counter() - started < 60  # killed, not waited for (the FMU sleeps 1 h)
    assert lines["FMI 2.0 call sequence"] == ("FAIL", ": no answer within 3 s (--timeout); the FMU process was killed "
                                                      "during this check"), out


def test_bad_arguments_exit_with_status_2(fmus, tmp_path, capsys):
    assert cli_main(["check", str(tmp_path / "missing.fmu")]) == 2
    assert "missing.fmu: file not found" in capsys.readouterr().err
    text = tmp_path / "text.fmu"
    text.write_text("not a zip")
    assert cli_main(["check", str(text)]) == 2
    assert "not an FMU (not a ZIP archive)" in capsys.readouterr().err
    me_only = tmp_path / "me.fmu"  # our plant's archive with a model description for model exchange only
    with zipfile.ZipFile(fmus["RotatingPipe"]) as src, zipfile.ZipFile(me_only, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb"<CoSimulation [^>]*/>", b'<ModelExchange modelIdentifier="RotatingPipe"/>', data)
            dst.writestr(item, data)
    assert cli_main(["check", str(me_only)]) == 2
    assert "not a co-simulation FMU" in capsys.readouterr().err
    assert cli_main(["check", str(fmus["PassiveController"]), "--steps", "1"]) == 2
    assert "--steps 1 is not accepted; accepted: an integer in [2, 100000]" in capsys.readouterr().err
    assert cli_main(["check", str(fmus["RotatingPipe"]), "--set", "q2[1]=0.1"]) == 2  # an output of the plant
    assert "no FMU given has an input or a parameter 'q2[1]'" in capsys.readouterr().err
    assert cli_main(["check", str(fmus["RotatingPipe"]), "--set", "U=fast"]) == 2
    assert "value 'fast' for RotatingPipe.fmu.U is not accepted; accepted: a number" in capsys.readouterr().err
    assert cli_main(["check", str(fmus["PassiveController"]), "--step", "-1"]) == 2
    assert "--step -1.0 is not accepted" in capsys.readouterr().err
