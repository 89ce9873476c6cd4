"""Coefficient tensors of the plant residual, computed once per parameter set (issue 10, section 1).

``PipeModel.residual`` forms, at every call, field values at ~40 quadrature points and sums them. Every
one of its terms is a multilinear form in blocks of the state, so the sums can be taken once:

    R[out] += mono(Omega, Omega_dot, U, U_dot, F_tip, damping_beta) * T[o, a, b, c] x_a y_b z_c

with x, y, z blocks of (q1, q2, q1d, q2d, q1dd, q2dd) and T a sum over the quadrature points of
products of the model's own tables (P, D, G at the points, the tip rows, mu, the fluid weights), term
by term as ``PipeModel.residual`` writes them (the derivation is in its docstring and docs/model.md).
Terms with the same output block, arguments and monomial are added into one tensor; the arguments of
a term are sorted and the tensor symmetrised over equal arguments, so that a derivative with respect
to a repeated argument is its multiplicity times one contraction (``mult``).

``KernelData`` holds the packed arrays the C kernel reads (pipe_kernel.h, ``pk_model``); ``evaluate``
is a numpy evaluation of the same terms (used by tests to check the tensors apart from the C code).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

#: runtime scalars, in the order of pipe_kernel.h's PK_S_* (a monomial is a row of exponents)
SCALARS = ("Omega", "Omega_dot", "U", "U_dot", "F_tip", "damping_beta")
#: argument blocks, in the order of PK_Q1 ... PK_Q2DD
BLOCKS = ("q1", "q2", "q1d", "q2d", "q1dd", "q2dd")
OUT_Q1, OUT_Q2, OUT_TORQUE = 0, 1, 2
TERM_INTS = 12
MAX_ARGS = 4
Q1, Q2, Q1D, Q2D, Q1DD, Q2DD = range(6)


def _mono(Omega=0, Omega_dot=0, U=0, U_dot=0, F_tip=0, damping_beta=0) -> tuple[int, ...]:
    return (Omega, Omega_dot, U, U_dot, F_tip, damping_beta)


@dataclass
class Term:
    out: int
    args: tuple[int, ...]
    mono: tuple[int, ...]
    tensor: np.ndarray  # (dim_out,) + (n,) * len(args)

    @property
    def mult(self) -> tuple[int, ...]:
        """Multiplicity at the first of equal arguments (the tensor is symmetric over them), else 0."""
        out = []
        for i, a in enumerate(self.args):
            out.append(0 if i and self.args[i - 1] == a else self.args.count(a))
        return tuple(out)


class TermCollector:
    """Adds multilinear terms, merging those with the same (output, sorted arguments, monomial)."""

    def __init__(self, n: int):
        self.n = n
        self._terms: dict[tuple, np.ndarray] = {}

    def add(self, out: int, mono: tuple[int, ...], args: tuple[int, ...], tensor, scale: float = 1.0):
        tensor = np.asarray(tensor, float)
        if out == OUT_TORQUE:
            tensor = tensor.reshape((1,) + tensor.shape)
        if tensor.ndim != len(args) + 1:
            raise ValueError(f"tensor of order {tensor.ndim} for {len(args)} arguments")
        perm = sorted(range(len(args)), key=lambda i: args[i])  # stable: equal blocks keep their order
        tensor = np.transpose(tensor, [0] + [1 + i for i in perm]) * scale
        key = (out, tuple(args[i] for i in perm), tuple(mono))
        if key in self._terms:
            self._terms[key] = self._terms[key] + tensor
        else:
            self._terms[key] = tensor

    def terms(self) -> list[Term]:
        out = []
        for (o, args, mono), t in sorted(self._terms.items(), key=lambda kv: (kv[0][0], len(kv[0][1]), kv[0][1],
                                                                               kv[0][2])):
            out.append(Term(o, args, mono, _symmetrise(t, args)))
        return out


def _symmetrise(t: np.ndarray, args: tuple[int, ...]) -> np.ndarray:
    """Average t over permutations of the axes that carry the same argument block."""
    for a in set(args):
        axes = [1 + i for i, b in enumerate(args) if b == a]
        if len(axes) < 2:
            continue
        acc = np.zeros_like(t)
        perms = list(itertools.permutations(axes))
        for p in perms:
            order = list(range(t.ndim))
            for src, dst in zip(axes, p):
                order[dst] = src
            acc += np.transpose(t, order)
        t = acc / len(perms)
    return np.ascontiguousarray(t)


def residual_terms(model) -> list[Term]:
    """The residual of ``model`` (a ``PipeModel``) as merged multilinear terms (module docstring)."""
    n = model.n
    p = model.params
    E = np.einsum
    c = TermCollector(n)
    one, Om, Omd, Om2 = _mono(), _mono(Omega=1), _mono(Omega_dot=1), _mono(Omega=2)
    U_, UOm, U2 = _mono(U=1), _mono(U=1, Omega=1), _mono(U=2)

    # -- inertia (sum mu J^T a_abs over the points and the tip mass); names as in PipeModel.residual
    mu, Pin, Gin, X = model._mu_in, model._Pin, model._Gin, model._Xin
    M0 = E("k,ka,kb->ab", mu, Pin, Pin)
    bX = E("k,k,ka->a", mu, X, Pin)
    Kcf = E("k,k,kab->ab", mu, X, Gin)
    T3 = E("k,ka,kbc->abc", mu, Pin, Gin)  # sum mu P_a G_bc
    T4 = E("k,kab,kcd->abcd", mu, Gin, Gin)
    T3t = T3.transpose(1, 0, 2)  # out on a G index: sum mu (P.x) (G y)
    T4o = E("acbd->bacd", T4)  # out_b = sum mu (u^T G v) (G w)_b
    # F1 = M0 l0 + T3(q2, u0) - T3(q2d, q2d) - Om^2 bX; l0 = q1dd - 2 Om q2d - Omd q2 - Om^2 q1, u0 = Om^2/2 q2 - q2dd
    c.add(OUT_Q1, one, (Q1DD,), M0)
    c.add(OUT_Q1, Om, (Q2D,), M0, -2.0)
    c.add(OUT_Q1, Omd, (Q2,), M0, -1.0)
    c.add(OUT_Q1, Om2, (Q1,), M0, -1.0)
    c.add(OUT_Q1, Om2, (Q2, Q2), T3, 0.5)
    c.add(OUT_Q1, one, (Q2, Q2DD), T3, -1.0)
    c.add(OUT_Q1, one, (Q2D, Q2D), T3, -1.0)
    c.add(OUT_Q1, Om2, (), bX, -1.0)
    # F2 = M0 l1 + T3(q2, u1) + Omd bX + Om^2 Kcf q2 - T3t(l0, q2) - T4o(q2, u0, q2) + T4o(q2d, q2d, q2);
    # l1 = q2dd + 2 Om q1d + Omd q1 - Om^2 q2, u1 = -2 Om q2d - Omd/2 q2
    c.add(OUT_Q2, one, (Q2DD,), M0)
    c.add(OUT_Q2, Om, (Q1D,), M0, 2.0)
    c.add(OUT_Q2, Omd, (Q1,), M0)
    c.add(OUT_Q2, Om2, (Q2,), M0, -1.0)
    c.add(OUT_Q2, Om, (Q2, Q2D), T3, -2.0)
    c.add(OUT_Q2, Omd, (Q2, Q2), T3, -0.5)
    c.add(OUT_Q2, Omd, (), bX)
    c.add(OUT_Q2, Om2, (Q2,), Kcf)
    c.add(OUT_Q2, one, (Q1DD, Q2), T3t, -1.0)
    c.add(OUT_Q2, Om, (Q2D, Q2), T3t, 2.0)
    c.add(OUT_Q2, Omd, (Q2, Q2), T3t, 1.0)
    c.add(OUT_Q2, Om2, (Q1, Q2), T3t, 1.0)
    c.add(OUT_Q2, Om2, (Q2, Q2, Q2), T4o, -0.5)
    c.add(OUT_Q2, one, (Q2, Q2DD, Q2), T4o, 1.0)
    c.add(OUT_Q2, one, (Q2D, Q2D, Q2), T4o, 1.0)

    # -- fluid (seed Eqs. 5, 12, 13); every term carries U or U^2, so U = 0 gives exactly nothing
    Mf = p.fluid_mass_per_length
    if Mf != 0.0:
        Mw, P, D, G = model._Mw, model.P, model.D, model.G
        Xp = X[:model.K]
        H1 = E("k,ka,kb->ab", Mw, P, D)
        E2 = E("k,ka,kb,kc->abc", Mw, P, D, D)
        Q3 = E("k,ka,kcd->acd", Mw, D, G)
        Q4 = E("k,ka,kb,kcd->abcd", Mw, D, D, G)
        Kf = E("k,ka,kb->ab", Mw, D, D)
        D4 = E("k,ka,kb,kc,kd->abcd", Mw, D, D, D, D)
        pM = P.T @ Mw
        cDX = E("k,k,ka->a", Mw, Xp, D)
        # F1 -= U (E2(q2, q2d) + Om H1 q2)
        c.add(OUT_Q1, U_, (Q2, Q2D), E2, -1.0)
        c.add(OUT_Q1, UOm, (Q2,), H1, -1.0)
        # F2 += U (sum a1 G q2 + H1 q2d - Om/2 E2(q2, q2) + Om pM)
        c.add(OUT_Q2, U_, (Q2, Q2D, Q2), E("abcd->cabd", Q4))
        c.add(OUT_Q2, UOm, (Q2, Q2), E("acd->cad", Q3))
        c.add(OUT_Q2, U_, (Q2D,), H1)
        c.add(OUT_Q2, UOm, (Q2, Q2), E2, -0.5)
        c.add(OUT_Q2, UOm, (), pM)
        #  + sum D Mw U (d vBx - vBy), vBx = P.(q1d - Om q2) - q2^T G q2d, vBy = P.(q2d + Om q1) - Om/2 q2^T G q2 + Om X
        E2t = E2.transpose(1, 0, 2)
        c.add(OUT_Q2, U_, (Q1D, Q2), E2t)
        c.add(OUT_Q2, UOm, (Q2, Q2), E2t, -1.0)
        c.add(OUT_Q2, U_, (Q2, Q2, Q2D), Q4, -1.0)
        c.add(OUT_Q2, U_, (Q2D,), H1.T, -1.0)
        c.add(OUT_Q2, UOm, (Q1,), H1.T, -1.0)
        c.add(OUT_Q2, UOm, (Q2, Q2), Q3, 0.5)
        c.add(OUT_Q2, UOm, (), cDX, -1.0)
        #  - U^2 sum D Mw (d + d^3 / 2)
        c.add(OUT_Q2, U2, (Q2,), Kf, -1.0)
        c.add(OUT_Q2, U2, (Q2, Q2, Q2), D4, -0.5)
        # discharge at the free end (seed Eq. 13), M U = Mf U
        PL, DL, GL = model.P_tip, model.D_tip, model.G_tip
        PP = np.outer(PL, PL)
        if model._absolute_end:
            XL = X[model.K]
            PG = E("a,bc->abc", PL, GL)
            GP = E("cd,a->cad", GL, PL)
            # end_x = Mf U (PL.q1d - Om PL.q2 - q2^T GL q2d); F1 += end_x PL; F2 -= end_x GL q2
            c.add(OUT_Q1, U_, (Q1D,), PP, Mf)
            c.add(OUT_Q1, UOm, (Q2,), PP, -Mf)
            c.add(OUT_Q1, U_, (Q2, Q2D), PG, -Mf)
            c.add(OUT_Q2, U_, (Q1D, Q2), GP, -Mf)
            c.add(OUT_Q2, UOm, (Q2, Q2), GP, Mf)
            c.add(OUT_Q2, U_, (Q2, Q2D, Q2), E("ab,cd->cabd", GL, GL), Mf)
            # F2 += Mf U (PL.q2d + Om PL.q1 - Om/2 q2^T GL q2 + Om X_L + U DL.q2) PL
            c.add(OUT_Q2, U_, (Q2D,), PP, Mf)
            c.add(OUT_Q2, UOm, (Q1,), PP, Mf)
            c.add(OUT_Q2, UOm, (Q2, Q2), PG, -0.5 * Mf)
            c.add(OUT_Q2, UOm, (), PL, Mf * XL)
            c.add(OUT_Q2, U2, (Q2,), np.outer(PL, DL), Mf)
        else:
            c.add(OUT_Q2, U_, (Q2D,), PP, Mf)
            c.add(OUT_Q2, U2, (Q2,), np.outer(PL, DL), Mf)

    # -- unsteady flow: U_dot sum M_f J^T tau, tau = (1 - w2'^2/2, w2'); a tip force F_tip along +j
    if Mf != 0.0:
        Ud = _mono(U_dot=1)
        c.add(OUT_Q1, Ud, (), pM)
        c.add(OUT_Q1, Ud, (Q2, Q2), E2, -0.5)
        c.add(OUT_Q2, Ud, (Q2,), H1)
        c.add(OUT_Q2, Ud, (Q2,), E("k,kcd->cd", Mw, G), -1.0)
        c.add(OUT_Q2, Ud, (Q2, Q2, Q2), E("abcd->cabd", Q4), 0.5)
    c.add(OUT_Q2, _mono(F_tip=1), (), model.P_tip, -1.0)

    # -- elastic (seed Eqs. 8, 10) and stiffness-proportional damping
    K = model.K_elastic
    c.add(OUT_Q1, one, (Q1,), K[:n, :n])
    c.add(OUT_Q2, one, (Q2,), K[n:, n:])
    c.add(OUT_Q1, _mono(damping_beta=1), (Q1D,), K[:n, :n])
    c.add(OUT_Q2, _mono(damping_beta=1), (Q2D,), K[n:, n:])
    return c.terms()


_RATE = {Q1: Q1D, Q2: Q2D, Q1D: Q1DD, Q2D: Q2DD}


def _solid_momentum(c: TermCollector, w, P, G, X, shift, scale=1.0):
    """H += sum w (px vy - py vx): the angular momentum of points moving with the pipe (PipeModel.angular_momentum)
    with px = X + P.q1 - q2^T G q2 / 2, py = P.q2, vx = P.q1d - q2^T G q2d - Om py, vy = P.q2d + Om px."""
    E = np.einsum
    M0 = E("k,ka,kb->ab", w, P, P)
    bX = E("k,k,ka->a", w, X, P)
    T3 = E("k,ka,kbc->abc", w, P, G)
    one, Om = shift, tuple(a + b for a, b in zip(shift, _mono(Omega=1)))
    out = OUT_TORQUE
    # px P.q2d - py P.q1d + py q2^T G q2d
    c.add(out, one, (Q2D,), bX, scale)
    c.add(out, one, (Q1, Q2D), M0, scale)
    c.add(out, one, (Q2, Q2, Q2D), T3.transpose(1, 2, 0), -0.5 * scale)
    c.add(out, one, (Q2, Q1D), M0, -scale)
    c.add(out, one, (Q2, Q2, Q2D), T3, scale)
    # Om (px^2 + py^2)
    c.add(out, Om, (), np.array(w @ (X * X)), scale)
    c.add(out, Om, (Q1,), bX, 2.0 * scale)
    c.add(out, Om, (Q2, Q2), E("k,k,kab->ab", w, X, G), -scale)
    c.add(out, Om, (Q1, Q1), M0, scale)
    c.add(out, Om, (Q1, Q2, Q2), T3, -scale)
    c.add(out, Om, (Q2, Q2, Q2, Q2), E("k,kab,kcd->abcd", w, G, G), 0.25 * scale)
    c.add(out, Om, (Q2, Q2), M0, scale)


def _fluid_momentum(c: TermCollector, w, P, D, G, X, shift, scale=1.0):
    """H += U sum w (px d - py (1 - d^2 / 2)), d = D.q2: the flow's share along tau (PipeModel.angular_momentum)."""
    E = np.einsum
    U = tuple(a + b for a, b in zip(shift, _mono(U=1)))
    out = OUT_TORQUE
    c.add(out, U, (Q2,), E("k,k,ka->a", w, X, D), scale)
    c.add(out, U, (Q1, Q2), E("k,ka,kb->ab", w, P, D), scale)
    c.add(out, U, (Q2, Q2, Q2), E("k,kab,kc->abc", w, G, D), -0.5 * scale)
    c.add(out, U, (Q2,), P.T @ w, -scale)
    c.add(out, U, (Q2, Q2, Q2), E("k,ka,kb,kc->abc", w, P, D, D), 0.5 * scale)


