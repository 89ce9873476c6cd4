"""Trial functions of seed Eq. (43) and the quadrature on which every shape-function integral is taken.

Seed Eq. (43), with xi = x / L:

    phi_i(xi) = xi^(1+i) {6 + i^2 (1 - xi)^2 + i [5 - 6 xi + xi^2]} / (i (1+i) (2+i) (3+i)),  i = 1..n

Each phi_i satisfies all four cantilever conditions phi(0) = phi'(0) = 0, phi''(1) = phi'''(1) = 0,
so the n functions span V_n = {p in P_(n+3): p(0) = p'(0) = p''(1) = p'''(1) = 0}. Their lowest powers
are xi^2 .. xi^(n+1), nearly collinear for large n, so the Gram matrices become ill-conditioned
(docs/model.md measures it). The ``modal`` basis spans exactly the same V_n: the Ritz eigenvectors of
the uniform cantilever inside V_n, built stably in a shifted-Legendre representation, mass-normalised
(int_0^1 psi^2 dxi = 1) and ordered by frequency. Same span, same physics, well conditioned.

Because every function of V_n has zero curvature and zero shear at the tip, a tip load (tip-mass
inertia, centrifugal tip tension, a tip force) is only approximated, and the error then decays
algebraically with n (about n^-3.5 with flow). The ``clamped`` basis is the admissible space of
Rayleigh-Ritz, {p in P_(n+1): p(0) = p'(0) = 0}, which imposes only the geometric conditions and
converges spectrally with tip loads; it is an option, not the seed's choice (docs/model.md).

Stiff piezo layers (``piezo_stiffness = true``) make EI and the mass per length jump at the patch
edges; the true deflection then has curvature kinks there, which no global polynomial has, and every
basis above converges only algebraically. The ``patch`` basis is made for that case: the n lowest
free-vibration modes of the actual non-rotating, flow-free structure (stepped EI and mass per length,
tip mass), each computed by Rayleigh-Ritz in the space of C1 piecewise polynomials with breaks at the
patch edges (degree ``n + PATCH_EXTRA_DEGREE`` per segment, only p(0) = p'(0) = 0 imposed), so
value and slope are continuous and curvature may jump where EI does. Without a stiff patch it is the
same construction on one segment: the uniform cantilever's (tip-mass) modes in a large admissible space.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import Legendre, Polynomial

BASES = ("seed", "modal", "clamped", "patch", "auto")
#: polynomial degree per segment of the ``patch`` basis above n (the space the modes are computed in)
PATCH_EXTRA_DEGREE = 8
#: What ``auto`` (the default everywhere: ``PipeModel``, ``pipe-cosim modes``, the monolithic runner and the
#: FMUs) resolves to: the ``patch`` basis, in every configuration. It converges in each of them (with stiff
#: layers, without layer stiffness, without a patch, layers over the whole length; docs/model.md section 7
#: and tests/test_basis_convergence.py), while the seed's Eq. (43) at n = 3 is 14 % stiff in the first
#: frequency and 3.3 times in the second when the layers have stiffness. One answer for every
#: configuration also keeps the FMU's coordinates (and so the controller gains) a build-time constant.
AUTO_BASIS = "patch"

_DOMAIN = [0.0, 1.0]


def seed_polynomials(n: int) -> list[Legendre]:
    """The n trial functions of seed Eq. (43) as polynomials in xi on [0, 1]."""
    funcs = []
    xi = Polynomial([0.0, 1.0])
    for i in range(1, n + 1):
        bracket = 6 + i**2 * (1 - xi) ** 2 + i * (5 - 6 * xi + xi**2)
        p = xi ** (1 + i) * bracket / (i * (1 + i) * (2 + i) * (3 + i))
        funcs.append(p.convert(kind=Legendre, domain=_DOMAIN))
    return funcs


def modal_polynomials(n: int) -> list[Legendre]:
    """An orthonormal basis of the seed's span V_n: the Ritz modes of the uniform cantilever in V_n."""
    return _ritz_modes(n, n + 3, natural_tip_conditions=True)


