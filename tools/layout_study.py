"""Static bound of the layers' authority over the steady fluid-Coriolis lag, per patch layout (issue 4, `full`).

    python tools/layout_study.py [--modes 6]

For each layout and each of the seed's four cases (omega 1 or 2 rad/s, U 0.5 or 1 m/s) at the spinning
equilibrium, with the stiff layers modelled (`full`, PZT-5A) and the converged `patch` basis
(docs/model.md section 7):

* lag: the passive steady lateral tip deflection d;
* authority: the change a of the steady tip deflection when the two layers hold -+v_max (the sign that
  opposes the lag), from the nonlinear equilibrium;
* needed: the voltage that cancels the lag, |d| / a * v_max (linear in V);
* bound: the best steady reduction any controller can reach within v_max, 20 log10(|d| / (|d| - a)), or
  "full" where a >= |d| (then the lag can be cancelled, and the reduction is limited by the dynamics and
  the controller, not by the actuator).

Only statics: a necessary condition for the 10 dB target, not a closed-loop result (docs/control.md).
"""
from __future__ import annotations

import argparse
import math

from fmu_plant import PipeModel, PlantParameters
from fmu_plant.analysis import steady_state

CASES = [(1.0, 0.5), (1.0, 1.0), (2.0, 0.5), (2.0, 1.0)]
# (description, piezo_x0 m, piezo_length m, piezo_thickness m, v_max V): PZT-5A at 0.4 kV/mm
LAYOUTS = [
    ("seed layout, 0.4-0.6 m", 0.4, 0.2, 0.5e-3, 200.0),
    ("root, 0-0.2 m", 0.0, 0.2, 0.5e-3, 200.0),
    ("root, 0-0.5 m", 0.0, 0.5, 0.5e-3, 200.0),
    ("full length, 0-1 m", 0.0, 1.0, 0.5e-3, 200.0),
    ("full length, 0.25 mm layers at 100 V", 0.0, 1.0, 0.25e-3, 100.0),
]


def bound(x0, lp, h, v_max, omega, U, n):
    p = PlantParameters(omega=omega, U=U, piezo_x0=x0, piezo_length=lp, piezo_thickness=h, v_max=v_max)
    model = PipeModel(p, n, "patch")
    d = model.tip_lateral(steady_state(model))
    shifts = [model.tip_lateral(steady_state(model, [s * v_max, -s * v_max])) - d for s in (1.0, -1.0)]
    a = max(-math.copysign(1.0, d) * s for s in shifts)  # the shift that opposes the lag
    needed = abs(d) / a * v_max
    db = math.inf if a >= abs(d) else 20 * math.log10(abs(d) / (abs(d) - a))
    return d, a, needed, db


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modes", type=int, default=6, help="patch-basis functions (default 6)")
    args = parser.parse_args(argv)
    print("| layout | case | lag (mm) | authority (mm) | needed (V) | bound (dB) |")
    print("|---|---|---|---|---|---|")
    for name, x0, lp, h, v_max in LAYOUTS:
        for omega, U in CASES:
            d, a, needed, db = bound(x0, lp, h, v_max, omega, U, args.modes)
            shown = "full" if math.isinf(db) else f"{db:.2f}"
            print(f"| {name} | omega {omega:g}, U {U:g} | {d * 1e3:.3f} | {a * 1e3:.3f} | {needed:.0f} | {shown} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
