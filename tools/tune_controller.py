"""Tune the default controller's gains for one patch layout, once for all of its cases (issue 12).

    python tools/tune_controller.py --layout seed            # 0.4-0.6 m patch: seed-appendix and full
    python tools/tune_controller.py --layout layers-1m       # full-length layers
    python tools/tune_controller.py --layout seed --basis seed      # gains for the seed's Eq. 43 coordinates

The law is ``fmu_controller.robust.FeedforwardAdaptiveRobustLaw``. Its feedforward and the integral's
direction come from the nominal model and need no tuning; the search is over the feedback that acts on the
deviation from the quasi-static state and over the integral rate:

    lateral K_D = s_d w,  lateral K_D Lambda = s_p w,  w = [1, a_2, .., a_n],  k_I

on the grid GRID (axial entries AXIAL: the law leaves the stretch alone). The gains act on the plant's
generalised coordinates, so they belong to a basis and n (printed; the FMUs' default is ``auto``, the patch
basis, whose coordinates are the structure's lowest modes plus the static shape of the layers' moment).
For every candidate the
loop is linearised about the spinning equilibrium of each case of the layout (omega 1 or 2 rad/s, U 0.5 or
1 m/s; both plant configurations for the seed layout) and discretised exactly as the simulation runs it: one
Newmark step (average acceleration) of 1 ms with the voltage held, the law's integral and the backward
difference of q_s as discrete states. The robust term's largest gain rho = mu_max[0] is added to K_D as a
second check. Objective ``--objective mode`` (the default): the largest decay rate, averaged over the cases
(worst of both rho per case), of the slowest of the modes below 3 times the first bending frequency (the first
bending mode, which carries the tip's response to the spin-up and to disturbances) whose eigenvector lies
mainly in the lateral coordinates, apart from the integral's own mode (eigenvector mainly in the integral and
q_s-delay states: it decays at about -k_I whatever the feedback); every lateral mode must stay stable with the
feedback scaled by 0.3 and by MODE_MARGIN_UP = 3 (saturation lowers the effective gain; the factor 3 upward
is the margin against model error, which the Monte Carlo of docs/control.md measures). The axial modes,
which the law does not act on, are left out. Stage 1 searches uniform lateral gains, stage 2 the weights of
coordinates 2..n over the whole s_d grid (a high rate gain on the first coordinate, the structure's first
mode in the patch basis, needs low weights on the others). ``--objective band`` is the first tuning: the
same band with the integral's mode in it and the margin 1.3; that objective is capped by k_I (0.3 1/s for
the seed layout), so it left the first mode of seed-appendix at its own decay (tau 2.9 s; docs/control.md,
"Disturbances"). Ties go to the larger k_I. The exact zero-order-hold discretisation of the continuous plant is printed
beside it (it differs from Newmark's only for modes near the Nyquist frequency).
"""
from __future__ import annotations

import argparse
import itertools
import math

import numpy as np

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
#: objective "mode" (default): the upward margin (module docstring, "Objective")
MODE_MARGIN_UP = 3.0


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
        self.basis = model.basis
        M, C, K = linearize(model, steady_state(model))
        self.m = model.ndof
        self.maps = {"newmark": newmark_map(M, C, K, model.K_pea, H), "zoh": zoh_map(M, C, K, model.K_pea, H)}
        ev = np.linalg.eigvals(np.block([[np.zeros((self.m, self.m)), np.eye(self.m)],
                                         [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]]))
        # the objective's band: up to 3 times the lowest oscillation frequency (the first bending mode)
        self.band = 3.0 * float(np.min(np.abs(ev.imag[np.abs(ev.imag) > 1e-6])))
        qs = QuasiStaticModel.from_model(model)
        _, Q_v, _, b = qs.solve(params.omega, 0.0)
        self.u = b / (b @ b)
        self.w = Q_v @ self.u  # q_s = const - w xi
        self.tip = qs.tip
        self.K_pinv = np.linalg.pinv(model.K_pea)

    def decay(self, K_D, KL, k_I, rho=0.0, which="newmark", band=False, skip_integral=False):
        """Slowest decay rate (1/s; < 0 decays) of the lateral and integral modes of the closed loop (with
        ``band``: only those below ``self.band`` rad/s, the first bending mode and the integral's; with
        ``skip_integral``: not the integral's own mode, whose eigenvector lies mainly in the integral state and
        the q_s-delay state)."""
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
            if band and abs(np.angle(z)) / h > self.band:
                continue
            if skip_integral and np.linalg.norm(v[2 * m:]) ** 2 > 0.5 * np.linalg.norm(v) ** 2:
                continue
            worst = max(worst, math.log(abs(z)) / h)
        return worst


def cases_of(layout: str, n: int = 3, basis: str = "auto"):
    return [Case(PlantParameters().replace(omega=om, U=U, **conf), n, basis)
            for conf in LAYOUTS[layout] for om, U in CASES]