def clamped_polynomials(n: int) -> list[Legendre]:
    """Ritz modes of the uniform cantilever in {p in P_(n+1): p(0) = p'(0) = 0} (admissible space)."""
    return _ritz_modes(n, n + 1, natural_tip_conditions=False)


def _ritz_modes(n: int, deg: int, natural_tip_conditions: bool) -> list[Legendre]:
    # Constraint rows (value and slope at 0; curvature and third derivative at 1 if asked) of each
    # shifted Legendre polynomial P_k(2 xi - 1), k = 0..deg; their null space is the trial space.
    rows = [(0, 0.0), (1, 0.0)] + ([(2, 1.0), (3, 1.0)] if natural_tip_conditions else [])
    cons = np.zeros((len(rows), deg + 1))
    for k in range(deg + 1):
        pk = Legendre.basis(k, domain=_DOMAIN)
        for r, (order, at) in enumerate(rows):
            cons[r, k] = (pk.deriv(order) if order else pk)(at)
    _, _, vt = np.linalg.svd(cons)
    null = vt[len(rows):].T  # (deg+1, n): coefficient vectors of a basis of the trial space
    raw = [Legendre(null[:, j], domain=_DOMAIN) for j in range(n)]
    mass = _gram(raw, 0)
    stiff = _gram(raw, 2)
    # Generalised symmetric eigenproblem stiff v = lam mass v, solved via Cholesky of mass.
    chol = np.linalg.cholesky(mass)
    ci = np.linalg.inv(chol)
    lam, vec = np.linalg.eigh(ci @ stiff @ ci.T)
    coeffs = ci.T @ vec  # mass-orthonormal combinations, ordered by frequency
    funcs = []
    for j in range(n):
        c = np.zeros(deg + 1)
        for k in range(n):
            c = c + coeffs[k, j] * _padded(raw[k], deg + 1)
        f = Legendre(c, domain=_DOMAIN)
        if f(1.0) < 0:  # sign convention: positive tip value
            f = -f
        funcs.append(f)
    return funcs


def _padded(p: Legendre, size: int) -> np.ndarray:
    c = np.zeros(size)
    c[: len(p.coef)] = p.coef
    return c


def _gram(funcs: list[Legendre], order: int) -> np.ndarray:
    """int_0^1 f_a^(order) f_b^(order) dxi by Gauss-Legendre quadrature (exact for polynomials)."""
    deg = max(len(f.coef) for f in funcs)
    xg, wg = np.polynomial.legendre.leggauss(deg + 2)
    x = 0.5 * (xg + 1.0)
    w = 0.5 * wg
    vals = np.array([f.deriv(order)(x) if order else f(x) for f in funcs])
    return (vals * w) @ vals.T


def resolve_basis(basis: str) -> str:
    """The basis name ``basis`` stands for (``auto`` -> ``AUTO_BASIS``); rejects unknown names."""
    if basis not in BASES:
        raise ValueError(f"basis {basis!r} is not accepted; accepted: one of {', '.join(BASES)}")
    return AUTO_BASIS if basis == "auto" else basis


def trial_functions(n: int, basis: str = "auto", structure: "Structure | None" = None) -> tuple[str, list]:
    """Return (resolved basis name, functions) for n modes.

    The functions are numpy ``Legendre`` series on [0, 1] (``PiecewiseLegendre`` for ``patch``); all of
    them support ``f(xi)``, ``f.deriv(m)``, ``f * g`` and ``f.integ(lbnd=0.0)``. ``structure`` (required
    for ``patch``) gives the stepped section the patch modes are computed for.
    """
    basis = resolve_basis(basis)
    if basis == "patch":
        if structure is None:
            raise ValueError("the patch basis needs the structure (EI, mass per length, patch edges, tip mass)")
        return basis, patch_modes(n, structure)
    build = {"seed": seed_polynomials, "modal": modal_polynomials, "clamped": clamped_polynomials}[basis]
    return basis, build(n)


