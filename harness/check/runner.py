"""The parent side of ``pipe-cosim check``: child processes per FMU, a crashed or hung child costs the
check it was running, and a new child takes the checks still to do. A crash or hang is graded like any other
finding of that check (``catalog.grade``): a failure, except after a call FMI 2.0.4 forbids the importer, whose
answer the standard leaves open (a warning).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from harness.check.catalog import CHECK_IDS, DEFAULT_RTOL, DEFAULT_STEPS, DEFAULT_TIMEOUT, grade
from harness.errors import HarnessError


# ---------------------------------------------------------------------------------------------------
# the parent
@dataclass
class Result:
    id: str
    status: str  # pass, fail, warn, n/a
    detail: str


def _signal_text(returncode: int) -> str:
    if returncode < 0:
        try:
            sig = signal.Signals(-returncode)
            return f"signal {sig.name} ({signal.strsignal(sig) or sig.name})"
        except ValueError:
            return f"signal {-returncode}"
    return f"exit status {returncode}"


def _tail(path: Path, lines: int = 6) -> str:
    """What the dead child printed last; for a crash, faulthandler's message and the innermost frames."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return ""
    fatal = [k for k, line in enumerate(text) if line.startswith("Fatal Python error")]
    if fatal:
        k = fatal[-1]
        frames = [line.strip() for line in text[k + 1:] if line.strip().startswith("File ")]
        return "\n".join([text[k], "most recent call first:"] + frames[:lines - 2])
    return "\n".join(text[-lines:])


def run_checks(path: Path, steps: int = DEFAULT_STEPS, step: float | None = None, rtol: float = DEFAULT_RTOL,
               timeout: float = DEFAULT_TIMEOUT, only=CHECK_IDS, settings: dict | None = None) -> list[Result]:
    """Every check on one FMU, in child processes; a child that dies costs the check it was running."""
    root = str(Path(__file__).resolve().parents[2])  # the directory holding the harness package
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    done: dict[str, Result] = {}
    todo = list(only)
    exit_result = Result("exit", "pass", "the child process ended normally after its checks")
    with tempfile.TemporaryDirectory(prefix="pipe-cosim-check-") as tmp:
        attempt = 0
        while todo:
            attempt += 1
            results = Path(tmp) / f"results{attempt}.jsonl"
            stderr = Path(tmp) / f"stderr{attempt}.txt"
            cmd = [sys.executable, "-m", "harness.check.exerciser", "--child", str(Path(path).resolve()),
                   "--results", str(results),
                   "--only", ",".join(todo), "--steps", str(steps), "--rtol", repr(rtol)]
            if step is not None:
                cmd += ["--step", repr(step)]
            if settings:
                cmd += ["--settings", json.dumps(settings)]
            with open(stderr, "wb") as err:
                proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=env,
                                        cwd=tmp)
                try:
                    returncode = proc.wait(timeout=timeout)
                    timed_out = False
                except subprocess.TimeoutExpired:
                    proc.kill()
                    returncode = proc.wait()
                    timed_out = True
            running, forbidden_made = None, False
            if results.is_file():
                for line in results.read_text(encoding="utf-8").splitlines():
                    try:
                        event = json.loads(line)
                    except ValueError:  # the child died while writing this line
                        continue
                    if event["event"] == "start":
                        running, forbidden_made = event["id"], False
                    elif event["event"] == "forbidden":
                        forbidden_made = True
                    else:
                        done[event["id"]] = Result(event["id"], event["status"], event["detail"])
                        running, forbidden_made = None, False
            todo = [c for c in todo if c not in done]
            if returncode == 0 and not timed_out and not todo:
                break
            if returncode == 0 and not timed_out and todo:
                running = running or todo[0]
            tail = _tail(stderr)
            if timed_out:
                why = f"no answer within {timeout:g} s (--timeout); the FMU process was killed"
            else:
                why = f"the FMU process died with {_signal_text(returncode)}"
            if running is None:
                if todo:  # died before starting a check (loading the model description, importing)
                    running = todo[0]
                else:  # every check reported; the process died at unload or exit
                    exit_result = Result("exit", "fail", f"{why} after the checks (at unload or exit)"
                                         + (f"\n{tail}" if tail else ""))
                    break
            status = grade(running, "error", forbidden_made)
            after = " after the call forbidden to the importer" if status == "warn" else ""
            done[running] = Result(running, status, f"{why} during this check{after}" + (f"\n{tail}" if tail else ""))
            todo = [c for c in todo if c not in done]
    return [done[c] for c in only] + [exit_result]


def fmu_problem(path: Path) -> str | None:
    """Why ``path`` cannot be checked (bad argument), or None."""
    import zipfile

    if not path.is_file():
        return f"{path}: file not found"
    if not zipfile.is_zipfile(path):
        return f"{path}: not an FMU (not a ZIP archive); accepted: an FMI 2.0 co-simulation .fmu"
    from fmpy import read_model_description

    try:
        md = read_model_description(str(path))
    except Exception as exc:
        return f"{path}: not an FMU (no readable modelDescription.xml: {exc})"
    if md.fmiVersion != "2.0" and not md.fmiVersion.startswith("3."):
        return f"{path}: FMI version {md.fmiVersion}; accepted: FMI 2.0 or 3.0 co-simulation FMUs"
    if md.coSimulation is None:
        return f"{path}: not a co-simulation FMU (model exchange only); accepted: FMI 2.0 or 3.0 co-simulation FMUs"
    return None


def parse_settings(texts, paths) -> tuple[dict, list[str]]:
    """--set NAME=VALUE per FMU ({path: {name: value}}), and the problems (unknown names, bad values)."""
    from fmpy import read_model_description

    from harness.cosim.fmi import FMUInstance, read_variables
    from harness.cosim.fmi3 import read_variables3

    def flat(md):  # an FMI 3.0 FMU's arrays as their elements q1[k], as the checks see them
        return read_variables3(md)[0] if md.fmiVersion.startswith("3.") else read_variables(md)

    per_fmu = {path: {} for path in paths}
    problems = []
    variables = {path: flat(read_model_description(str(path))) for path in paths}
    for text in texts:
        name, sep, value = (x.strip() for x in text.partition("="))
        if not sep or not name or not value:
            problems.append(f"--set {text!r} is not accepted; accepted: NAME=VALUE")
            continue
        having = [path for path in paths if name in variables[path]
                  and variables[path][name].causality in ("input", "parameter")
                  and variables[path][name].variability != "constant"]
        if not having:
            problems.append(f"--set {name}: no FMU given has an input or a parameter {name!r}; accepted: the name "
                            "of an input or a fixed or tunable parameter of at least one FMU")
        for path in having:
            converter = FMUInstance.__new__(FMUInstance)  # convert() reads only the variables and the name
            converter.variables, converter.name = variables[path], path.name
            try:
                per_fmu[path][name] = converter.convert(name, value)
            except HarnessError as exc:
                problems.append(f"--set {name}: {exc}")
    return per_fmu, problems


