"""``pipe-cosim build``: the Python FMUs into OUT/ (harness/packaging/build.py), then the native FMUs into
OUT/native/ (harness/packaging/native_fmu.py) when a C compiler is found; ``--native`` builds only the native
ones (then a missing compiler is an error), ``--set NAME=VALUE`` applies to them."""
from __future__ import annotations

import sys

from harness.packaging.build import run_build
from harness.packaging.native_fmu import run_native_build


def run_build_command(args) -> int:
    if args.set and not args.native:
        print("pipe-cosim build: error: --set applies to the native FMUs (the Python FMUs take every parameter at "
              "run time); add --native", file=sys.stderr)
        return 2
    if args.native:
        return run_native_build(args, required=True)
    status = run_build(args)
    if status == 2:
        return status
    return max(status, run_native_build(args, required=False))
