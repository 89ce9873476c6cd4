"""The arguments of ``pipe-cosim run`` (argparse), apart from the run itself (``harness.studies.run``): adding
them to the parser imports nothing heavy."""
from __future__ import annotations

from harness.studies.fmu_choice import CHOICES


def add_run_arguments(parser) -> None:
    parser.add_argument("names", nargs="*", metavar="NAME", help="scenarios to run (default: all); see --list")
    parser.add_argument("--list", action="store_true", help="print the scenario names, one per line, and exit")
    parser.add_argument("--system", default=None, metavar="FILE.ssp",
                        help="run the system of an SSP 1.0 file (e.g. dist/PipeControlSystem.ssp, written by "
                             "pipe-cosim build) instead of scenarios")
    parser.add_argument("--scenarios", default=None, metavar="FILE",
                        help="scenarios file (default: the shipped harness/data/scenarios.json)")
    parser.add_argument("--controller", default=None, metavar="NAME|PATH.fmu",
                        help="controller FMU for the named scenarios: a model name in the FMU folder or a .fmu path")
    parser.add_argument("--plant", default=None, metavar="NAME|PATH.fmu",
                        help="plant FMU for every run (twins included): a model name in the FMU folder or a .fmu "
                             "path, FMI 2.0 or 3.0 (e.g. dist/fmi3/RotatingPipe.fmu)")
    parser.add_argument("--master", default=None, metavar="ALGORITHM",
                        help="master algorithm: jacobi, gauss-seidel or jacobi-delayed (libcosim's fixed-step "
                             "coupling; default: the scenario's, jacobi)")
    parser.add_argument("--step", type=float, default=None, metavar="H", help="communication step in s (default 0.001)")
    parser.add_argument("--stop", type=float, default=None, metavar="T", help="stop time in s (default: the scenario's)")
    parser.add_argument("--set", action="append", metavar="NAME=VALUE",
                        help="set a parameter in every FMU that has it (INSTANCE.NAME=VALUE: in plant or controller "
                             "only); repeatable")
    parser.add_argument("--out", default="results", metavar="DIR", help="output folder (default results/)")
    parser.add_argument("--fmu-dir", default="dist", metavar="DIR",
                        help="folder of the project's FMUs, built there when missing (default dist/)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N",
                        help="scenarios run in N worker processes at a time (default 2; 1: in this process, "
                             "with a progress bar)")
    parser.add_argument("--fmus", choices=CHOICES, default="native",
                        help="the project's FMUs to run on: native (dist/native/, plain C, built when missing; the "
                             "default) or python (dist/); a case the native set cannot run (not ported yet, a "
                             "parameter compiled in at another value, no C compiler) runs on the Python FMUs, said "
                             "on the terminal and in the report")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
