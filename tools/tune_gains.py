"""Tune the default gains of the PD and adaptive-robust laws for one basis and n (docs/control.md, "Gains").

    python tools/tune_gains.py --basis patch --modes 3 [--write]
    python tools/tune_gains.py --basis patch --modes 3 --set piezo_x0=0 --set piezo_length=1 \
        --configurations full --print-parameters      # another layout: gains for the scenario file

Gains act on the plant's generalised coordinates, which depend on the trial functions and their number,
so every (basis, n) the FMUs are built with needs its own set. The procedure is the one the seed-basis
set of ``fmu_controller/data/gains.json`` was found with, made repeatable:

1. Plant. For each of the seed's four cases (omega 1 or 2 rad/s, U 0.5 or 1 m/s) and each configuration
   (default: seed-appendix = no layer stiffness, and full), the model in the requested basis is linearised
   about its spinning equilibrium (exact Jacobians, fmu_plant.analysis.linearize) and sampled with a
   zero-order hold at the communication step h (1 ms): x_(k+1) = A x_k + B v_k + F f_k, x = (q - q_eq, qd).
2. Loop. The law's linear part v = sat(pinv(K_pea) (kp q + kd qd)) with kp = K_D Lambda, kd = K_D (the
   PD law; the adaptive-robust law adds its robust term on top), read at the sampling instants and held
   over the step, as in the co-simulation.
3. Objective. log(RMS of the tip deflection after the spin-up) + log(peak over the run) in the tuning case
   (default seed-appendix, omega 1, U 0.5: the one case of the seed layout in which the patch does not
   saturate in steady state), simulated on a linear spin-up surrogate: the state-space model of step 1 for
   the final hub speed, driven by the hub load f(t) = -R(q_eq, 0, 0; Omega(t), Omega_dot(t)) of the smooth
   spin-up (zero at the end). Unsaturated runs are computed mode by mode with a linear filter; a run whose
   voltage exceeds v_max is simulated step by step with the saturation.
4. Constraints (a penalty): every closed-loop eigenvalue of every linearisation of step 1 has a
   continuous-time real part <= -0.15 1/s (seed-appendix) or <= -0.03 1/s (configurations with layer
   stiffness), or half the passive plant's own largest real part where that is less (in the patch basis the
   first axial mode of full, 462 rad/s, has only -0.0013 1/s), for the gains scaled by 0.01, 0.1, 0.3, 0.6, 1 and 1.3 (saturation lowers the effective
   gain), and with the robust term's gain rho = 0.065 added to K_D (its largest value in a 100 s run).
5. Search. Differential evolution (scipy, fixed seed) over log10 of one axial K_D, one axial Lambda and the
   n lateral K_D and n lateral Lambda entries. The adaptation parameters (gamma, epsilon0, K_epsilon, mu0)
   are taken from an existing set (they act on norms, not on single coordinates).
6. Check. The result is run on the nonlinear plant (harness.studies.monolithic.run_monolithic, Newmark,
   20 s at 1 ms) in the tuning case with PD and adaptive-robust, against the passive run; printed.

``--write`` adds or replaces the set for (basis, n) in fmu_controller/data/gains.json. The search takes a
few minutes on one core (14 min on the loaded 2-core machine for the shipped set; ``--maxiter`` and
``--popsize`` trade it against quality).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import scipy.linalg
import scipy.signal
from scipy.optimize import differential_evolution

from fmu_controller.laws import GAINS_FILE, AdaptiveRobustLaw, PassiveLaw, PDLaw, default_gains
from fmu_plant import PipeModel, PlantParameters
from fmu_plant.analysis import linearize, steady_state
from fmu_plant.basis import resolve_basis
from fmu_plant.hub import hub_motion
from fmu_plant.parameters import parse_assignment

CASES = [(1.0, 0.5), (1.0, 1.0), (2.0, 0.5), (2.0, 1.0)]
CONFIGURATIONS = {"seed-appendix": {"piezo_stiffness": False}, "full": {}}
SCALES = (0.01, 0.1, 0.3, 0.6, 1.0, 1.3)
RHO_MAX = 0.065
STOP, STEP = 20.0, 1e-3


class Linearised:
    """The ZOH-sampled linearisation of one case (step 1 of the module docstring)."""

    def __init__(self, params: PlantParameters, n: int, basis: str, h: float):
        model = PipeModel(params, n, basis)
        self.model, self.h, self.params = model, h, params
        m = model.ndof
        self.q_eq = steady_state(model)
        M, C, K = linearize(model, self.q_eq, None, params.omega)
        Minv = np.linalg.inv(M)
        A = np.zeros((2 * m, 2 * m))
        A[:m, m:] = np.eye(m)
        A[m:, :m] = -Minv @ K
        A[m:, m:] = -Minv @ C
        Bv = np.vstack([np.zeros((m, model.n_channels)), -Minv @ model.K_pea])  # force -K_pea v
        Bf = np.vstack([np.zeros((m, m)), Minv])
        nb = model.n_channels + m
        big = np.zeros((2 * m + nb, 2 * m + nb))
        big[:2 * m, :2 * m] = A * h
        big[:2 * m, 2 * m:] = np.hstack([Bv, Bf]) * h
        E = scipy.linalg.expm(big)
        self.A = E[:2 * m, :2 * m]
        self.Bv = E[:2 * m, 2 * m:2 * m + model.n_channels]
        self.Bf = E[:2 * m, 2 * m + model.n_channels:]
        self.pinv = np.linalg.pinv(model.K_pea)
        self.tip = np.concatenate([np.zeros(n), model.P_tip, np.zeros(m)])  # tip deviation from x
        self.tip_eq = model.tip_lateral(self.q_eq)
        self._forcing = None
        base = -0.03 if params.piezo_stiffness and params.has_piezo else -0.15
        zero = np.zeros(model.ndof)
        self.passive = self.max_real_part(zero, zero)
        self.threshold = max(base, 0.5 * self.passive)  # never more than the plant's own margin can give

    def feedback(self, kp, kd):
        """v = G x + v0 (unsaturated) for q = q_eq + x_q."""
        G = self.pinv @ np.hstack([np.diag(kp), np.diag(kd)])
        return G, self.pinv @ (kp * self.q_eq)

    def max_real_part(self, kp, kd) -> float:
        G, _ = self.feedback(kp, kd)
        z = np.linalg.eigvals(self.A + self.Bv @ G)
        return float(np.max(np.log(np.abs(z)))) / self.h

    def forcing(self) -> np.ndarray:
        """F f_k of the smooth spin-up, k = 0..N-1 (hub load at the step start, held)."""
        if self._forcing is None:
            p, model = self.params, self.model
            zero = np.zeros(model.ndof)
            steps = int(round(STOP / self.h))
            f = np.empty((steps, model.ndof))
            for k in range(steps):
                _, Om, Omd = hub_motion(k * self.h, p.omega, p.t_spinup, p.spinup_profile)
                f[k] = -model.residual(self.q_eq, zero, zero, Om, Omd)
            self._forcing = f @ self.Bf.T
        return self._forcing

    def simulate(self, kp, kd, v_max):
        """Tip deflection series and peak voltage of the sampled loop with saturation at v_max."""
        G, v0 = self.feedback(kp, kd)
        Fk = self.forcing()
        steps = len(Fk)
        x0 = np.concatenate([-self.q_eq, np.zeros(self.model.ndof)])  # at rest: q = 0
        Acl = self.A + self.Bv @ G
        u = Fk + self.Bv @ v0  # constant part of the feedback plus the hub load
        lam, V = np.linalg.eig(Acl)
        if np.max(np.abs(lam)) < 1.0 and np.linalg.cond(V) < 1e10:
            Vi = np.linalg.inv(V)
            z0 = Vi @ x0
            uz = u @ Vi.T  # (steps, dim)
            z = np.empty((steps + 1, len(lam)), complex)
            z[0] = z0
            for i, li in enumerate(lam):  # z_(k+1) = li z_k + u_k, a first-order recursive filter
                z[1:, i] = scipy.signal.lfilter([1.0], [1.0, -li], uz[:, i], zi=[li * z0[i]])[0]
            x = (z @ V.T).real
            v = x @ G.T + v0
            vpeak = float(np.max(np.abs(v)))
            if vpeak <= v_max:
                return x @ self.tip + self.tip_eq, vpeak
        x = x0.copy()  # saturated (or ill-conditioned): step by step
        tips = np.empty(steps + 1)
        vpeak = 0.0
        A, Bv = self.A, self.Bv
        for k in range(steps):
            tips[k] = self.tip @ x
            v = np.clip(G @ x + v0, -v_max, v_max)
            vpeak = max(vpeak, float(np.max(np.abs(v))))
            x = A @ x + Bv @ v + Fk[k]
            if not np.all(np.isfinite(x)) or abs(tips[k]) > 10 * self.params.L:
                return None, vpeak
        tips[steps] = self.tip @ x
        return tips + self.tip_eq, vpeak


def unpack(z, n):
    """log10 parameters -> (K_D, Lambda) 2n-vectors: [axial x n, lateral_1..n]."""
    z = 10.0 ** np.asarray(z)
    K_D = np.concatenate([np.full(n, z[0]), z[2:2 + n]])
    Lam = np.concatenate([np.full(n, z[1]), z[2 + n:2 + 2 * n]])
    return K_D, Lam


def metrics(tips, t_spinup):
    t = np.arange(len(tips)) * STEP
    after = tips[t >= t_spinup]
    return float(np.sqrt(np.mean(after**2))), float(np.max(np.abs(tips)))


def objective(z, n, lins, tuning, v_max, t_spinup):
    K_D, Lam = unpack(z, n)
    worst = -math.inf
    for lin in lins:
        for s in SCALES:
            worst = max(worst, lin.max_real_part(s * K_D * Lam, s * K_D) - lin.threshold)
        worst = max(worst, lin.max_real_part((K_D + RHO_MAX) * Lam, K_D + RHO_MAX) - lin.threshold)
    if worst > 0:
        return 10.0 + 10.0 * min(worst, 100.0)  # infeasible: worse than any feasible cost
    tips, _ = tuning.simulate(K_D * Lam, K_D, v_max)
    if tips is None:
        return 1e3
    rms, peak = metrics(tips, t_spinup)
    return math.log(rms) + math.log(peak)


def nonlinear_check(params, n, basis, gains):
    """Passive, PD and adaptive-robust runs on the nonlinear plant (step 6); returns rows."""
    from harness.studies.monolithic import run_monolithic

    model = PipeModel(params, n, basis)
    ar = gains["adaptive_robust"]
    laws = {"passive": PassiveLaw(model.n_channels),
            "pd": PDLaw(model.K_pea, params.v_max, kp=ar["K_D"] * ar["Lambda"], kd=ar["K_D"]),
            "adaptive_robust": AdaptiveRobustLaw(model.K_pea, params.v_max, **ar)}
    rows = {}
    for name, law in laws.items():
        r = run_monolithic(None, law, stop_time=STOP, step=STEP, model=model)
        rms, peak = metrics(r["tip_lateral"], params.t_spinup)
        rows[name] = (rms, peak, float(np.max(np.abs(r["v_a"]))))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--basis", default="auto", help="trial functions (default auto = patch)")
    parser.add_argument("--modes", type=int, default=3, metavar="N", help="n (default 3)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="plant parameter of the layout (repeatable), e.g. --set piezo_length=1")
    parser.add_argument("--configurations", default="seed-appendix,full",
                        help="comma-separated: seed-appendix, full (default both)")
    parser.add_argument("--tuning-case", default="seed-appendix,1,0.5", metavar="CONFIG,OMEGA,U",
                        help="the case the objective is computed in (default seed-appendix,1,0.5)")
    parser.add_argument("--adaptation-from", default="seed,3", metavar="BASIS,N",
                        help="gains set whose gamma, epsilon0, K_epsilon, mu0 are kept (default seed,3)")
    parser.add_argument("--maxiter", type=int, default=60)
    parser.add_argument("--popsize", type=int, default=10)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--write", action="store_true", help="add/replace the set in gains.json")
    parser.add_argument("--print-parameters", action="store_true",
                        help="print the result as controller_parameters for a scenario file")
    parser.add_argument("--no-check", action="store_true", help="skip the nonlinear check (step 6)")
    args = parser.parse_args(argv)

    basis, n = resolve_basis(args.basis), args.modes
    base = PlantParameters().replace(**dict(parse_assignment(a) for a in args.set))
    configs = [c.strip() for c in args.configurations.split(",") if c.strip()]
    for c in configs:
        if c not in CONFIGURATIONS:
            parser.error(f"--configurations: {c!r} is not accepted; accepted: {', '.join(CONFIGURATIONS)}")
    tc, tom, tu = args.tuning_case.split(",")
    if tc not in configs:
        parser.error(f"--tuning-case: configuration {tc!r} is not among --configurations {configs}")
    t0 = time.perf_counter()
    lins, tuning = [], None
    for c in configs:
        for omega, U in CASES:
            lin = Linearised(base.replace(omega=omega, U=U, **CONFIGURATIONS[c]), n, basis, STEP)
            lins.append(lin)
            if c == tc and omega == float(tom) and U == float(tu):
                tuning = lin
    if tuning is None:
        parser.error(f"--tuning-case {args.tuning_case}: omega, U must be one of the seed cases {CASES}")
    print(f"{len(lins)} linearisations, basis {basis}, n = {n} ({time.perf_counter() - t0:.1f} s)", flush=True)
    v_max = tuning.params.v_max
    t_spin = tuning.params.t_spinup
    bounds = [(-9, -1), (-5, 1)] + [(-4, 6)] * n + [(-3, 6)] * n
    fargs = (n, lins, tuning, v_max, t_spin)
    res = differential_evolution(objective, bounds, args=fargs, maxiter=args.maxiter, popsize=args.popsize,
                                 seed=args.seed, tol=1e-8, polish=False, init="sobol")
    K_D, Lam = unpack(res.x, n)
    print(f"search: cost {res.fun:.4f} after {res.nfev} evaluations ({time.perf_counter() - t0:.0f} s)")
    if res.fun >= 10.0:
        print("tune_gains: error: no gains met the stability constraints", file=sys.stderr)
        return 1
    ab, an = args.adaptation_from.split(",")
    adapt = default_gains(int(an), ab)["adaptive_robust"]
    rnd = lambda a: [float(f"{x:.6g}") for x in a]  # noqa: E731
    entry = {
        "basis": basis, "n_modes": n,
        "layout": {"piezo_x0": base.piezo_x0, "piezo_length": base.piezo_length},
        "procedure": (f"python tools/tune_gains.py --basis {basis} --modes {n}"
                      + "".join(f" --set {a}" for a in args.set)
                      + f" --configurations {','.join(configs)} --tuning-case {args.tuning_case}"
                      + f" --maxiter {args.maxiter} --popsize {args.popsize} --seed {args.seed}"),
        "adaptive_robust": {
            "K_D": {"axial": rnd(K_D[:1])[0], "lateral": rnd(K_D[n:])},
            "Lambda": {"axial": rnd(Lam[:1])[0], "lateral": rnd(Lam[n:])},
            "gamma": rnd(adapt["gamma"]), "epsilon0": float(adapt["epsilon0"]),
            "K_epsilon": float(adapt["K_epsilon"]), "mu0": rnd(adapt["mu0"]),
        },
    }
    KDr = np.concatenate([np.full(n, entry["adaptive_robust"]["K_D"]["axial"]), entry["adaptive_robust"]["K_D"]["lateral"]])
    Lr = np.concatenate([np.full(n, entry["adaptive_robust"]["Lambda"]["axial"]),
                         entry["adaptive_robust"]["Lambda"]["lateral"]])
    kp = KDr * Lr
    entry["pd"] = {"kp": {"axial": float(kp[0]), "lateral": [float(x) for x in kp[n:]]},  # = K_D Lambda exactly
                   "kd": entry["adaptive_robust"]["K_D"]}
    worst = max(lin.max_real_part(kp, KDr) - lin.threshold for lin in lins)
    print(f"largest closed-loop real part above its threshold: {worst:.4f} 1/s (must be <= 0)")
    print(json.dumps({k: entry[k] for k in ("adaptive_robust", "pd")}, indent=1))
    if args.print_parameters:
        cp = {f"K_D[{k + 1}]": float(x) for k, x in enumerate(KDr)}
        cp.update({f"Lambda[{k + 1}]": float(x) for k, x in enumerate(Lr)})
        print("controller_parameters:", json.dumps(cp))
    if not args.no_check:
        ar = {"K_D": KDr, "Lambda": Lr, **{k: adapt[k] for k in ("gamma", "epsilon0", "K_epsilon", "mu0")}}
        rows = nonlinear_check(tuning.params, n, basis, {"adaptive_robust": ar})
        prms, ppeak, _ = rows["passive"]
        entry["measured"] = []
        print(f"nonlinear check, {tc} omega {tom} U {tu}, 20 s at 1 ms:")
        for name, (rms, peak, vp) in rows.items():
            db_r, db_p = 20 * math.log10(prms / rms), 20 * math.log10(ppeak / peak)
            print(f"  {name:16s} RMS {rms * 1e3:8.4f} mm ({db_r:6.2f} dB)  peak {peak * 1e3:8.4f} mm "
                  f"({db_p:6.2f} dB)  peak voltage {vp:6.1f} V")
            entry["measured"].append({"configuration": tc, "omega": float(tom), "U": float(tu), "law": name,
                                      "rms_mm": round(rms * 1e3, 5), "peak_mm": round(peak * 1e3, 5),
                                      "rms_reduction_db": round(db_r, 3), "peak_reduction_db": round(db_p, 3),
                                      "peak_voltage": round(vp, 2)})
    if args.write:
        data = json.loads(GAINS_FILE.read_text())
        data["sets"] = [s for s in data["sets"] if not (s["basis"] == basis and s["n_modes"] == n)] + [entry]
        GAINS_FILE.write_text(json.dumps(data, indent=1) + "\n")
        print(f"written: the set for basis {basis!r}, n = {n} in {GAINS_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
