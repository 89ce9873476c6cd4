"""``pipe-cosim`` command line: one sub-command per job."""
from __future__ import annotations

import argparse
import sys


#: (command, help, module and function that add its arguments)
COMMANDS = (
    ("modes", "eigenvalues of the plant linearised about its spinning equilibrium",
     "fmu_plant.commands", "add_modes_arguments"),
    ("build", "build the plant and controller FMUs (FMI 2.0 co-simulation) into dist/",
     "harness.packaging.build", "add_build_arguments"),
    ("run", "run the seed's scenarios (plant + controller FMUs): CSV, metrics, figures, report",
     "harness.studies.run_options", "add_run_arguments"),
    ("check", "load and exercise FMI 2.0 co-simulation FMUs in child processes: a PASS/FAIL/WARN line per check "
              "(--strict fails warnings)", "harness.check.command", "add_check_arguments"),
    ("sweep", "parameter study on Dask: grid or Monte Carlo over full co-simulations, or --stability-map from the "
              "linearisation", "harness.sweep.command", "add_sweep_arguments"),
)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line parser; with ``command`` only that sub-command's arguments are added (the others are
    listed with their help): adding them imports their modules, and those of modes and sweep import the physics
    and scipy, seconds that ``pipe-cosim run`` would wait for."""
    import importlib

    parser = argparse.ArgumentParser(
        prog="pipe-cosim",
        description="Rotating fluid-conveying pipe with piezo control as FMI 2.0 co-simulation.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, text, module, function in COMMANDS:
        sub_parser = sub.add_parser(name, help=text)
        if command is None or command == name:
            getattr(importlib.import_module(module), function)(sub_parser)
    return parser


def main(argv=None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    command = next((w for w in words if not w.startswith("-")), None)  # the top level has no options but -h
    parser = build_parser(command if command in {c[0] for c in COMMANDS} else None)
    args = parser.parse_args(argv)
    if args.command == "modes":
        from fmu_plant.commands import run_modes

        return run_modes(args)
    if args.command == "build":
        from harness.packaging.command import run_build_command

        return run_build_command(args)
    if args.command == "run":
        from harness.studies.run import run_command

        args.argv = list(sys.argv[1:] if argv is None else argv)
        return run_command(args)
    if args.command == "check":
        from harness.check.command import run_check_command

        return run_check_command(args)
    if args.command == "sweep":
        from harness.sweep.command import run_sweep_command

        args.argv = list(sys.argv[1:] if argv is None else argv)
        return run_sweep_command(args)
    parser.print_help(sys.stderr)
    return 2
