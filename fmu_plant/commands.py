"""Command-line front end of the plant analysis (``pipe-cosim modes``); no FMI involved."""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from .analysis import modal_analysis
from .errors import PlantError
from .model import PipeModel
from .parameters import PlantParameters, parse_assignment


def add_modes_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modes", type=int, default=3, metavar="N",
                        help="number of trial functions n for each of s and w2 (1..20, default 3)")
    parser.add_argument("--basis", default="auto", choices=("auto", "seed", "modal", "clamped", "patch"),
                        help="trial-function basis (auto, the default: patch, converged in every configuration; "
                             "seed: Eq. 43 as printed; modal: the same span, well conditioned; clamped: admissible polynomials, best with tip loads; patch: the structure's own "
                             "modes with kinks at the patch edges, best with stiff piezo layers)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="set a plant parameter (repeatable), e.g. --set U=1 --set omega=2")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run_modes(args: argparse.Namespace) -> int:
    try:
        params = PlantParameters().replace(**dict(parse_assignment(a) for a in args.set))
        model = PipeModel(params, args.modes, basis=args.basis)
        result = modal_analysis(model)
    except PlantError as exc:
        print(f"pipe-cosim modes: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result.as_dict()))
        return 0
    p = params
    print(f"Linearisation about the spinning equilibrium connected to rest (omega = {p.omega:g} rad/s, U = {p.U:g} m/s, "
          f"n = {model.n}, basis {model.basis})")
    print(f"equilibrium: tip_lateral = {result.tip_lateral:.6e} m, tip_axial = {result.tip_axial:.6e} m")
    print(f"{'#':>3} {'Re (1/s)':>14} {'Im (rad/s)':>14} {'f (Hz)':>12} {'zeta':>10}  kind")
    for k, (z, kind) in enumerate(zip(result.eigenvalues, result.kinds), 1):
        zeta = -z.real / abs(z) if abs(z) > 0 else 0.0
        print(f"{k:>3} {z.real:>14.6e} {z.imag:>14.6f} {z.imag / (2 * np.pi):>12.6f} {zeta:>10.3e}  {kind}")
    print("stable" if result.stable else "UNSTABLE (an eigenvalue has a positive real part)")
    return 0
