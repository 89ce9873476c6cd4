"""``pipe-cosim`` command line: one sub-command per job."""
from __future__ import annotations

import argparse
import sys


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pipe-cosim",
        description="Rotating fluid-conveying pipe with piezo control as FMI 2.0 co-simulation.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from fmu_plant.commands import add_modes_arguments

    modes = sub.add_parser("modes", help="eigenvalues of the plant linearised about its spinning equilibrium")
    add_modes_arguments(modes)
    from harness.packaging.build import add_build_arguments

    build = sub.add_parser("build", help="build the plant and controller FMUs (FMI 2.0 co-simulation) into dist/")
    add_build_arguments(build)
    from harness.studies.run import add_run_arguments

    run = sub.add_parser("run", help="run the seed's scenarios (plant + controller FMUs): CSV, metrics, figures, report")
    add_run_arguments(run)
    from harness.check.command import add_check_arguments

    check = sub.add_parser("check", help="load and exercise FMI 2.0 co-simulation FMUs in child processes: "
                                         "a PASS/FAIL/WARN line per check (--strict fails warnings)")
    add_check_arguments(check)
    from harness.sweep.command import add_sweep_arguments

    sweep = sub.add_parser("sweep", help="parameter study on Dask: grid or Monte Carlo over full co-simulations, "
                                         "or --stability-map from the linearisation")
    add_sweep_arguments(sweep)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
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
