"""Cost of one co-simulation macro step through FMPy's FMU2Slave, side by side in one run (issue 10, section 3):

- native pair: dist/native RotatingPipe + AdaptiveRobustController (plain C, pipe-cosim build --native);
- trivial pair: two pythonfmu FMUs with the same interface and nothing inside (the plant's 12 outputs q, qd and
  2 inputs v_a; the controller's 12 inputs and 2 outputs), the floor of any pythonfmu FMU pair;
- Python pair: the Python RotatingPipe + AdaptiveRobustController FMUs, the controller's law in compiled C
  (fmu_controller/kernel, bundled by pipe-cosim build);
- Python pair, numpy law: the same two FMUs with ``PIPE_COSIM_LAW_BACKEND=numpy`` while they are instantiated
  (the controller runs the numpy law, the reference: the state before the compiled laws).

All three are wired the same way and stepped by the same loop (a Gauss-Seidel macro step at 1 ms: get the
plant's q, qd, set them in the controller, get v_a, set it in the plant, step both), in turns in one process
(the order rotates every round), for the first seed case (omega = 1 rad/s, U = 0.5 m/s, seed-appendix).
Prints the median time per macro step of each pair over the rounds and the medians of the per-round ratios;
targets: native <= trivial, Python <= 3 x trivial (the default law: one 6x6 solve per step). The controllers'
hub inputs (Omega, Omega_dot) are connected too, as in pipe-cosim run (the trivial pair has none).

    python benchmarks/bench_native_fmus.py [--rounds 5] [--steps 2000]
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import textwrap
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from harness.packaging.build import build_fmus
from harness.packaging.native_fmu import build_native_fmus

N = 3
Q = [f"q1[{k}]" for k in range(1, N + 1)] + [f"q2[{k}]" for k in range(1, N + 1)]
QD = [f"q1_dot[{k}]" for k in range(1, N + 1)] + [f"q2_dot[{k}]" for k in range(1, N + 1)]
VA = ["v_a[1]", "v_a[2]"]

TRIVIAL = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

NAMES = {names!r}
VA = {va!r}


class {cls}(Fmi2Slave):
    """Trivial {role}: the interface of the pipe-cosim {role} and nothing inside."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name in NAMES:
            setattr(self, self._attr(name), 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.{q_causality},
                                        getter=lambda n=name: getattr(self, self._attr(n)),
                                        setter=lambda x, n=name: setattr(self, self._attr(n), x)), nested=False)
        for name in VA:
            setattr(self, self._attr(name), 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.{v_causality},
                                        getter=lambda n=name: getattr(self, self._attr(n)),
                                        setter=lambda x, n=name: setattr(self, self._attr(n), x)), nested=False)

    @staticmethod
    def _attr(name):
        return "v_" + name.replace("[", "_").replace("]", "")

    def do_step(self, current_time, step_size):
        return True
'''


def build_trivial(out: Path) -> dict[str, Path]:
    from pythonfmu.builder import FmuBuilder

    fmus = {}
    for cls, role, qc, vc in (("TrivialPlant", "plant", "output", "input"),
                              ("TrivialController", "controller", "input", "output")):
        script = out / f"{cls}.py"
        script.write_text(textwrap.dedent(TRIVIAL.format(names=Q + QD, va=VA, cls=cls, role=role, q_causality=qc,
                                                         v_causality=vc)))
        fmus[role] = FmuBuilder.build_FMU(script, dest=out)
    return fmus


class Slave:
    def __init__(self, fmu: Path, name: str, parameters: dict | None = None):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        unzip = extract(str(fmu))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for k, v in (parameters or {}).items():
            if isinstance(v, bool):
                self.fmu.setBoolean([self.vr[k]], [v])
            else:
                self.fmu.setReal([self.vr[k]], [float(v)])
        self.fmu.exitInitializationMode()

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def macro_step_cost(plant_fmu, controller_fmu, steps: int, parameters: dict, env: dict | None = None) -> float:
    """Seconds per macro step (the stepping loop alone) for a fresh pair (``env``: set while it initialises)."""
    saved = {k: os.environ.get(k) for k in env or {}}
    os.environ.update(env or {})
    try:
        plant = Slave(plant_fmu, "plant", parameters)
        ctrl = Slave(controller_fmu, "controller")
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    hub = [n for n in ("Omega", "Omega_dot") if n in ctrl.vr and n in plant.vr]  # the default law's hub inputs
    pvr = [plant.vr[n] for n in Q + QD + hub]
    cvr = [ctrl.vr[n] for n in Q + QD + hub]
    pva, cva = [plant.vr[n] for n in VA], [ctrl.vr[n] for n in VA]
    pf, cf = plant.fmu, ctrl.fmu
    h = 1e-3
    t0 = time.perf_counter()
    for k in range(steps):
        cf.setReal(cvr, pf.getReal(pvr))
        pf.setReal(pva, cf.getReal(cva))
        t = k * h
        pf.doStep(t, h)
        cf.doStep(t, h)
    cost = (time.perf_counter() - t0) / steps
    plant.close()
    ctrl.close()
    return cost


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-native-") as tmp:
        tmp = Path(tmp)
        py = {p.stem: p for p in build_fmus(tmp / "python", N, ["RotatingPipe", "AdaptiveRobustController"])}
        nat = {p.stem: p for p in build_native_fmus(tmp / "native", N, ["RotatingPipe", "AdaptiveRobustController"])}
        trivial = build_trivial(tmp)
        seed = {"omega": 1.0, "U": 0.5, "piezo_stiffness": False}
        pairs = {
            "native pair": (nat["RotatingPipe"], nat["AdaptiveRobustController"], seed),
            "trivial pythonfmu pair": (trivial["plant"], trivial["controller"], {}),
            "Python pair": (py["RotatingPipe"], py["AdaptiveRobustController"], seed),
            "Python pair, numpy law": (py["RotatingPipe"], py["AdaptiveRobustController"], seed,
                                       {"PIPE_COSIM_LAW_BACKEND": "numpy"}),
        }
        names = list(pairs)
        costs = {n: [] for n in names}
        ratios = {n: [] for n in names}  # per round: the pairs measured back to back under the same load
        print(f"load average before: {os.getloadavg()[0]:.2f}")
        for r in range(args.rounds):
            order = names[r % len(names):] + names[:r % len(names)]
            for n in order:
                plant, ctrl, params = pairs[n][:3]
                costs[n].append(macro_step_cost(plant, ctrl, args.steps, params, *pairs[n][3:]))
            for n in names:
                ratios[n].append(costs[n][-1] / costs["trivial pythonfmu pair"][-1])
            print(f"round {r + 1}: " + ", ".join(f"{n} {costs[n][-1] * 1e6:.1f} us" for n in names)
                  + "; / trivial: " + ", ".join(f"{n} {ratios[n][-1]:.2f}" for n in names if "trivial" not in n),
                  flush=True)
        print(f"load average after: {os.getloadavg()[0]:.2f}")
        med = {n: statistics.median(c) for n, c in costs.items()}
        print(f"\nmedian per macro step over {args.rounds} rounds of {args.steps} steps (1 ms, FMPy FMU2Slave), and "
              "the median of the per-round ratios:")
        for n in names:
            print(f"  {n:24s} {med[n] * 1e6:8.1f} us   {statistics.median(ratios[n]):6.2f} x trivial")
        for n, target in (("native pair", 1.0), ("Python pair", 3.0)):
            ratio = statistics.median(ratios[n])
            print(f"{n} / trivial = {ratio:.2f} (target <= {target:g}): {'met' if ratio <= target else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
