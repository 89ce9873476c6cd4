"""`pipe-cosim check`: our four FMUs pass every runtime check without a warning; a C FMU that answers like the
Reference FMUs (fmi2OK to calls FMI 2.0.4 forbids the importer) passes with warnings and fails only under
--strict; a deliberately broken foreign FMU (plain pythonfmu, no status shim) is reported check by check, a
segfault as a failed check with its signal (a warning after a forbidden call), and the checker itself carries
on; bad arguments exit with status 2."""
from __future__ import annotations

import re
import time
import zipfile
from pathlib import Path

import pytest
from fmu_support import MODELS, built_fmus

from harness.check.catalog import BEYOND, CATALOG, CHECK_IDS, EXIT, FORBIDDEN, LABELS, REQUIRED
from harness.cli import main as cli_main

FAULTY = '''
import ctypes
import math
import os
import random
import time

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Faulty(Fmi2Slave):
    """y integrates u; PIPECOSIM_TEST_FAULT=segfault|nan|random|hang breaks it from the third step of an instance,
    PIPECOSIM_TEST_FAULT=early-segfault at a step before initialization (a call forbidden to the importer)."""
    author = "pipe-cosim tests"
    description = "A deliberately broken FMU for the pipe-cosim check tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 1.0
        self.y = 0.0
        self.count = 0
        self.initialized = False
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.initialized = True

    def do_step(self, current_time, step_size):
        fault = os.environ.get("PIPECOSIM_TEST_FAULT", "")
        self.count += 1
        if fault == "early-segfault" and not self.initialized:
            ctypes.string_at(0)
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

LINE = re.compile(r"^  (PASS|FAIL|WARN|n/a )  (.*)$")
FIXED = "wrong state: fmi2Set* of a fixed parameter after initialization"
OUTPUT = "wrong call: fmi2Set* of an output"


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


def _dahlquist(tmp: Path, *defines: str) -> Path:
    """tests/data/dahlquist compiled with the system C compiler (and ``-D`` ``defines``) into an FMU in ``tmp``."""
    import shutil
    import subprocess

    import fmpy

    src = Path(__file__).parent / "data" / "dahlquist"
    (tmp / "binaries" / "linux64").mkdir(parents=True)
    cc = shutil.which("cc") or shutil.which("gcc")
    assert cc, "a C compiler is needed (pipe-cosim build needs one for the status shim too)"
    subprocess.run([cc, "-O1", "-shared", "-fPIC", f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    *[f"-D{d}" for d in defines],
                    str(src / "dahlquist.c"), "-o", str(tmp / "binaries" / "linux64" / "Dahlquist.so"), "-lm"],
                   check=True)
    fmu = tmp / "Dahlquist.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(src / "modelDescription.xml", "modelDescription.xml")
        z.write(tmp / "binaries" / "linux64" / "Dahlquist.so", "binaries/linux64/Dahlquist.so")
    return fmu


@pytest.fixture(scope="module")
def c_fmu(tmp_path_factory) -> Path:
    """tests/data/dahlquist: a hand-written C FMU (no Python in it) that refuses every forbidden call."""
    return _dahlquist(tmp_path_factory.mktemp("c_fmu"))


@pytest.fixture(scope="module")
def reference_like_fmu(tmp_path_factory) -> Path:
    """The same FMU answering like the Reference FMUs: fmi2OK to fmi2SetReal of k and of x in Step Complete."""
    return _dahlquist(tmp_path_factory.mktemp("reference_like"), "REFERENCE_LIKE")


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


def test_every_check_says_whose_obligation_it_grades():
    for c in CATALOG + (EXIT,):
        assert c.kind in (REQUIRED, FORBIDDEN, BEYOND), c
        assert re.search(r"\b[1-4]\.\d(\.\d)?\b", c.basis), c  # a section of FMI 2.0.4
    forbidden = {c.id for c in CATALOG if c.kind == FORBIDDEN}
    assert forbidden == {c for c in CHECK_IDS if c.startswith("wrong-")} - {"wrong-value-reference", "wrong-past-stop-time"}


def test_our_four_fmus_pass_every_check(fmus, capsys):
    # the controllers see a deflected, moving pipe (inputs held): unsaturated, non-zero outputs; the adaptive one adapts
    status, _, out = check(capsys, *[str(fmus[m]) for m in MODELS], "--set", "q2[1]=1e-4", "--set", "q2_dot[1]=1e-3")
    assert status == 0, out
    marks = [LINE.match(line).group(1).strip() for line in out.splitlines() if LINE.match(line)]
    assert len(marks) == len(MODELS) * (len(CHECK_IDS) + 1), out  # + the process-exit line
    not_applicable = [line for line in out.splitlines() if line.startswith("  n/a")]
    assert marks.count("FAIL") == 0 and marks.count("WARN") == 0, out
    # the only n/a: PassiveController has no fixed parameter; every capability is declared by all four
    assert not_applicable == ["  n/a   wrong state: fmi2Set* of a fixed parameter after initialization "
                              "(no fixed parameter with a start value)"], out
    assert "bit-identical" in out and "fmi2Reset and a normal start worked afterwards" in out
    assert out.count("12 inputs set to their start values or, 2 of them, to the --set values") == 2  # PD, passive
    assert out.count("14 inputs set to their start values or, 2 of them, to the --set values") == 1  # + Omega(_dot)
    assert "while stepping: each returned fmi2Error" in out  # the wrong value reference (FMI 2.0.4 s. 2.1.2)
    assert f"pipe-cosim check: {len(MODELS)} FMU(s): {len(marks) - 1} passed, 0 failed, 0 warnings, 1 n/a; " \
           "exit status 0\n" in out


def test_a_sound_foreign_fmu_without_state_functions(faulty_fmu, capsys, monkeypatch):
    monkeypatch.delenv("PIPECOSIM_TEST_FAULT", raising=False)
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--step", "0.5")
    for label in ("FMI 2.0 call sequence", "fmi2Reset restarts the FMU", "determinism (two fresh instances)",
                  "finite outputs", "variable communication steps"):
        assert lines[label][0] == "PASS", out
    # pythonfmu's defaults: no FMU state functions declared
    assert lines["fmi2GetFMUstate/fmi2SetFMUstate round trip"] == ("n/a", " (not declared: canGetAndSetFMUstate)")
    assert lines["fmi2SerializeFMUstate/fmi2DeSerializeFMUstate into a fresh instance"][0] == "n/a"
    # a plain pythonfmu slave steps before initialization and takes an output: calls forbidden to the importer,
    # so warnings
    forbidden = "; fmi2Error expected (FMI 2.0.4 forbids the importer this call and does not prescribe the answer)"
    assert lines["wrong state: fmi2DoStep before initialization"] == (
        "WARN", ": fmi2DoStep returned fmi2OK" + forbidden), out
    assert lines[OUTPUT] == ("WARN", ": y set to its current value while stepping: fmi2SetReal returned fmi2OK"
                                     + forbidden), out
    # what FMI 2.0.4 (section 2.1.2) requires of it: fmi2Error for a wrong value reference; pythonfmu 0.7.0 says Fatal
    assert lines["wrong call: fmi2Get*/fmi2Set* of a wrong value reference"] == (
        "FAIL", ": valueReference 2 (no variable has it) read: fmi2GetReal returned fmi2Fatal; expected fmi2Error (a "
                "wrong call, not a broken FMU: after fmi2Fatal the instance cannot even be reset)"), out
    # and (section 2.1.6) fmi2Error for a step past a defined stopTime: a plain pythonfmu slave ignores stopTime
    assert lines["wrong call: fmi2DoStep past a defined stopTime"] == (
        "FAIL", ": fmi2DoStep returned fmi2OK; expected fmi2Error"), out
    assert [label for label, (mark, _) in lines.items() if mark == "FAIL"] == [
        "wrong call: fmi2Get*/fmi2Set* of a wrong value reference", "wrong call: fmi2DoStep past a defined stopTime"], out
    assert status == 1 and "Faulty.fmu: 6 passed, 2 failed, 8 warnings, 3 n/a" in out, out


def test_a_foreign_c_fmu_passes_every_check(c_fmu, capsys):
    status, lines, out = check(capsys, str(c_fmu), "--set", "u=0.5")
    assert status == 0, out
    assert all(mark == "PASS" for mark, _ in lines.values()) and len(lines) == len(CHECK_IDS) + 1, out
    assert "k set to its start value" in lines["wrong state: fmi2Set* of a fixed parameter after initialization"][1]
    assert "20 steps of 0.05 s" in lines["FMI 2.0 call sequence"][1]  # the DefaultExperiment's stepSize
    # explicit Euler in sub-steps <= 0.01 s: the variable steps change the result, within the step-size yardstick
    assert "deviation from the uniform run 0 " not in lines["variable communication steps"][1]
    assert "0 failed, 0 warnings, 0 n/a" in out


def test_a_reference_like_fmu_passes_with_warnings_and_fails_under_strict(reference_like_fmu, capsys):
    # fmi2OK to fmi2SetReal of a fixed parameter and of an output while stepping, as the Reference FMUs answer
    status, lines, out = check(capsys, str(reference_like_fmu))
    assert status == 0, out
    assert {label for label, (mark, _) in lines.items() if mark != "PASS"} == {FIXED, OUTPUT}, out
    assert lines[FIXED] == ("WARN", ": k set to its start value: fmi2SetReal returned fmi2OK; fmi2Error expected "
                                    "(FMI 2.0.4 forbids the importer this call and does not prescribe the answer)"), out
    assert lines[OUTPUT][0] == "WARN" and "x set to its current value while stepping" in lines[OUTPUT][1], out
    assert f"Dahlquist.fmu: {len(CHECK_IDS) - 1} passed, 0 failed, 2 warnings, 0 n/a" in out
    assert out.rstrip().endswith(f"{len(CHECK_IDS) - 1} passed, 0 failed, 2 warnings, 0 n/a; exit status 0 "
                                 "(warnings do not fail without --strict)"), out
    status, lines, out = check(capsys, str(reference_like_fmu), "--strict", "--only", "wrong-fixed-parameter",
                               "--only", "wrong-set-output", "--only", "wrong-negative-step")
    assert status == 1, out
    assert [lines[k][0] for k in (FIXED, OUTPUT, "wrong call: fmi2DoStep with a negative step size")] == \
        ["FAIL", "FAIL", "PASS"], out
    assert out.count("(a warning; --strict fails it)") == 2, out
    assert "2 passed, 2 failed (2 warnings, failed by --strict), 0 n/a; exit status 1" in out, out


def test_fmi2warning_from_permitted_calls_is_a_warning(tmp_path, capsys):
    fmu = _dahlquist(tmp_path, "STEP_WARNING")  # every successful fmi2DoStep returns fmi2Warning
    status, lines, out = check(capsys, str(fmu), "--only", "sequence", "--only", "reset")
    assert status == 0, out
    mark, text = lines["FMI 2.0 call sequence"]
    assert mark == "WARN" and "but 60 permitted calls returned fmi2Warning" in text, out  # 3 runs of 20 steps
    assert "every call fmi2OK or fmi2Warning" in text, out
    assert "the first fmi2DoStep ([logStatusWarning, status 1] a test warning after the step)" in text, out
    assert lines["fmi2Reset restarts the FMU"][0] == "PASS", out  # the runs went on and were compared
    assert check(capsys, str(fmu), "--only", "sequence", "--strict")[0] == 1


def test_nan_and_nondeterminism_are_reported(faulty_fmu, capsys, monkeypatch):
    monkeypatch.setenv("PIPECOSIM_TEST_FAULT", "nan")
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--step", "0.5", "--only", "sequence",
                               "--only", "finite")
    assert status == 0  # FMI 2.0.4 does not require finite values: a warning
    assert lines["FMI 2.0 call sequence"][0] == "PASS", out
    assert lines["finite outputs"] == ("WARN", ": y = nan at t = 1.5 s"), out  # 3rd step of 0.5 s from 0
    assert check(capsys, str(faulty_fmu), "--steps", "4", "--step", "0.5", "--only", "finite", "--strict")[0] == 1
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
    assert lines["wrong state: fmi2DoStep before initialization"][0] == "WARN"
    assert "returned fmi2OK" in lines["wrong state: fmi2DoStep before initialization"][1]
    # a crash in the permitted calls fails even a check whose own findings are warnings
    assert lines["finite outputs"][0] == "FAIL" and "SIGSEGV" in lines["finite outputs"][1]
    assert re.search(r"Faulty.fmu: [01] passed, 2 failed, 1 warning, 0 n/a", out), out  # [01]: the exit line


def test_a_crash_at_a_forbidden_call_is_a_warning(faulty_fmu, capsys, monkeypatch):
    monkeypatch.setenv("PIPECOSIM_TEST_FAULT", "early-segfault")  # dies at fmi2DoStep before initialization
    status, lines, out = check(capsys, str(faulty_fmu), "--steps", "4", "--only", "wrong-dostep-instantiated",
                               "--only", "sequence")
    assert status == 0, out
    mark, text = lines["wrong state: fmi2DoStep before initialization"]
    assert mark == "WARN" and "signal SIGSEGV" in text and "after the call forbidden to the importer" in text, out
    assert lines["FMI 2.0 call sequence"][0] == "PASS", out  # a new child ran it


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
