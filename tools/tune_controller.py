"""Tune the default controller's gains for one patch layout, once for all of its cases (issue 12).

    python tools/tune_controller.py --layout seed            # 0.4-0.6 m patch: seed-appendix and full
    python tools/tune_controller.py --layout layers-1m       # full-length layers
    python tools/tune_controller.py --layout layers-1m --simulate   # and check with 20 s nonlinear runs

The law is ``fmu_controller.robust.FeedforwardAdaptiveRobustLaw``. Its feedforward and the integral's
direction come from the nominal model and need no tuning; the search is over the feedback that acts on the
deviation from the quasi-static state and over the integral rate:

    lateral K_D = s_d K_D,base,  lateral K_D Lambda = s_p (K_D Lambda)_base,  k_I

(axial entries as in the base; base = the seed law's gains of gains.json for the seed layout, uniform
gains 1 N s/m and 1 N/m for layers-1m, where the layers act on the whole pipe). For every candidate the
loop is linearised about the spinning equilibrium of each case of the layout (omega 1 or 2 rad/s, U 0.5 or
1 m/s; both plant configurations for the seed layout) and discretised exactly as the simulation runs it: one
Newmark step (average acceleration) of 1 ms with the voltage held, the law's integral and the backward
difference of q_s as discrete states. The robust term's largest gain rho = mu_max[0] is added to K_D as a
second check, and the loop must stay stable with the feedback scaled by 0.3 and 1.3 (saturation lowers the
effective gain; 30 % upward margin). Objective: the largest worst-case decay rate (over cases and both rho) of the modes whose
eigenvector lies mainly in the lateral coordinates or the integral state; the axial modes, which the law
does not act on, are left out. Ties go to the larger k_I. The exact zero-order-hold discretisation of the
continuous plant is printed beside it (it differs from Newmark's only for modes near the Nyquist
frequency).
"""
from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

from fmu_controller.laws import default_gains
from fmu_controller.robust import QuasiStaticModel
from fmu_plant import PipeModel, PlantParameters
from fmu_plant.analysis import linearize, steady_state

CASES = [(1.0, 0.5), (1.0, 1.0), (2.0, 0.5), (2.0, 1.0)]
LAYOUTS = {
    "seed": [dict(piezo_stiffness=False), dict()],
    "layers-1m": [dict(piezo_x0=0.0, piezo_length=1.0)],
}
H = 1e-3
MARGIN_SCALES = (0.3, 1.3)  # the feedback must stay stable scaled by these (saturation lowers the gain)


def base_gains(layout: str, n: int = 3):
    """(K_D, K_D Lambda) 2n-vectors the scales multiply (module docstring)."""
    if layout == "seed":
        g = default_gains(n)["adaptive_robust"]
        return np.array(g["K_D"]), np.array(g["K_D"]) * np.array(g["Lambda"])
    kd = np.array([1e-9] * n + [1.0] * n)
    return kd, np.array([1e-9] * n + [1.0] * n)


def newmark_map(M, C, K, B, h):
    """(x0, v0, v_held) -> (x1, v1) of one Newmark (1/4, 1/2) step with a consistent start acceleration."""
    m = M.shape[0]
    Mi = np.linalg.inv(M)
    T = np.linalg.inv(M + 0.5 * h * C + 0.25 * h * h * K)
    nin = 2 * m + B.shape[1]
    Z = np.eye(nin)
    x0, v0, f = Z[:m], Z[m:2 * m], -B @ Z[2 * m:]
    a0 = Mi @ (f - C @ v0 - K @ x0)
    a1 = T @ (f - C @ (v0 + 0.5 * h * a0) - K @ (x0 + h * v0 + 0.25 * h * h * a0))
    out = np.vstack([x0 + h * v0 + 0.25 * h * h * (a0 + a1), v0 + 0.5 * h * (a0 + a1)])
    return out[:, :2 * m], out[:, 2 * m:]


def zoh_map(M, C, K, B, h):
    from scipy.linalg import expm

    m = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-Mi @ K, -Mi @ C]])
    Bc = np.vstack([np.zeros((m, B.shape[1])), -Mi @ B])
    E = expm(np.block([[A, Bc], [np.zeros((B.shape[1], 2 * m + B.shape[1]))]]) * h)
    return E[:2 * m, :2 * m], E[:2 * m, 2 * m:]


