"""Independent solutions of the limiting-case PDEs/ODEs, for the benchmark tests.

Nothing here imports ``fmu_plant``: every solver works from the governing equation written out below
(characteristic determinants, closed forms, shooting with ``scipy.integrate.solve_ivp``), so that the
benchmarks compare the model with physics, not with itself.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

# ------------------------------------------------------------------------------------------------
# Uniform cantilever: cos(lam) cosh(lam) + 1 = 0
# ------------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def cantilever_lambdas(k: int = 3) -> tuple[float, ...]:
    """First k roots of cos(l) cosh(l) = -1, written as cos(l) + 1/cosh(l) = 0 (well scaled)."""
    out = []
    for j in range(1, k + 1):
        centre = (j - 0.5) * math.pi
        out.append(brentq(lambda l: math.cos(l) + 1.0 / math.cosh(l), centre - 1.2, centre + 1.2,
                          xtol=1e-15, rtol=1e-15))
    return tuple(out)


# ------------------------------------------------------------------------------------------------
# Cantilevered pipe conveying fluid (Gregory & Paidoussis 1966), exact characteristic determinant.
#
#   eta'''' + u^2 eta'' + 2 sqrt(beta) u eta_dot' + eta_ddot = 0 ,  xi in [0, 1]
#   eta(0) = eta'(0) = 0 ,  eta''(1) = eta'''(1) = 0
#
# eta = Y(xi) exp(i w tau):  Y'''' + u^2 Y'' + 2 i sqrt(beta) u w Y' - w^2 Y = 0,  Y = sum A_j exp(k_j xi)
# with k_j the four roots of k^4 + u^2 k^2 + 2 i sqrt(beta) u w k - w^2 = 0. The boundary conditions
# give a 4x4 matrix with columns (1, k_j, k_j^2 e^k_j, k_j^3 e^k_j). Its determinant is antisymmetric
# in the k_j (a reorder of numpy's roots flips its sign), so it is divided by the Vandermonde product
# prod_{i<j} (k_j - k_i): the quotient is a symmetric function of the roots, hence analytic in w and
# independent of the root order. Instability: Im(w) < 0 (growth exp(-Im(w) tau)).
# Time scale: tau = t sqrt(EI / ((m + M) L^4)), so a model eigenvalue lambda (rad/s) corresponds to
# w = -i lambda L^2 sqrt((m + M) / EI).
# ------------------------------------------------------------------------------------------------


def pipe_determinant(w: complex, u: float, beta: float) -> complex:
    sb = math.sqrt(beta)
    k = np.roots([1.0, 0.0, u * u, 2j * sb * u * w, -w * w])
    ek = np.exp(k)
    A = np.array([np.ones(4, complex), k, k**2 * ek, k**3 * ek])
    vander = 1.0 + 0j
    for i in range(4):
        for j in range(i + 1, 4):
            vander *= k[j] - k[i]
    # Scale by exp(-max Re k) so that the value stays O(1) for larger |w|.
    return np.linalg.det(A) / vander * np.exp(-np.max(k.real))


def pipe_root(w0: complex, u: float, beta: float, tol: float = 1e-13, max_iter: int = 60) -> complex:
    """A root w of the determinant near w0 (complex secant iterations)."""
    f = lambda w: pipe_determinant(w, u, beta)
    x0, x1 = complex(w0), complex(w0) * (1 + 1e-4) + 1e-4
    f0, f1 = f(x0), f(x1)
    for _ in range(max_iter):
        if f1 == f0:
            break
        x2 = x1 - f1 * (x1 - x0) / (f1 - f0)
        x0, f0 = x1, f1
        x1, f1 = x2, f(x2)
        if abs(x1 - x0) <= tol * max(1.0, abs(x1)):
            return x1
    raise RuntimeError(f"pipe determinant: no convergence near w0 = {w0} (u = {u}, beta = {beta})")


def pipe_branch(mode: int, beta: float, u_values) -> np.ndarray:
    """Follow the mode-th root (1-based, w = lambda_k^2 at u = 0) along increasing u by continuation."""
    lam = cantilever_lambdas(mode)[mode - 1]
    w = complex(lam * lam)
    out = []
    prev = None
    for u in u_values:
        guess = w if prev is None else 2 * w - prev  # linear extrapolation
        w_new = pipe_root(guess, u, beta)
        prev, w = w, w_new
        out.append(w_new)
    return np.array(out)


def _crossing_near(mode, beta, u_lo, w_lo, u_hi, w_hi):
    """u in [u_lo, u_hi] where Im(w) of the branch changes sign; branch followed from (u_lo, w_lo)."""
    cache = {u_lo: w_lo, u_hi: w_hi}

    def im_w(u):
        # start from the nearest already known point of the branch
        nearest = min(cache, key=lambda v: abs(v - u))
        w = pipe_root(cache[nearest], u, beta)
        cache[u] = w
        return w.imag

    u_c = brentq(im_w, u_lo, u_hi, xtol=1e-13, rtol=1e-13)
    return u_c, pipe_root(cache[min(cache, key=lambda v: abs(v - u_c))], u_c, beta)


@functools.lru_cache(maxsize=None)
def pipe_flutter_onset(beta: float, modes: int = 4, u_max: float = 12.0, du: float = 0.02):
    """Lowest u where one of the first ``modes`` branches crosses into Im(w) < 0.

    Returns (u_cr, w_cr, mode, crossings) with crossings = [(mode, u, w, direction)] for every sign
    change of Im(w) found on [0, u_max] (direction -1: destabilising, +1: restabilising).
    """
    u = np.arange(0.0, u_max + 0.5 * du, du)
    branches = np.array([pipe_branch(mode, beta, u) for mode in range(1, modes + 1)])
    # Guard against the continuation jumping onto another branch: the tracked roots must stay
    # distinct, also from each other's mirror images -conj(w) (the spectrum is symmetric about
    # the imaginary axis; a branch that is overdamped may legitimately sit on the mirror image
    # of itself, so only distinct branches are compared).
    for i in range(modes):
        for j in range(i + 1, modes):
            gap = np.minimum(np.abs(branches[i] - branches[j]), np.abs(branches[i] + np.conj(branches[j])))
            if np.min(gap[1:]) < 1e-6:
                raise RuntimeError(f"pipe branches {i + 1} and {j + 1} merged (beta = {beta})")
    crossings = []
    for mode in range(1, modes + 1):
        ws = branches[mode - 1]
        im = ws.imag
        for i in np.flatnonzero(np.sign(im[1:]) != np.sign(im[:-1])):
            if i == 0:
                continue  # u = 0: Im(w) = 0 exactly (conservative)
            uc, wc = _crossing_near(mode, beta, u[i], ws[i], u[i + 1], ws[i + 1])
            crossings.append((mode, uc, wc, -1 if im[i] > 0 else +1))
    destab = [c for c in crossings if c[3] == -1]
    first = min(destab, key=lambda c: c[1])
    return first[1], first[2], first[0], tuple(crossings)


# ------------------------------------------------------------------------------------------------
# Rotating cantilever (inextensible Euler-Bernoulli, no flow), lateral motion in the plane of rotation.
#
#   EI W'''' - (T W')' - mu (w^2 + Omega^2) W = 0 ,   T(x) = mu Omega^2 [r (L - x) + (L^2 - x^2)/2]
#                                                            + m_tip Omega^2 (r + L)
#   W(0) = W'(0) = 0 ,  W''(L) = 0 ,  EI W'''(L) - T(L) W'(L) + m_tip (w^2 + Omega^2) W(L) = 0
#
# Nondimensional (xi = x/L, gamma^2 = mu Omega^2 L^4 / EI, delta = r/L, alpha = m_tip/(mu L),
# wbar = w sqrt(mu L^4 / EI), lam = wbar^2):
#   W'''' - t W'' - t' W' - (lam + s g2) W = 0,  t = g2 [delta (1 - xi) + (1 - xi^2)/2 + alpha (1 + delta)]
#   W'''(1) - t(1) W'(1) + alpha (lam + s g2) W(1) = 0
# with s = 1 (chordwise, in-plane: the centrifugal in-plane softening) or s = 0 (flapwise).
# Shooting from xi = 0 with (W'', W''') = (1, 0) and (0, 1); the 2x2 determinant of the two tip
# conditions vanishes at an eigenvalue.
# ------------------------------------------------------------------------------------------------


def _rot_rhs_factory(lam, g2, delta, alpha, s):
    c = lam + s * g2
    t_tip = g2 * alpha * (1.0 + delta)

    def rhs(xi, y):
        t = g2 * (delta * (1.0 - xi) + 0.5 * (1.0 - xi * xi)) + t_tip
        tp = -g2 * (delta + xi)
        # y = [W, W', W'', W'''] for the two shooting solutions stacked
        return np.array([y[1], y[2], y[3], t * y[2] + tp * y[1] + c * y[0],
                         y[5], y[6], y[7], t * y[6] + tp * y[5] + c * y[4]])

    return rhs


def rotating_determinant(wbar: float, gamma: float, delta: float, alpha: float, flapwise: bool = False,
                         rtol: float = 1e-12) -> float:
    lam = wbar * wbar
    g2 = gamma * gamma
    s = 0.0 if flapwise else 1.0
    rhs = _rot_rhs_factory(lam, g2, delta, alpha, s)
    y0 = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0])
    sol = solve_ivp(rhs, (0.0, 1.0), y0, method="DOP853", rtol=rtol, atol=1e-14)
    y = sol.y[:, -1]
    t1 = g2 * alpha * (1.0 + delta)
    c = alpha * (lam + s * g2)
    b1 = (y[2], y[3] - t1 * y[1] + c * y[0])
    b2 = (y[6], y[7] - t1 * y[5] + c * y[4])
    return (b1[0] * b2[1] - b1[1] * b2[0]) / (1.0 + abs(y[0]) * abs(y[4]))


@functools.lru_cache(maxsize=None)
def rotating_frequencies(gamma: float, delta: float, alpha: float, count: int = 3, flapwise: bool = False,
                         step: float = 0.5) -> tuple[float, ...]:
    """First ``count`` nondimensional frequencies wbar by a sign scan of the shooting determinant plus
    Brent refinement. The scan starts at wbar = 0 (flapwise) or just above it and steps by ``step``,
    finer than half the smallest spacing of the roots for the cases used here (checked by the test)."""
    f = lambda wb: rotating_determinant(wb, gamma, delta, alpha, flapwise)
    roots = []
    a = 1e-3
    fa = f(a)
    while len(roots) < count:
        b = a + step
        fb = f(b)
        if fa == 0.0:
            roots.append(a)
        elif fa * fb < 0:
            roots.append(brentq(f, a, b, xtol=1e-13, rtol=1e-13))
        a, fa = b, fb
        if a > 500:
            raise RuntimeError("rotating_frequencies: roots not found")
    return tuple(roots)


# ------------------------------------------------------------------------------------------------
# Static lateral deflection of the rotating pipe conveying fluid (linear BVP, dimensional):
#
#   EI w'''' + M U^2 w'' - (T w')' - mu Omega^2 w = q(x)
#   w(0) = w'(0) = 0 ,  w''(L) = 0 ,  EI w'''(L) - T(L) w'(L) + m_tip Omega^2 w(L) = -P
#
# (P: external lateral tip force in +j; q: lateral load per unit length in +j.) Linear, solved exactly
# by superposition: one particular solution plus two homogeneous ones from x = 0, each by solve_ivp.
# ------------------------------------------------------------------------------------------------


def static_lateral(L, EI, mu, Omega, r, m_tip, MU2, q, P, rtol=1e-12, x_eval=None):
    """Return w(L) (and w at x_eval if given) of the static BVP above; q is a callable q(x) or a number."""
    qf = q if callable(q) else (lambda x, q0=float(q): q0)
    Om2 = Omega * Omega
    T_tip = m_tip * Om2 * (r + L)

    def T(x):
        return mu * Om2 * (r * (L - x) + 0.5 * (L * L - x * x)) + T_tip

    def rhs(x, y):
        Tx, Tp = T(x), -mu * Om2 * (r + x)
        out = np.empty(12)
        for j, forced in ((0, 1.0), (4, 0.0), (8, 0.0)):
            w, w1, w2, w3 = y[j:j + 4]
            out[j:j + 4] = (w1, w2, w3, (Tx * w2 + Tp * w1 + mu * Om2 * w - MU2 * w2 + forced * qf(x)) / EI)
        return out

    scale = EI / L**2
    y0 = np.zeros(12)
    y0[4 + 2] = 1.0 / L  # homogeneous 1: w''(0) = 1/L
    y0[8 + 3] = 1.0 / L**2  # homogeneous 2: w'''(0) = 1/L^2
    sol = solve_ivp(rhs, (0.0, L), y0, method="DOP853", rtol=rtol, atol=1e-16, dense_output=True)
    y = sol.y[:, -1]

    def bcs(j):
        w, w1, w2, w3 = y[j:j + 4]
        return np.array([w2, (EI * w3 - T(L) * w1 + m_tip * Om2 * w) / scale])

    A = np.column_stack([bcs(4), bcs(8)])
    rhs_bc = -bcs(0) + np.array([0.0, -P / scale])
    c = np.linalg.solve(A, rhs_bc)
    wL = y[0] + c[0] * y[4] + c[1] * y[8]
    if x_eval is None:
        return wL
    Y = sol.sol(np.asarray(x_eval, float))
    return wL, Y[0] + c[0] * Y[4] + c[1] * Y[8]


def static_lateral_bvp(L, EI, mu, Omega, r, m_tip, MU2, q0, P, tol=1e-10):
    """Same BVP as ``static_lateral`` (uniform load q0), by collocation (scipy solve_bvp): a second,
    unrelated numerical method, to cross-check the shooting solution."""
    from scipy.integrate import solve_bvp

    Om2 = Omega * Omega
    T_tip = m_tip * Om2 * (r + L)

    def T(x):
        return mu * Om2 * (r * (L - x) + 0.5 * (L * L - x * x)) + T_tip

    def fun(x, y):
        Tp = -mu * Om2 * (r + x)
        return np.vstack([y[1], y[2], y[3],
                          (T(x) * y[2] + Tp * y[1] + mu * Om2 * y[0] - MU2 * y[2] + q0) / EI])

    def bc(ya, yb):
        return np.array([ya[0], ya[1], yb[2], EI * yb[3] - T(L) * yb[1] + m_tip * Om2 * yb[0] + P])

    x = np.linspace(0.0, L, 201)
    sol = solve_bvp(fun, bc, x, np.zeros((4, x.size)), tol=tol, max_nodes=200000)
    if not sol.success:
        raise RuntimeError(sol.message)
    return float(sol.sol(L)[0])


# ------------------------------------------------------------------------------------------------
# Spin-up transient of a rotating cantilever (Kane, Ryan & Banerjee 1987; Yoo, Ryan & Scott 1995),
# linear chordwise model with geometric (centrifugal) stiffening and the Euler load of the hub:
#
#   mu w_tt + EI w'''' - (T(x, t) w')' - mu Omega^2 w = -mu Omega_dot (r + x),
#   T = mu Omega^2 [r (L - x) + (L^2 - x^2) / 2],   w(0) = w'(0) = 0, w''(L) = w'''(L) = 0,
#
# in the exact cantilever modes psi_k (cos/cosh form, int_0^L psi_k^2 = L) and integrated by solve_ivp.
# Inextensible and linear: the model's axial stretch, its Coriolis coupling and the foreshortening
# nonlinearity are absent, so agreement is expected to O(w^2 / L^2) and O(Omega^2 mu L^2 / EA).
# ------------------------------------------------------------------------------------------------


def cantilever_mode(lam: float, x: np.ndarray, L: float, order: int = 0) -> np.ndarray:
    """Exact clamped-free mode shape (or its derivative) with int_0^L psi^2 dx = L."""
    s = (math.sinh(lam) - math.sin(lam)) / (math.cosh(lam) + math.cos(lam))
    z = lam * x / L
    c = (lam / L) ** order
    funcs = {0: (np.cosh, np.cos, np.sinh, np.sin), 1: (np.sinh, lambda v: -np.sin(v), np.cosh, np.cos),
             2: (np.cosh, lambda v: -np.cos(v), np.sinh, lambda v: -np.sin(v))}[order]
    ch, co, sh, si = funcs
    return c * ((ch(z) - co(z)) - s * (sh(z) - si(z)))


def spinup_tip_history(L, EI, mu, r, omega_final, t_spinup, times, n_modes=6):
    """Tip deflection w(L, t) at the given times for the smooth spin-up profile."""
    lams = cantilever_lambdas(n_modes)
    xg, wg = np.polynomial.legendre.leggauss(200)
    x = 0.5 * L * (xg + 1.0)
    w = 0.5 * L * wg
    psi = np.array([cantilever_mode(l, x, L) for l in lams])
    dpsi = np.array([cantilever_mode(l, x, L, 1) for l in lams])
    mass = mu * (psi * w) @ psi.T
    k_el = EI * np.diag([(l / L) ** 4 * L for l in lams])
    tension_shape = mu * (r * (L - x) + 0.5 * (L * L - x * x))  # T / Omega^2
    k_geo = (dpsi * (tension_shape * w)) @ dpsi.T - mass
    load_shape = -mu * (psi * ((r + x) * w)).sum(axis=1)  # times Omega_dot
    tip = np.array([cantilever_mode(l, np.array([L]), L)[0] for l in lams])
    minv = np.linalg.inv(mass)

    def hub(t):
        if t >= t_spinup:
            return omega_final, 0.0
        a = 2.0 * math.pi * t / t_spinup
        return (omega_final * (t / t_spinup - math.sin(a) / (2.0 * math.pi)),
                omega_final / t_spinup * (1.0 - math.cos(a)))

    def rhs(t, y):
        eta, deta = y[:n_modes], y[n_modes:]
        om, omd = hub(t)
        return np.concatenate([deta, minv @ (omd * load_shape - (k_el + om * om * k_geo) @ eta)])

    sol = solve_ivp(rhs, (0.0, float(times[-1])), np.zeros(2 * n_modes), method="DOP853", t_eval=times,
                    rtol=1e-10, atol=1e-13, max_step=t_spinup / 50)
    return tip @ sol.y[:n_modes]


# ------------------------------------------------------------------------------------------------
# Stepped cantilever (piecewise-uniform EI and mass per length, e.g. a pipe under stiff piezo layers),
# in the state y = (w, w', M, S) with the bending moment M = EI w'' (continuous across a step in EI):
#
#   w' = y1,  y1' = M / EI(x),  M' = S + T(x) w',  S' = q(x) - M U^2 M / EI(x) + mu(x) (Omega^2 + s w^2) w
#
# which is (EI w'')'' + M U^2 w'' - (T w')' - mu Omega^2 w = q, or, with q = 0, Omega = 0, U = 0,
# s = 1, the free vibration M'' = mu w^2 w. Ends: w(0) = w'(0) = 0; M(L) = 0 and
# S(L) + m_tip (Omega^2 + s w^2) w(L) = -P (S = M' - T w' is the lateral shear with the tension's part).
# Static: segments integrated one after the other with solve_ivp (the tension varies along x);
# superposition from (M, S)(0) = (1, 0) and (0, 1). Free vibration: exact segment transfer matrices.
# ------------------------------------------------------------------------------------------------


def _stepped_shoot(segments, m_tip, w2, Omega, r, MU2, q, rtol=1e-12):
    """Tip states of the particular (load q) and the two homogeneous solutions; segments: (length, EI, mu)."""
    Om2 = Omega * Omega
    L = sum(s[0] for s in segments)
    starts = np.cumsum([0.0] + [s[0] for s in segments])

    def T(x):  # tension from the centrifugal load of everything outboard of x
        t = m_tip * Om2 * (r + L)
        for (length, _, mu), a in zip(segments, starts[:-1]):
            lo, hi = max(a, x), a + length
            if hi > lo:
                t += mu * Om2 * (r * (hi - lo) + 0.5 * (hi * hi - lo * lo))
        return t

    y = np.zeros(12)
    y[4 + 2] = 1.0
    y[8 + 3] = 1.0
    for (length, EI, mu), a in zip(segments, starts[:-1]):
        def rhs(x, v, EI=EI, mu=mu):
            out = np.empty(12)
            Tx = T(x)
            for j, forced in ((0, 1.0), (4, 0.0), (8, 0.0)):
                w, w1, M, S = v[j:j + 4]
                out[j:j + 4] = (w1, M / EI, S + Tx * w1, forced * q - MU2 * M / EI + mu * (Om2 + w2) * w)
            return out

        y = solve_ivp(rhs, (a, a + length), y, method="DOP853", rtol=rtol, atol=1e-30).y[:, -1]
    tip = lambda j: np.array([y[j + 2], y[j + 3] + m_tip * (Om2 + w2) * y[j]])  # noqa: E731
    return y, tip


def stepped_static_tip(segments, m_tip=0.0, Omega=0.0, r=0.0, MU2=0.0, q=0.0, P=0.0) -> float:
    """w(L) of the static BVP above (uniform load q per length, tip force P, both in +j)."""
    y, tip = _stepped_shoot(segments, m_tip, 0.0, Omega, r, MU2, q)
    A = np.column_stack([tip(4), tip(8)])
    c = np.linalg.solve(A, -tip(0) + np.array([0.0, -P]))
    return float(y[0] + c[0] * y[4] + c[1] * y[8])


def stepped_frequencies(segments, m_tip=0.0, count=3, w_max=None, samples=600) -> list[float]:
    """The lowest natural frequencies (rad/s) of the non-rotating stepped cantilever.

    Free vibration has constant coefficients on each segment, so the transfer over a segment is the
    matrix exponential of y' = A y (scipy.linalg.expm), exact; the 2x2 tip determinant of the two
    solutions from the root is bracketed on a geometric grid and refined with brentq."""
    from scipy.linalg import expm

    def det(w):
        y = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])  # (w, w', M, S) from (M, S)(0)
        for length, EI, mu in segments:
            A = np.array([[0, 1, 0, 0], [0, 0, 1 / EI, 0], [0, 0, 0, 1], [mu * w * w, 0, 0, 0]], float)
            y = expm(A * length) @ y
        tip = np.vstack([y[2], y[3] + m_tip * w * w * y[0]])
        return tip[0, 0] * tip[1, 1] - tip[0, 1] * tip[1, 0]

    if w_max is None:  # the bare-pipe cantilever's frequency of mode count + 2, with the softest section
        L = sum(s[0] for s in segments)
        ei = min(s[1] for s in segments)
        mu = max(s[2] for s in segments)
        w_max = ((count + 1.5) * math.pi) ** 2 * math.sqrt(ei / (mu * L**4))
    grid = np.geomspace(w_max * 1e-3, w_max, samples)
    vals = [det(w) for w in grid]
    roots = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if fa == 0.0 or fa * fb < 0.0:
            roots.append(brentq(det, a, b, xtol=1e-14, rtol=1e-14))
            if len(roots) == count:
                break
    if len(roots) < count:
        raise RuntimeError(f"found {len(roots)} of {count} frequencies below {w_max:g} rad/s")
    return roots


def tip_mass_cantilever_lambdas(R: float, count: int = 3) -> list[float]:
    """Roots of 1 + cos l cosh l + l R (cos l sinh l - sin l cosh l) = 0, R = m_tip / (mu L)
    (uniform cantilever with a tip mass; w = l^2 sqrt(EI / (mu L^4)))."""
    f = lambda lam: (1 + math.cos(lam) * math.cosh(lam) + lam * R * (math.cos(lam) * math.sinh(lam)  # noqa: E731
                                                                     - math.sin(lam) * math.cosh(lam))) / math.cosh(lam)
    grid = np.linspace(0.1, (count + 1) * math.pi, 4000)
    roots = []
    for a, b in zip(grid[:-1], grid[1:]):
        if f(a) * f(b) < 0:
            roots.append(brentq(f, a, b, xtol=1e-15))
    return roots[:count]