def torque_terms(model) -> list[Term]:
    """The hub torque of ``PipeModel.hub_torque`` as terms: dH/dt of the angular momentum H (differentiated
    term by term: monomials by the chain rule, Omega -> Omega_dot and U -> U_dot, arguments q -> qd -> qdd),
    minus the tip force's moment, plus the discharge over both ends (absolute end velocity)."""
    p = model.params
    Mf = p.fluid_mass_per_length
    h = TermCollector(model.n)
    _solid_momentum(h, model._mu_in, model._Pin, model._Gin, model._Xin, _mono())
    if Mf != 0.0:
        _fluid_momentum(h, model._Mw, model.P, model.D, model.G, model._Xin[:model.K], _mono())
    c = TermCollector(model.n)
    for t in h.terms():
        T = t.tensor[0]
        for i, (s_from, s_to) in enumerate(((0, 1), (2, 3))):  # Omega -> Omega_dot, U -> U_dot
            e = t.mono[s_from]
            if e:
                mono = list(t.mono)
                mono[s_from] -= 1
                mono[s_to] += 1
                c.add(OUT_TORQUE, tuple(mono), t.args, T, float(e))
        for i, a in enumerate(t.args):
            args = list(t.args)
            args[i] = _RATE[a]
            c.add(OUT_TORQUE, t.mono, tuple(args), T)
    # - F_tip p_x(L)
    PL, GL, DL = model.P_tip, model.G_tip, model.D_tip
    F = _mono(F_tip=1)
    c.add(OUT_TORQUE, F, (), np.array(-(p.r_hub + p.L)))
    c.add(OUT_TORQUE, F, (Q1,), PL, -1.0)
    c.add(OUT_TORQUE, F, (Q2, Q2), GL, 0.5)
    if Mf != 0.0:
        # discharge: Mf U [(vyL + U dL) pxL - (vxL + U (1 - dL^2 / 2)) pyL - Om r^2]
        one = np.ones(1)
        XL = np.array([p.r_hub + p.L])
        _solid_momentum(c, one, PL[None], GL[None], XL, _mono(U=1), Mf)
        _fluid_momentum(c, one, PL[None], DL[None], GL[None], XL, _mono(U=1), Mf)
        c.add(OUT_TORQUE, _mono(U=1, Omega=1), (), np.array(-Mf * p.r_hub ** 2))
    return c.terms()