AXIAL = (1e-9, 1e-9)  # K_D, K_D Lambda on the stretch coordinates: the law leaves the axial motion alone
GRID = {  # stage 1: uniform lateral gains (collocated on the layers); stage 2: the weights near the best
    "s_d": tuple(10.0 ** np.arange(-2.0, 6.01, 0.5)),  # N s/m (the patch basis needs ~1e4 times the seed's)
    "s_p": (1e-6,) + tuple(10.0 ** np.arange(-1.0, 7.01, 0.5)),  # N/m
    "a": (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0),  # weights of lateral coordinates 2..n relative to the first
    "a_band": (0.1, 0.3, 1.0, 3.0, 10.0),  # the same for --objective band (its first grid)
    "k_I": (0.3, 1.0, 3.0, 10.0, 30.0),  # 1/s
}


def gains(n: int, s_d: float, s_p: float, weights) -> tuple[np.ndarray, np.ndarray]:
    """(K_D, K_D Lambda) 2n-vectors: axial AXIAL, lateral s_d w, s_p w with w = [1, weights...]."""
    w = np.r_[1.0, np.broadcast_to(np.asarray(weights, float), (n - 1,))]
    return np.r_[np.full(n, AXIAL[0]), s_d * w], np.r_[np.full(n, AXIAL[1]), s_p * w]


OBJECTIVES = ("mode", "band")


def search(layout: str, rho_max: float = 0.03, n: int = 3, basis: str = "auto", verbose: bool = True,
           objective: str = "mode"):
    cases = cases_of(layout, n, basis)
    best = None
    scales = (MARGIN_SCALES[0], MODE_MARGIN_UP) if objective == "mode" else MARGIN_SCALES
    skip = objective == "mode"

    def consider(s_d, s_p, weights, k_I):
        nonlocal best
        K_D, KL = gains(n, s_d, s_p, weights)
        margin = max(c.decay(f * K_D, f * KL, k_I) for c in cases for f in scales)
        if margin >= 0.0:  # not stable for every feedback scaling of the margin scales
            return
        worst = float(np.mean([max(c.decay(K_D, KL, k_I, rho, band=True, skip_integral=skip)
                                   for rho in (0.0, rho_max)) for c in cases]))
        key = (round(worst, 3), -k_I)
        if verbose:
            print(f"s_d {s_d:8.3g}  s_p {s_p:8.3g}  weights {weights}  k_I {k_I:5g}: mean decay rate "
                  f"{worst:+.3f} 1/s (margin check {margin:+.3f})", flush=True)
        if best is None or key < best[0]:
            best = (key, s_d, s_p, weights, k_I, K_D, KL)

    ones = (1.0,) * (n - 1)
    for s_d, s_p, k_I in itertools.product(GRID["s_d"], GRID["s_p"], GRID["k_I"]):
        consider(s_d, s_p, ones, k_I)
    if best is None:
        raise SystemExit(f"no stable candidate on the grid for layout {layout}")
    _, s_d0, s_p0, _, _, _, _ = best
    # stage 2: the weights, with s_d near the best (objective "band") or over its whole grid ("mode": a high rate
    # gain on the first coordinate needs low weights on the others, which stage 1's uniform gains cannot show)
    s_ds = GRID["s_d"] if objective == "mode" else tuple(f * s_d0 for f in (0.5, 1.0, 2.0))
    for s_d, f_p, weights, k_I in itertools.product(s_ds, (0.5, 1.0, 2.0),
                                                    itertools.product(GRID["a" if skip else "a_band"], repeat=n - 1),
                                                    GRID["k_I"]):
        consider(s_d, f_p * s_p0, weights, k_I)
    _, s_d, s_p, weights, k_I, K_D, KL = best
    zoh = float(np.mean([c.decay(K_D, KL, k_I, 0.0, "zoh", band=True, skip_integral=skip) for c in cases]))
    return {"s_d": s_d, "s_p": s_p, "weights": weights, "k_I": k_I, "K_D": K_D, "Lambda": KL / K_D,
            "mean_decay": best[0][0], "mean_decay_zoh": zoh, "basis": cases[0].basis}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layout", choices=sorted(LAYOUTS), default="seed")
    parser.add_argument("--rho-max", type=float, default=0.03, help="largest robust-term gain (mu_max[0])")
    parser.add_argument("--basis", default="auto", help="trial-function basis of the gains (default auto: patch)")
    parser.add_argument("--modes", type=int, default=3, help="trial functions per field n (default 3)")
    parser.add_argument("--objective", choices=OBJECTIVES, default="mode",
                        help="mode (default): the slowest band mode apart from the integral's, upward margin "
                             f"{MODE_MARGIN_UP:g}; band: the slowest band mode with the integral's, margin "
                             f"{MARGIN_SCALES[1]:g} (the first tuning, capped by k_I)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    r = search(args.layout, args.rho_max, args.modes, args.basis, verbose=not args.quiet, objective=args.objective)
    print(f"\nlayout {args.layout} ({r['basis']} basis): s_d = {r['s_d']:g}, s_p = {r['s_p']:g}, "
          f"weights {r['weights']}, "
          f"k_I = {r['k_I']:g} 1/s; mean decay rate "
          f"{r['mean_decay']:+.3f} 1/s (Newmark), {r['mean_decay_zoh']:+.3f} 1/s (exact zero-order hold)")
    print("K_D    =", np.array2string(r["K_D"], precision=6, separator=", "))
    print("Lambda =", np.array2string(r["Lambda"], precision=6, separator=", "))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
