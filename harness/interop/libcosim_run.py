"""Run an SSP file in OSP libcosim (through the optional ``libcosimpy`` package) and sample plant outputs.

``python -m harness.interop.libcosim_run dist/PipeControlSystem.ssp --stop 1 --json out.json`` loads the SSP with
libcosim's own SSP loader (``CosimExecution.from_ssp_file``: the step of the SSD's ``osp:FixedStepAlgorithm``,
the parameter sets of its ``.ssv`` files), steps it with libcosim's fixed-step algorithm and writes
``{"time": [...], NAME: [...]}`` for the plant's outputs (default ``tip_lateral``, ``tip_axial``) after every
``--every`` steps. Nothing of the harness's master is used; the harness only reads the result. The tests run
this in a subprocess, so that a crash inside libcosim cannot take pytest with it.

libcosimpy calls libcosimc through ``ctypes.CDLL``, which releases the GIL for the duration of each call, so
libcosim's worker threads can enter our pythonfmu FMUs (pythonfmu takes the GIL with ``PyGILState_Ensure``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys


class LibcosimError(RuntimeError):
    """libcosim could not load or step the system; the message carries libcosim's last error."""


def _import():
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
    except ImportError as exc:
        raise LibcosimError(f"libcosimpy is not installed ({exc}); pip install 'libcosimpy>=0.0.6'") from None
    return CosimExecution, CosimObserver, CosimLogLevel, log_output_level


def _last_error() -> str:
    try:
        from libcosimpy._internal import get_last_error_message

        return get_last_error_message()
    except Exception:
        return "(no message)"


def run_libcosim(ssp_path: str, stop_time: float, names=("tip_lateral", "tip_axial"), plant: str = "plant",
                 every: int = 1, log_level: str = "ERROR") -> dict[str, list[float]]:
    """Step the SSP's system in libcosim to ``stop_time``; ``plant``'s ``names`` after every ``every`` steps."""
    CosimExecution, CosimObserver, CosimLogLevel, log_output_level = _import()
    log_output_level(CosimLogLevel[log_level])
    try:
        execution = CosimExecution.from_ssp_file(str(ssp_path))
    except AssertionError:
        raise LibcosimError(f"libcosim cannot load {ssp_path}: {_last_error()}") from None
    slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
    if plant not in slaves:
        raise LibcosimError(f"{ssp_path}: no component {plant!r} in libcosim's execution ({', '.join(slaves)})")
    index = slaves[plant]
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    missing = [n for n in names if n not in refs]
    if missing:
        raise LibcosimError(f"{ssp_path}: component {plant!r} has no variable {missing[0]!r}")
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    vrs = [refs[n] for n in names]
    out: dict[str, list[float]] = {"time": [], **{n: [] for n in names}}
    calls, k = 1, 0
    while k < calls:
        if not execution.step(every):
            raise LibcosimError(f"libcosim: step {k * every + 1} failed: {_last_error()}")
        k += 1
        now_ns = execution.status().current_time
        if k == 1:  # libcosim counts time in ns: the number of sampling intervals to stop_time
            calls = max(1, round(stop_time * 1e9 / now_ns))
        out["time"].append(now_ns * 1e-9)
        for n, value in zip(names, observer.last_real_values(index, vrs)):
            out[n].append(value)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.interop.libcosim_run",
                                     description="Run an SSP file in OSP libcosim (libcosimpy) and write plant "
                                                 "outputs as JSON.")
    parser.add_argument("ssp", help="the SSP file (e.g. dist/PipeControlSystem.ssp)")
    parser.add_argument("--stop", type=float, required=True, metavar="T", help="stop time in s")
    parser.add_argument("--every", type=int, default=1, metavar="N", help="sample every N steps (default 1)")
    parser.add_argument("--plant", default="plant", help="the component sampled (default plant)")
    parser.add_argument("--var", action="append", metavar="NAME",
                        help="variable to sample (repeatable; default tip_lateral and tip_axial)")
    parser.add_argument("--json", default="-", metavar="FILE", help="output file (default: standard output)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.stop) and args.stop > 0) or args.every < 1:
        print("python -m harness.interop.libcosim_run: error: --stop must be a finite number > 0 s and --every an "
              "integer >= 1", file=sys.stderr)
        return 2
    try:
        out = run_libcosim(args.ssp, args.stop, tuple(args.var or ("tip_lateral", "tip_axial")), args.plant,
                           args.every)
    except LibcosimError as exc:
        print(f"python -m harness.interop.libcosim_run: error: {exc}", file=sys.stderr)
        return 1
    text = json.dumps(out)  # floats as repr: exact
    if args.json == "-":
        print(text)
    else:
        with open(args.json, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