# ---------------------------------------------------------------------------------------------------
# piecewise polynomials and the patch basis
class PiecewiseLegendre:
    """A piecewise polynomial on [0, 1]: one ``Legendre`` series per segment [edges[i], edges[i+1]].

    Evaluation at a break point takes the segment on its right (the last segment at xi = 1); the
    functions of the patch basis are C1, so only derivatives of order >= 2 depend on that choice, and
    the model evaluates those at interior (Gauss) points only.
    """

    def __init__(self, edges, pieces: list[Legendre]):
        self.edges = np.asarray(edges, float)
        self.pieces = list(pieces)

    def __call__(self, xi):
        xi = np.asarray(xi, float)
        idx = np.clip(np.searchsorted(self.edges, xi, side="right") - 1, 0, len(self.pieces) - 1)
        out = np.empty(xi.shape)
        for i, piece in enumerate(self.pieces):
            mask = idx == i
            if np.any(mask):
                out[mask] = piece(xi[mask])
        return out

    def deriv(self, m: int = 1) -> "PiecewiseLegendre":
        return PiecewiseLegendre(self.edges, [p.deriv(m) for p in self.pieces])

    def __mul__(self, other: "PiecewiseLegendre") -> "PiecewiseLegendre":
        if not np.array_equal(self.edges, other.edges):
            raise ValueError("piecewise polynomials on different segments")
        return PiecewiseLegendre(self.edges, [a * b for a, b in zip(self.pieces, other.pieces)])

    def __neg__(self) -> "PiecewiseLegendre":
        return PiecewiseLegendre(self.edges, [-p for p in self.pieces])

    def integ(self, lbnd: float = 0.0) -> "PiecewiseLegendre":
        """The continuous antiderivative that vanishes at xi = 0."""
        if lbnd != 0.0:
            raise ValueError("only lbnd = 0 is supported")
        pieces, value = [], 0.0
        for a, b, p in zip(self.edges[:-1], self.edges[1:], self.pieces):
            prim = p.integ(lbnd=a, k=[value])
            pieces.append(prim)
            value = float(prim(b))
        return PiecewiseLegendre(self.edges, pieces)


@dataclass(frozen=True)
class Structure:
    """A stepped cantilever on xi in [0, 1] for the patch basis (any consistent units).

    ``edges``: segment ends 0 = e_0 < ... < e_S = 1; ``EI`` and ``mass`` (per unit length): one value
    per segment; ``tip_mass``: a point mass at xi = 1 in units of (mass per length) x (length);
    ``actuated``: the patch (xi_a, xi_b) whose layers bend the pipe, or None.
    """

    edges: tuple
    EI: tuple
    mass: tuple
    tip_mass: float = 0.0
    actuated: tuple | None = None  # (xi_a, xi_b) of the piezo patch, or None


