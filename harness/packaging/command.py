"""``pipe-cosim build``: the Python FMUs into OUT/ (harness/packaging/build.py), then the native FMUs into
OUT/native/ (harness/packaging/native_fmu.py) and the FMI 3.0 FMUs into OUT/fmi3/ (harness/packaging/fmi3_fmu.py)
when a C compiler is found; ``--native`` builds only the native ones, ``--fmi3`` only the FMI 3.0 ones (then a
missing compiler is an error), ``--set NAME=VALUE`` applies to both. The native and FMI 3.0 FMUs exist in the
default basis only, so ``--basis`` with another basis builds only the Python FMUs (a consistent set)."""
from __future__ import annotations

import sys

from harness.packaging.build import run_build
from harness.packaging.fmi3_fmu import run_fmi3_build
from harness.packaging.native_fmu import run_native_build


def run_build_command(args) -> int:
    fmi3 = getattr(args, "fmi3", False)
    if args.set and not (args.native or fmi3):
        print("pipe-cosim build: error: --set applies to the native FMUs (the Python FMUs take every parameter at "
              "run time); add --native and/or --fmi3", file=sys.stderr)
        return 2
    from fmu_plant.basis import AUTO_BASIS, resolve_basis

    basis = resolve_basis(getattr(args, "basis", "auto"))  # argparse has checked the name
    if (args.native or fmi3) and basis != AUTO_BASIS:
        print(f"pipe-cosim build: error: --basis {basis}: the native and FMI 3.0 FMUs are built in the default basis "
              f"{AUTO_BASIS!r} only; build the Python FMUs with --basis {basis} (without --native/--fmi3)",
              file=sys.stderr)
        return 2
    if args.native or fmi3:
        status = run_native_build(args, required=True) if args.native else 0
        if status == 2 or not fmi3:
            return status
        return max(status, run_fmi3_build(args, required=True))
    status = run_build(args)
    if status == 2:
        return status
    if basis != AUTO_BASIS:  # a consistent set is one basis: no native or FMI 3.0 FMUs in another one
        print(f"pipe-cosim build: note: native and FMI 3.0 FMUs not built: they exist in the default basis "
              f"{AUTO_BASIS!r} only, and this build is for {basis!r}", file=sys.stderr)
        return status
    status = max(status, run_native_build(args, required=False))
    if status == 2:
        return status
    return max(status, run_fmi3_build(args, required=False))
