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
"""
from __future__ import annotations

import numpy as np
from numpy.polynomial import Legendre, Polynomial

BASES = ("seed", "modal", "clamped", "auto")
#: ``auto`` uses the seed's polynomials up to this many modes and the modal basis above.
AUTO_SEED_MAX_MODES = 4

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


def trial_functions(n: int, basis: str = "auto") -> tuple[str, list[Legendre]]:
    """Return (resolved basis name, polynomials) for n modes."""
    if basis not in BASES:
        raise ValueError(f"basis {basis!r} is not accepted; accepted: one of {', '.join(BASES)}")
    if basis == "auto":
        basis = "seed" if n <= AUTO_SEED_MAX_MODES else "modal"
    build = {"seed": seed_polynomials, "modal": modal_polynomials, "clamped": clamped_polynomials}[basis]
    return basis, build(n)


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