def patch_modes(n: int, structure: Structure) -> list[PiecewiseLegendre]:
    """The n lowest modes of the stepped cantilever, by Ritz in C1 piecewise polynomials (docstring)."""
    edges = np.asarray(structure.edges, float)
    segs = len(edges) - 1
    deg = n + PATCH_EXTRA_DEGREE
    nc = deg + 1  # Legendre coefficients per segment
    dom = [(edges[i], edges[i + 1]) for i in range(segs)]
    unit = [[Legendre.basis(k, domain=list(d)) for k in range(nc)] for d in dom]
    # constraints on the stacked coefficients: w(0) = w'(0) = 0, value and slope continuous at the breaks
    rows = []
    for order in (0, 1):
        row = np.zeros(segs * nc)
        row[:nc] = [(f.deriv(order) if order else f)(0.0) for f in unit[0]]
        rows.append(row)
    for i in range(1, segs):
        for order in (0, 1):
            row = np.zeros(segs * nc)
            at = edges[i]
            row[(i - 1) * nc:i * nc] = [(f.deriv(order) if order else f)(at) for f in unit[i - 1]]
            row[i * nc:(i + 1) * nc] = [-(f.deriv(order) if order else f)(at) for f in unit[i]]
            rows.append(row)
    cons = np.array(rows)
    _, _, vt = np.linalg.svd(cons)
    null = vt[len(rows):].T  # (segs*nc, dim)
    # mass and stiffness of the raw basis, segment by segment (Gauss, exact for these polynomials)
    xg, wg = np.polynomial.legendre.leggauss(nc + 2)
    dim = null.shape[1]
    M = np.zeros((dim, dim))
    K = np.zeros((dim, dim))
    curvatures, weights = [], []  # per segment: raw functions' curvature at the Gauss points, and the weights
    for i, (a, b) in enumerate(dom):
        x = a + (b - a) * 0.5 * (xg + 1.0)
        w = (b - a) * 0.5 * wg
        V = np.array([f(x) for f in unit[i]]).T @ null[i * nc:(i + 1) * nc]
        C = np.array([f.deriv(2)(x) for f in unit[i]]).T @ null[i * nc:(i + 1) * nc]
        M += structure.mass[i] * (V * w[:, None]).T @ V
        K += structure.EI[i] * (C * w[:, None]).T @ C
        curvatures.append(C)
        weights.append(w)
    tip = np.array([f(1.0) for f in unit[-1]]) @ null[(segs - 1) * nc:]
    M += structure.tip_mass * np.outer(tip, tip)
    from scipy.linalg import eigh

    _, vec = eigh(K, M, subset_by_index=[0, n - 1])
    if structure.actuated is not None and n >= 2:
        # last function: the static shape of the patch's bending moment (curvature 1/EI on the patch, none
        # elsewhere), M-orthogonalised against the n - 1 lowest modes: modal truncation augmentation, so the
        # layers' static authority is exact and not approximated by a slowly converging modal sum
        a, b = structure.actuated
        # least squares for its coefficients in the raw space: its curvature, with w(0) = w'(0) = 0 built in
        # (the segments are split at the patch edges, so each is wholly on or off the patch)
        curv = np.concatenate([np.full(len(w), 1.0 / structure.EI[i] if a < 0.5 * (lo + hi) < b else 0.0)
                               for i, ((lo, hi), w) in enumerate(zip(dom, weights))])
        sq = np.sqrt(np.concatenate(weights))
        g, *_ = np.linalg.lstsq(np.vstack(curvatures) * sq[:, None], curv * sq, rcond=None)
        V = vec[:, : n - 1]
        g = g - V @ (V.T @ (M @ g))  # eigh's vectors are M-orthonormal
        vec = np.column_stack([V, g])
    funcs = []
    for j in range(n):
        c = null @ vec[:, j]
        f = PiecewiseLegendre(edges, [Legendre(c[i * nc:(i + 1) * nc], domain=list(d)) for i, d in enumerate(dom)])
        norm = math.sqrt(sum(float(((p * p).integ(lbnd=a))(b)) for p, (a, b) in zip(f.pieces, dom)))
        scale = (1.0 if f(np.array([1.0]))[0] >= 0 else -1.0) / norm  # int_0^1 psi^2 = 1, tip value > 0
        funcs.append(PiecewiseLegendre(edges, [p * scale for p in f.pieces]))
    return funcs


def gauss_segments(breaks: list[float], points_per_segment: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1] split at the given break points."""
    edges = sorted({0.0, 1.0, *[b for b in breaks if 0.0 < b < 1.0]})
    xg, wg = np.polynomial.legendre.leggauss(points_per_segment)
    xs, ws = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        xs.append(a + (b - a) * 0.5 * (xg + 1.0))
        ws.append((b - a) * 0.5 * wg)
    return np.concatenate(xs), np.concatenate(ws)


def evaluate(funcs: list[Legendre], xi: np.ndarray, order: int = 0) -> np.ndarray:
    """Matrix (len(xi), n) of the order-th xi-derivative of each function."""
    return np.stack([(f.deriv(order) if order else f)(xi) for f in funcs], axis=1)


def slope_gram_running(funcs: list[Legendre], xi: np.ndarray) -> np.ndarray:
    """H(xi)_ab = int_0^xi phi_a'(t) phi_b'(t) dt (xi-derivatives), shape (len(xi), n, n), exact."""
    n = len(funcs)
    d = [f.deriv(1) for f in funcs]
    out = np.empty((len(xi), n, n))
    for a in range(n):
        for b in range(a, n):
            prim = (d[a] * d[b]).integ(lbnd=0.0)
            out[:, a, b] = out[:, b, a] = prim(xi)
    return out
