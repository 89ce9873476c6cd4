"""Analysis beside the model (after python-control: system analysis separate from simulation).

- ``static_response``: equilibrium for a constant hub state (Omega, Omega_dot) and constant voltages;
- ``steady_state``, ``equilibrium``: the spinning equilibrium at Omega = omega (or any constant hub state)
  on the branch connected to rest, by continuation (``fmu_plant.equilibrium``);
- ``linearize``: exact (M, C, K) about a state, by complex-step differentiation of the residual;
- ``modal_analysis``: eigenvalues of the linearisation, frequencies, stability and the kind of each mode.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .equilibrium import NoEquilibriumError, follow_equilibrium  # noqa: F401 (NoEquilibriumError re-exported)
from .errors import DivergenceError
from .model import PipeModel


def static_response(model: PipeModel, Omega: float = 0.0, Omega_dot: float = 0.0, v_a=None,
                    q0=None, tol: float = 1e-13, max_iter: int = 50) -> np.ndarray:
    """Solve R(q, 0, 0; Omega, Omega_dot, v_a) = 0 for q by Newton's method with the exact Jacobian."""
    m = model.ndof
    v = np.zeros(model.n_channels) if v_a is None else model.check_voltages(v_a)
    zero = np.zeros(m)
    q = zero.copy() if q0 is None else np.array(q0, float)
    scale = model.params.L
    prev = np.inf
    for _ in range(max_iter):
        r = model.residual(q, zero, zero, Omega, Omega_dot, v)
        K = model.jacobians(q, zero, zero, Omega, Omega_dot, v)[0]
        dq = np.linalg.solve(K, -r)
        q = q + dq
        size = np.max(np.abs(dq))
        bound = scale + np.max(np.abs(q))
        # converged, or stagnated at the round-off level of the (possibly ill-conditioned) basis
        if size <= tol * bound or (size >= 0.5 * prev and size <= 1e-8 * bound):
            return q
        prev = size
    raise DivergenceError(f"static equilibrium did not converge (Omega = {Omega:g} rad/s, "
                          f"last correction {np.max(np.abs(dq)):.3g})")


def steady_state(model: PipeModel, v_a=None) -> np.ndarray:
    """The spinning equilibrium at the final hub speed Omega = omega, Omega_dot = 0, on the branch connected to
    rest (``fmu_plant.equilibrium``; ``NoEquilibriumError`` if that branch folds before it)."""
    return equilibrium(model, model.params.omega, 0.0, v_a)


def equilibrium(model: PipeModel, Omega: float, Omega_dot: float = 0.0, v_a=None) -> np.ndarray:
    """The equilibrium at constant (Omega, Omega_dot, v_a) connected to rest, by pseudo-arclength continuation
    in (Omega, U) from q = 0; raises ``NoEquilibriumError`` (a PlantError) at a fold, never returns another
    branch. Unlike ``static_response`` (Newton from q0), it cannot land on a spurious solution."""
    return follow_equilibrium(model, Omega, Omega_dot, v_a)[0]


def linearize(model: PipeModel, q, qd=None, Omega: float | None = None, Omega_dot: float = 0.0, v_a=None):
    """(M, C, K) = (dR/dqdd, dR/dqd, dR/dq) at the state (q, qd, qdd = 0)."""
    m = model.ndof
    qd = np.zeros(m) if qd is None else qd
    Omega = model.params.omega if Omega is None else Omega
    Kq, Cq, Mq = model.jacobians(q, qd, np.zeros(m), Omega, Omega_dot, v_a)
    return Mq, Cq, Kq


@dataclass
class ModalResult:
    eigenvalues: np.ndarray  # complex, one per conjugate pair (imag >= 0), sorted by imag (rad/s)
    kinds: list  # "lateral" or "axial" for each eigenvalue
    lateral_share: np.ndarray  # share of the mode's kinetic energy norm in the lateral coordinates
    equilibrium: np.ndarray  # q about which the model was linearised
    tip_lateral: float
    tip_axial: float

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self.eigenvalues.imag / (2 * np.pi)

    @property
    def stable(self) -> bool:
        scale = max(1.0, float(np.max(np.abs(self.eigenvalues))))
        return bool(np.all(self.eigenvalues.real <= 1e-9 * scale))

    def as_dict(self) -> dict:
        return {
            "eigenvalues": [[float(z.real), float(z.imag)] for z in self.eigenvalues],
            "frequencies_hz": [float(f) for f in self.frequencies_hz],
            "kinds": list(self.kinds),
            "stable": self.stable,
            "equilibrium": {"tip_lateral": self.tip_lateral, "tip_axial": self.tip_axial},
        }


def eigenvalues(M, C, K) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues and eigenvectors (displacement part) of M x'' + C x' + K x = 0."""
    m = M.shape[0]
    A = np.zeros((2 * m, 2 * m))
    B = np.eye(2 * m)
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -K
    A[m:, m:] = -C
    B[m:, m:] = M
    lam, vec = scipy.linalg.eig(A, B)
    return lam, vec[:m]


def modal_analysis(model: PipeModel, q_eq=None, Omega: float | None = None, v_a=None) -> ModalResult:
    """Linearise about the equilibrium connected to rest (or q_eq) and classify the eigenvalues."""
    Omega = model.params.omega if Omega is None else Omega
    if q_eq is None:  # the equilibrium connected to rest (a fold raises NoEquilibriumError)
        q_eq = equilibrium(model, Omega, 0.0, v_a)
    M, C, K = linearize(model, q_eq, None, Omega, 0.0, v_a)
    lam, vec = eigenvalues(M, C, K)
    scale = max(1.0, float(np.max(np.abs(lam))))
    # One per conjugate pair: keep imag > 0, and real (overdamped/divergent) roots once each.
    keep = lam.imag > 1e-9 * scale
    real_roots = np.abs(lam.imag) <= 1e-9 * scale
    sel = np.flatnonzero(keep | real_roots)
    lam_sel = lam[sel].copy()
    lam_sel[np.abs(lam_sel.imag) <= 1e-9 * scale] = lam_sel[np.abs(lam_sel.imag) <= 1e-9 * scale].real
    order = np.lexsort((lam_sel.real, lam_sel.imag))
    sel, lam_sel = sel[order], lam_sel[order]
    n = model.n
    M0 = model.mass_matrix(q_eq)
    shares, kinds = [], []
    for j in sel:
        x = vec[:, j]
        lat = np.real(np.conj(x[n:]) @ M0[n:, n:] @ x[n:])
        ax = np.real(np.conj(x[:n]) @ M0[:n, :n] @ x[:n])
        share = lat / (lat + ax) if lat + ax > 0 else 0.0
        shares.append(share)
        kinds.append("lateral" if share >= 0.5 else "axial")
    return ModalResult(lam_sel, kinds, np.array(shares), q_eq, model.tip_lateral(q_eq), model.tip_axial(q_eq))