class Case:
    """One linearised case: plant maps and the nominal quasi-static directions at the final hub speed."""

    def __init__(self, params: PlantParameters, n: int = 3, basis: str = "auto"):
        model = PipeModel(params, n, basis)
        M, C, K = linearize(model, steady_state(model))
        self.m = model.ndof
        self.maps = {"newmark": newmark_map(M, C, K, model.K_pea, H), "zoh": zoh_map(M, C, K, model.K_pea, H)}
        qs = QuasiStaticModel.from_model(model)
        _, Q_v, _, b = qs.solve(params.omega, 0.0)
        self.u = b / (b @ b)
        self.w = Q_v @ self.u  # q_s = const - w xi
        self.tip = qs.tip
        self.K_pinv = np.linalg.pinv(model.K_pea)

    def decay(self, K_D, KL, k_I, rho=0.0, which="newmark"):
        """Slowest decay rate (1/s; < 0 decays) of the lateral and integral modes of the closed loop."""
        Ad, Bd = self.maps[which]
        m, h = self.m, H
        KD = np.diag(K_D + rho)
        KLm = np.diag(KL + rho * KL / K_D)
        n = 2 * m + 2
        F = np.zeros((2, n))  # v = u xi + pinv(K_pea) [K_D (qd - qd_s) + K_D Lambda (q - q_s)]
        F[:, :m] = self.K_pinv @ KLm
        F[:, m:2 * m] = self.K_pinv @ KD
        F[:, 2 * m] = self.u + self.K_pinv @ (KD @ self.w / h + KLm @ self.w)
        F[:, 2 * m + 1] = -self.K_pinv @ KD @ self.w / h
        A = np.zeros((n, n))
        A[:2 * m, :2 * m] = Ad
        A[:2 * m] += Bd @ F
        A[2 * m, :m] = h * k_I * self.tip
        A[2 * m, 2 * m] = 1.0
        A[2 * m + 1, 2 * m] = 1.0
        ev, vec = np.linalg.eig(A)
        half = m // 2
        lat = np.r_[np.arange(half, m), np.arange(m + half, 2 * m), [2 * m, 2 * m + 1]]
        worst = -math.inf
        for k, z in enumerate(ev):
            v = np.abs(vec[:, k])
            if abs(z) < 1e-12:
                continue
            if np.linalg.norm(v[lat]) ** 2 < 0.5 * np.linalg.norm(v) ** 2:
                continue  # an axial mode
            if abs(z - 1.0) < 1e-12:
                continue  # the q_s-delay state (xi1) alone at k_I = 0
            worst = max(worst, math.log(abs(z)) / h)
        return worst


def cases_of(layout: str, n: int = 3, basis: str = "auto"):
    return [Case(PlantParameters().replace(omega=om, U=U, **conf), n, basis)
            for conf in LAYOUTS[layout] for om, U in CASES]


def search(layout: str, rho_max: float = 0.03, n: int = 3, basis: str = "auto", verbose: bool = True):
    cases = cases_of(layout, n, basis)
    kd0, kl0 = base_gains(layout, n)
    lateral = np.arange(2 * n) >= n
    best = None
    s_d_grid = [0.3, 1.0, 3.0] if layout == "seed" else [0.3, 1.0, 2.0, 3.0, 4.0]
    s_p_grid = [0.0, 0.3, 1.0, 3.0] if layout == "seed" else [0.0, 10.0, 30.0, 100.0, 300.0]
    for s_d, s_p, k_I in itertools.product(s_d_grid, s_p_grid, [0.3, 1.0, 3.0, 10.0, 30.0]):
        K_D = np.where(lateral, s_d * kd0, kd0)
        KL = np.where(lateral, np.maximum(s_p * kl0, 1e-9 * K_D), kl0)
        worst = max(c.decay(K_D, KL, k_I, rho) for c in cases for rho in (0.0, rho_max))
        margin = max(c.decay(f * K_D, f * KL, k_I) for c in cases for f in MARGIN_SCALES)
        if margin >= 0.0:
            worst = math.inf  # not stable for every feedback scaling of MARGIN_SCALES
        key = (round(worst, 3), -k_I)
        if verbose:
            print(f"s_d {s_d:5g}  s_p {s_p:5g}  k_I {k_I:5g}: worst decay rate {worst:+.3f} 1/s "
                  f"(margin check {margin:+.3f})", flush=True)
        if best is None or key < best[0]:
            best = (key, s_d, s_p, k_I, K_D, KL)
    _, s_d, s_p, k_I, K_D, KL = best
    zoh = max(c.decay(K_D, KL, k_I, 0.0, "zoh") for c in cases)
    return {"s_d": s_d, "s_p": s_p, "k_I": k_I, "K_D": K_D, "Lambda": KL / K_D,
            "worst_decay": best[0][0], "worst_decay_zoh": zoh}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layout", choices=sorted(LAYOUTS), default="seed")
    parser.add_argument("--rho-max", type=float, default=0.03, help="largest robust-term gain (mu_max[0])")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    r = search(args.layout, args.rho_max, verbose=not args.quiet)
    print(f"\nlayout {args.layout}: s_d = {r['s_d']:g}, s_p = {r['s_p']:g}, k_I = {r['k_I']:g} 1/s; worst decay rate "
          f"{r['worst_decay']:+.3f} 1/s (Newmark), {r['worst_decay_zoh']:+.3f} 1/s (exact zero-order hold)")
    print("K_D    =", np.array2string(r["K_D"], precision=6, separator=", "))
    print("Lambda =", np.array2string(r["Lambda"], precision=6, separator=", "))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
