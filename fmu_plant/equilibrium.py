"""The equilibrium connected to rest, by pseudo-arclength continuation in (Omega, U).

Newton's method from q = 0 at the target hub speed and flow finds *an* equilibrium of the truncated model;
beyond about 0.1 L of deflection (seed-appendix, omega 2.5 rad/s, U 6 m/s) that is a spurious one, far
from rest, with the deflection leading the rotation against the Coriolis load. The physical equilibrium is
the one reached by loading the pipe slowly from rest. ``follow_equilibrium`` follows it:

- the loads grow along the ray (Omega, Omega_dot, U, v_a) = lam (Omega_t, Omega_dot_t, U_t, v_t), lam from
  0 (rest: q = 0 is the equilibrium) to 1 (the target);
- the branch (q(s), lam(s)) is parametrised by its arc length s in the scaled unknowns (q / L, lam):
  Euler predictor along the unit tangent, Newton corrector on R(q, lam) = 0 plus the arc-length
  condition t . (y - y_pred) = 0 (Keller's pseudo-arclength), step length adapted to the corrector's work;
- if lam turns back before it reaches 1 (dlam/ds changes sign), the branch has a fold: there the tangent
  stiffness dR/dq is singular, and beyond it the truncated model has no equilibrium connected to rest.
  The fold is located by bisection in s and reported by ``NoEquilibriumError`` (never a silent answer
  from another branch).

R is polynomial of degree 2 in U (docs/model.md section 4), so it is evaluated at any U exactly from three
models built at U = 0, U_t / 2, U_t (Lagrange interpolation); derivatives are exact complex steps.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, PlantError
from .model import PipeModel

_H = 1e-30  # complex step
#: a continuation step is accepted only if the tangent turned by less than acos(0.95) = 18 degrees
MIN_TANGENT_COSINE = 0.95


@dataclass
class Fold:
    """Where the branch from rest turns back: load factor, hub speed, flow, state and the tangent stiffness's
    smallest singular value relative to its largest there (0 at an exact fold)."""

    lam: float
    Omega: float
    U: float
    q: np.ndarray
    tip_lateral: float
    singularity: float


@dataclass
class EquilibriumPath:
    """Points (lam, q) of the branch from rest, in the order followed; ``fold`` if it turned back."""

    lam: list = field(default_factory=list)
    q: list = field(default_factory=list)
    tip_lateral: list = field(default_factory=list)
    singularity: list = field(default_factory=list)  # sigma_min / sigma_max of dR/dq at each point
    fold: Fold | None = None


class NoEquilibriumError(PlantError, RuntimeError):
    """The branch of equilibria connected to rest folds before the target load: no equilibrium there."""

    def __init__(self, message: str, path: EquilibriumPath):
        super().__init__(message)
        self.path = path


class _Loaded:
    """R(q; lam) = R(q, 0, 0; lam Omega_t, lam Omega_dot_t, lam v_t) at U = lam U_t, exact in U."""

    def __init__(self, model: PipeModel, Omega: float, Omega_dot: float, v_a):
        self.model = model
        self.Omega, self.Omega_dot = float(Omega), float(Omega_dot)
        self.v = np.zeros(model.n_channels) if v_a is None else model.check_voltages(v_a)
        p = model.params
        self.U_t = p.U
        if p.U == 0.0:
            self.models, self.nodes = [model], [0.0]
        else:
            self.nodes = [0.0, 0.5 * p.U, p.U]
            self.models = [PipeModel(p.replace(U=u), model.n, model.basis) if u != p.U else model
                           for u in self.nodes]
        self.zero = np.zeros(model.ndof)

    def _weights(self, U):
        nodes = self.nodes
        if len(nodes) == 1:
            return [1.0]
        w = []
        for i, ui in enumerate(nodes):
            c = 1.0
            for j, uj in enumerate(nodes):
                if j != i:
                    c = c * (U - uj) / (ui - uj)
            w.append(c)
        return w

    def residual(self, q, lam):
        z = self.zero
        out = 0.0
        for w, m in zip(self._weights(lam * self.U_t), self.models):
            out = out + w * m.residual(q, z, z, lam * self.Omega, lam * self.Omega_dot, lam * self.v)
        return out

    def jacobian(self, q, lam):
        """(dR/dq (2n, 2n), dR/dlam (2n,)) by complex steps (R is polynomial in both)."""
        m = len(q)
        Jq = np.empty((m, m))
        qc = np.asarray(q, complex)
        for j in range(m):
            e = qc.copy()
            e[j] += 1j * _H
            Jq[:, j] = self.residual(e, lam).imag / _H
        Jl = self.residual(qc, lam + 1j * _H).imag / _H
        return Jq, Jl


def _singularity(Jq) -> float:
    s = np.linalg.svd(Jq, compute_uv=False)
    return float(s[-1] / s[0])


def follow_equilibrium(model: PipeModel, Omega: float, Omega_dot: float = 0.0, v_a=None, ds: float = 0.1,
                       ds_max: float = 0.25, ds_min: float = 1e-7, tol: float = 1e-12,
                       max_points: int = 5000) -> tuple[np.ndarray, EquilibriumPath]:
    """The equilibrium at (Omega, Omega_dot, the model's U, v_a) on the branch connected to rest.

    Returns (q, path). Raises ``NoEquilibriumError`` (with the fold in ``.path.fold``) if the branch turns
    back before the target, ``PlantError`` if the continuation stalls (step below ``ds_min``).
    """
    for name, value in (("Omega", Omega), ("Omega_dot", Omega_dot)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not np.isfinite(value):
            raise InputError(f"{name} = {value!r} is not accepted; accepted: a finite number (rad/s"
                             f"{'^2' if name == 'Omega_dot' else ''})")
    sys_ = _Loaded(model, Omega, Omega_dot, v_a)
    L = model.params.L
    m = model.ndof
    path = EquilibriumPath()

    def record(x, lam, Jq):
        q = L * x
        path.lam.append(float(lam))
        path.q.append(q.copy())
        path.tip_lateral.append(model.tip_lateral(q))
        path.singularity.append(_singularity(Jq))

    def tangent(x, lam, prev=None):
        Jq, Jl = sys_.jacobian(L * x, lam)
        A = np.hstack([Jq * L, Jl[:, None]])  # d R / d (x, lam)
        _, _, vt = np.linalg.svd(A)
        t = vt[-1]
        if (prev is not None and t @ prev < 0) or (prev is None and t[-1] < 0):
            t = -t
        return t, Jq

    def correct(y_pred, t):
        """Newton on [R(L x, lam); t . (y - y_pred)] = 0 from y_pred; (y, iterations) or (None, _)."""
        y = y_pred.copy()
        scale = None
        for it in range(1, 16):
            x, lam = y[:m], y[m]
            r = sys_.residual(L * x, lam)
            Jq, Jl = sys_.jacobian(L * x, lam)
            if scale is None:
                scale = max(1.0, float(np.max(np.abs(Jq * L))))
            A = np.vstack([np.hstack([Jq * L, Jl[:, None]]), t[None, :]])
            g = np.concatenate([r, [t @ (y - y_pred)]])
            try:
                dy = np.linalg.solve(A, -g)
            except np.linalg.LinAlgError:
                return None, it
            y = y + dy
            if not np.all(np.isfinite(y)) or np.max(np.abs(y[:m])) > 10.0:
                return None, it
            if np.max(np.abs(dy)) <= tol * (1.0 + np.max(np.abs(y))):
                return y, it
        return None, 16

    y = np.zeros(m + 1)  # rest: q = 0 at lam = 0
    t, Jq = tangent(y[:m], 0.0)
    record(y[:m], 0.0, Jq)
    for _ in range(max_points):
        y_new, its = correct(y + ds * t, t)
        if y_new is None:
            ds *= 0.5
            if ds < ds_min:
                raise PlantError(f"the equilibrium continuation stalled at load factor {y[m]:.6g} "
                                 f"(Omega = {y[m] * Omega:g} rad/s, U = {y[m] * sys_.U_t:g} m/s)")
            continue
        t_new, Jq = tangent(y_new[:m], y_new[m], t)
        if t_new @ t < MIN_TANGENT_COSINE or np.max(np.abs(y_new - y - ds * t)) > 0.5 * ds:
            # the corrector went far from the predictor or the branch turned sharply: perhaps onto another
            # branch; retry with a shorter step (a fold is passed smoothly, with the tangent turning gently)
            ds *= 0.5
            if ds < ds_min:
                raise PlantError(f"the equilibrium continuation stalled at load factor {y[m]:.6g} "
                                 f"(Omega = {y[m] * Omega:g} rad/s, U = {y[m] * sys_.U_t:g} m/s)")
            continue
        if t_new[-1] < 0.0:  # lam turns back: a fold between y and y_new
            fold = _locate_fold(y, t, ds, correct, tangent, m, tol)
            xf, lf = fold[0][:m], fold[0][m]
            Jf = sys_.jacobian(L * xf, lf)[0]
            q = L * xf
            path.fold = Fold(float(lf), float(lf * Omega), float(lf * sys_.U_t), q, model.tip_lateral(q),
                             _singularity(Jf))
            f = path.fold
            raise NoEquilibriumError(
                f"no equilibrium connected to rest at Omega = {Omega:g} rad/s, U = {sys_.U_t:g} m/s: loading the "
                f"pipe from rest along (Omega, U) = lam ({Omega:g}, {sys_.U_t:g}), the branch of equilibria folds "
                f"at lam = {f.lam:.6g} (Omega = {f.Omega:.6g} rad/s, U = {f.U:.6g} m/s, tip deflection "
                f"{f.tip_lateral:.6g} m = {f.tip_lateral / L:.3g} L); beyond it the truncated model (n = {model.n}, "
                f"basis {model.basis}) has no equilibrium connected to rest, and a Newton solution from q = 0 "
                f"would be a spurious branch", path)
        if y_new[m] >= 1.0:  # passed the target: solve at lam = 1 from the secant point
            a = (1.0 - y[m]) / (y_new[m] - y[m])
            x = (1.0 - a) * y[:m] + a * y_new[:m]
            q = _newton_at(sys_, L * x, 1.0, tol)
            record(q / L, 1.0, sys_.jacobian(q, 1.0)[0])
            return q, path
        y, t = y_new, t_new
        record(y[:m], y[m], Jq)
        ds = min(ds_max, ds * (1.5 if its <= 3 else (1.0 if its <= 6 else 0.5)))
    raise PlantError(f"the equilibrium continuation took more than {max_points} points")


def _locate_fold(y, t, ds, correct, tangent, m, tol):
    """Bisection in arc length for the point where dlam/ds = 0, between y (dlam/ds > 0) and y + ds t."""
    while ds > 1e3 * tol:
        half = 0.5 * ds
        y_mid, _ = correct(y + half * t, t)
        if y_mid is None:
            ds = half
            continue
        t_mid, _ = tangent(y_mid[:m], y_mid[m], t)
        if t_mid[-1] > 0.0:
            y, t = y_mid, t_mid
        ds = half
    return y, t


def _newton_at(sys_: _Loaded, q, lam, tol):
    for _ in range(30):
        r = sys_.residual(q, lam)
        Jq = sys_.jacobian(q, lam)[0]
        dq = np.linalg.solve(Jq, -r)
        q = q + dq
        if np.max(np.abs(dq)) <= tol * (sys_.model.params.L + np.max(np.abs(q))):
            return q
    raise PlantError(f"the equilibrium at the target load did not converge (last correction {np.max(np.abs(dq)):.3g})")