# ---------------------------------------------------------------------------------------------------
@dataclass
class KernelData:
    """Packed model data for ``pk_model`` (pipe_kernel.h)."""

    n: int
    terms: np.ndarray  # int32 (n_terms, TERM_INTS)
    mono: np.ndarray  # int32 (n_mono, len(SCALARS))
    coef: np.ndarray  # float64
    K_pea: np.ndarray  # (2n, 2) C order
    P_tip: np.ndarray
    G_tip: np.ndarray
    L: float
    capacitance: float
    U: float
    damping_beta: float
    v_max: float


def kernel_data(model) -> KernelData:
    """Pack the merged terms of ``model`` into the arrays of ``pk_model``."""
    n = model.n
    terms = residual_terms(model) + torque_terms(model)
    monos = sorted({t.mono for t in terms})
    rows, chunks, offset = [], [], 0
    for t in terms:
        args = list(t.args) + [-1] * (MAX_ARGS - len(t.args))
        mult = list(t.mult) + [0] * (MAX_ARGS - len(t.args))
        rows.append([t.out, len(t.args), *args, *mult, monos.index(t.mono), offset])
        flat = np.ascontiguousarray(t.tensor, float).ravel()
        chunks.append(flat)
        offset += flat.size
    p = model.params
    return KernelData(
        n=n, terms=np.array(rows, dtype=np.int32).reshape(-1, TERM_INTS),
        mono=np.array(monos, dtype=np.int32).reshape(-1, len(SCALARS)),
        coef=np.concatenate(chunks) if chunks else np.zeros(0),
        K_pea=np.ascontiguousarray(model.K_pea, float), P_tip=np.ascontiguousarray(model.P_tip, float),
        G_tip=np.ascontiguousarray(model.G_tip, float), L=float(p.L), capacitance=float(model.capacitance),
        U=float(p.U), damping_beta=float(p.damping_beta), v_max=float(p.v_max))


def scalars(Omega, Omega_dot, U, U_dot=0.0, F_tip=0.0, damping_beta=0.0) -> np.ndarray:
    return np.array([Omega, Omega_dot, U, U_dot, F_tip, damping_beta], float)


def evaluate(terms: list[Term], n: int, q, qd, qdd, s) -> tuple[np.ndarray, float]:
    """numpy evaluation of the terms: (residual without K_pea v_a, hub torque) at scalars s."""
    blocks = (q[:n], q[n:], qd[:n], qd[n:], qdd[:n], qdd[n:])
    R = np.zeros(2 * n)
    torque = 0.0
    for t in terms:
        val = t.tensor
        for a in reversed(t.args):
            val = val @ blocks[a]
        coef = math.prod(float(s[i]) ** e for i, e in enumerate(t.mono))
        if t.out == OUT_TORQUE:
            torque += coef * float(val[0])
        else:
            R[t.out * n:(t.out + 1) * n] += coef * val
    return R, torque
