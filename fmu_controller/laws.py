"""Control laws of the piezo-actuated pipe, pure numpy (no FMI): passive, PD and the seed's adaptive-robust law.

Every law maps the plant's generalised coordinates and rates ``q = [q1 (stretch), q2 (lateral)]``,
``qd`` (2n each) to the actuator voltages ``v_a`` (one per piezo layer), saturated at ``+-v_max``.
The controller FMUs (``fmu_controller/fmu*.py``) are thin adapters over these classes.

Sign convention (checked against the plant). The plant residual is
``M qdd + f(q, qd) + K_pea v_a = 0`` (seed Eq. 15), so the generalised control force on the pipe is
``F = -K_pea v_a``. The laws compute a desired generalised force ``-g`` and realise it with the
Moore-Penrose pseudo-inverse, ``v_a = sat(pinv(K_pea) g)``, giving (before saturation)
``F = -P g`` with ``P = K_pea pinv(K_pea)`` the orthogonal projector on the actuated subspace
range(K_pea). With ``g = kp q + kd qd`` (PD) or ``g = K_D sigma - u0`` (adaptive-robust, seed Eq. 20
with the pseudo-inverse) the force is restoring and dissipative on that subspace; the seed's Lyapunov
argument (Eqs. 30-37) therefore holds only for the projected error, and not at all while a channel is
saturated (DESIGN.md section 3). ``tests/test_control_laws.py`` checks the sign with a static analysis
of the plant.

Adaptive-robust law (seed Eqs. 20-29, corrected as in DESIGN.md section 3)::

    sigma   = qd + Lambda q                         (Eq. 22 corrected: xi_dot = -Lambda q)
    e       = [q, qd],  S = [1, |e|, |e|^2]         (Eq. 27)
    beta    = S mu_hat                              (Eq. 29)
    u0      = -(beta^2 / (eps + beta |sigma|)) sigma (Eq. 25)
    v_a     = sat_vmax(pinv(K_pea) (K_D sigma - u0)) (Eq. 20, pseudo-inverse + saturation)
    mu_hat' = +gamma S^T |sigma|                    (Eq. 28 with the sign corrected: the bound grows)
    eps'    = -K_eps eps,  eps(t0) = epsilon0       (below Eq. 34)

Internal states are integrated exactly for inputs held constant over a step (zero-order hold, as in a
co-simulation step): eps analytically from the reset time, mu_hat by the exact integral of a constant
rate. Gains K_D, Lambda are scalars or per-coordinate vectors (diagonal matrices), gamma a scalar or a
3-vector (diagonal). The defaults come from ``fmu_controller/data/gains.json`` (``default_gains``), one set per basis and n:
gains act on the coordinates of one trial-function basis.
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np

GAINS_FILE = Path(__file__).with_name("data") / "gains.json"
#: The file's content when this module was imported. Inside an FMU the module's directory is the importer's
#: extraction directory, which may be gone when a later instance of the same FMU reuses the loaded module.
_GAINS_AT_IMPORT = GAINS_FILE.read_text() if GAINS_FILE.is_file() else None


def _gains_data() -> dict:
    try:
        return json.loads(GAINS_FILE.read_text())
    except FileNotFoundError:
        if _GAINS_AT_IMPORT is None:
            raise ControlLawError(f"the gains file {GAINS_FILE} is missing") from None
        return json.loads(_GAINS_AT_IMPORT)

__all__ = [
    "ControlLawError", "ControlLaw", "PassiveLaw", "PDLaw", "AdaptiveRobustLaw",
    "nominal_actuator_matrix", "default_gains", "default_law_gains", "gain_sets", "GAINS_FILE",
]


class ControlLawError(ValueError):
    """A gain, argument or input of a control law outside its accepted range (names it and the range)."""


# ---------------------------------------------------------------------------------------------------
# argument checking
def _reject(name, value, accepted):
    raise ControlLawError(f"{name} = {value!r} is not accepted; accepted: {accepted}")


def _positive_scalar(name, value, allow_zero=False):
    accepted = "a finite number >= 0" if allow_zero else "a finite number > 0"
    if isinstance(value, bool):
        _reject(name, value, accepted)
    try:
        x = float(value)
    except (TypeError, ValueError):
        _reject(name, value, accepted)
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        _reject(name, value, accepted)
    return x


def _diag_gain(name, value, size, allow_zero=False, allow_scalar=True):
    """A scalar or a length-``size`` vector of finite numbers > 0 (>= 0 with allow_zero); returns (size,)."""
    sign = ">= 0" if allow_zero else "> 0"
    what = f"a finite number {sign} or a vector of {size} such numbers" if allow_scalar else \
        f"a vector of {size} finite numbers {sign}"
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        _reject(name, value, what)
    if isinstance(value, bool) or arr.ndim > 1 or (arr.ndim == 0 and not allow_scalar) or \
            (arr.ndim == 1 and arr.shape[0] != size):
        _reject(name, value, what)
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (not allow_zero and np.any(arr == 0)):
        _reject(name, value, what)
    return np.broadcast_to(arr, (size,)).copy()


def _actuator_matrix(K_pea):
    try:
        K = np.array(K_pea, dtype=float)
    except (TypeError, ValueError):
        _reject("K_pea", K_pea, "a real (2n, N) actuator matrix")
    if K.ndim != 2 or K.shape[0] < 2 or K.shape[0] % 2 or K.shape[1] < 1:
        _reject("K_pea", f"array of shape {K.shape}", "a (2n, N) matrix, 2n even, N >= 1 voltage channels")
    if not np.all(np.isfinite(K)):
        _reject("K_pea", "a matrix with non-finite entries", "finite entries")
    if not np.any(K):
        _reject("K_pea", "the zero matrix", "a matrix with at least one nonzero entry (a piezo patch)")
    return K


def _time(name, value):
    if isinstance(value, bool):
        _reject(name, value, "a finite time in s")
    try:
        t = float(value)
    except (TypeError, ValueError):
        _reject(name, value, "a finite time in s")
    if not math.isfinite(t):
        _reject(name, value, "a finite time in s")
    return t


# ---------------------------------------------------------------------------------------------------
class ControlLaw:
    """Interface: ``output`` (no state change), ``advance`` (integrate internal states), state get/set.

    ``q`` and ``qd`` are the plant's 2n generalised coordinates and rates ``[q1, q2]``.
    """

    n_channels: int
    t: float
    v_max: float = math.inf

    def __init__(self, n_channels: int, ndof: int | None = None):
        if isinstance(n_channels, bool) or not isinstance(n_channels, (int, np.integer)) or n_channels < 1:
            _reject("n_channels", n_channels, "an integer >= 1")
        self.n_channels = int(n_channels)
        self.ndof = ndof  # None: any length of q (the passive law does not read it)
        self.t = 0.0
        self.t0 = 0.0

    # -- interface ------------------------------------------------------------------------------
    def reset(self, t0: float = 0.0) -> None:
        """Back to the initial internal state at time t0."""
        self.t0 = self.t = _time("t0", t0)

    def output(self, q, qd) -> np.ndarray:
        """Actuator voltages v_a (n_channels,) for the current internal state; no state change."""
        raise NotImplementedError

    def advance(self, t_new: float, q, qd) -> None:
        """Integrate the internal states from ``self.t`` to ``t_new`` with (q, qd) held constant."""
        self._step_length(t_new)
        self.t = float(t_new)

    def get_state(self) -> dict:
        """Deep copy of the whole internal state."""
        return copy.deepcopy({"t": self.t, "t0": self.t0})

    def set_state(self, state: dict) -> None:
        """Restore a state from ``get_state`` (deep-copied, the argument is not kept)."""
        s = copy.deepcopy(dict(state))
        self.t, self.t0 = float(s["t"]), float(s["t0"])

    # -- helpers --------------------------------------------------------------------------------
    def _step_length(self, t_new) -> float:
        t_new = _time("t_new", t_new)
        dt = t_new - self.t
        if dt < 0:
            _reject("t_new", t_new, f"a time >= the law's current time t = {self.t!r} s")
        return dt

    def _inputs(self, q, qd):
        """(q, qd, |e|^2) with e = [q, qd]; rejects wrong shapes and non-finite entries by name."""
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        m = self.ndof
        if m is not None and (q.shape != (m,) or qd.shape != (m,)):
            _reject("q, qd", f"arrays of shapes {q.shape}, {qd.shape}", f"two vectors of {m} entries")
        e2 = float(q @ q + qd @ qd)
        if not math.isfinite(e2):  # one dot product checks both; name the first bad entry
            for name, x in (("q", q), ("qd", qd)):
                bad = np.flatnonzero(~np.isfinite(x))
                if bad.size:
                    k = int(bad[0])
                    _reject(f"{name}[{k + 1}]", float(x[k]), "a finite number")
            _reject("q, qd", "vectors with |[q, qd]|^2 overflowing", "finite vectors of moderate size")
        return q, qd, e2


class PassiveLaw(ControlLaw):
    """Zero volts on every channel: the uncontrolled twin."""

    def __init__(self, n_channels: int = 2):
        super().__init__(n_channels)
        self._zero = np.zeros(self.n_channels)

    def output(self, q, qd) -> np.ndarray:
        return self._zero.copy()


class _PinvLaw(ControlLaw):
    """Common part of the laws that realise a generalised force through pinv(K_pea) and saturate."""

    def __init__(self, K_pea, v_max):
        K = _actuator_matrix(K_pea)
        super().__init__(K.shape[1], K.shape[0])
        self.K_pea = K
        self.K_pinv = np.linalg.pinv(K)
        self.v_max = _positive_scalar("v_max", v_max)

    def _voltage(self, g):
        # F = -K_pea v_a = -P g on the actuated subspace (module docstring)
        v = self.K_pinv @ g
        np.clip(v, -self.v_max, self.v_max, out=v)
        return v


class PDLaw(_PinvLaw):
    """v_a = sat(pinv(K_pea) (kp q + kd qd)): generalised force -P (kp q + kd qd), restoring and dissipative.

    kp (N/m), kd (N s/m): scalars or per-coordinate vectors (length 2n), >= 0; defaults for ``basis``.
    """

    def __init__(self, K_pea, v_max=200.0, kp=None, kd=None, basis="auto"):
        super().__init__(K_pea, v_max)
        n = self.ndof // 2
        if kp is None or kd is None:  # defaults for the coordinates of ``basis`` (K_pea must be in it too)
            d = default_gains(n, basis)["pd"]
            kp = d["kp"] if kp is None else kp
            kd = d["kd"] if kd is None else kd
        self.kp = _diag_gain("kp", kp, self.ndof, allow_zero=True)
        self.kd = _diag_gain("kd", kd, self.ndof, allow_zero=True)

    def output(self, q, qd) -> np.ndarray:
        q, qd, _ = self._inputs(q, qd)
        return self._voltage(self.kp * q + self.kd * qd)


class AdaptiveRobustLaw(_PinvLaw):
    """The seed's adaptive-robust law (Eqs. 20-29) with the corrections of DESIGN.md section 3.

    Arguments (defaults from ``default_gains``):
      K_pea      actuator matrix of the controller's nominal plant (2n, N) (``nominal_actuator_matrix``)
      v_max      channel voltage limit (V), > 0
      K_D        (N s/m) > 0, scalar or 2n-vector: the diagonal of the positive definite K_D
      Lambda     (1/s) > 0, scalar or 2n-vector: filtered error sigma = qd + Lambda q
      gamma      >= 0, scalar or 3-vector: adaptation rate of the bounds mu_hat (0 freezes a bound)
      epsilon0   > 0: initial boundary-layer width eps(t0) of the robust term
      K_epsilon  (1/s) >= 0: eps decays as epsilon0 exp(-K_epsilon (t - t0)) (0: constant eps)
      mu0        3-vector >= 0: initial bound estimates mu_hat(t0) = [delta0, delta1, delta2]
      basis      the basis whose default gains fill the arguments not given (K_pea must be in the same basis)
    State: t, t0, mu_hat (3,), eps.
    """

    def __init__(self, K_pea, v_max=200.0, K_D=None, Lambda=None, gamma=None, epsilon0=None,
                 K_epsilon=None, mu0=None, basis="auto"):
        super().__init__(K_pea, v_max)
        m = self.ndof
        given = dict(K_D=K_D, Lambda=Lambda, gamma=gamma, epsilon0=epsilon0, K_epsilon=K_epsilon, mu0=mu0)
        if any(v is None for v in given.values()):
            d = default_gains(m // 2, basis)["adaptive_robust"]  # K_pea must be in ``basis`` too
            given = {k: (d[k] if v is None else v) for k, v in given.items()}
        self.K_D = _diag_gain("K_D", given["K_D"], m)
        self.Lambda = _diag_gain("Lambda", given["Lambda"], m)
        self.gamma = _diag_gain("gamma", given["gamma"], 3, allow_zero=True)
        self.epsilon0 = _positive_scalar("epsilon0", given["epsilon0"])
        self.K_epsilon = _positive_scalar("K_epsilon", given["K_epsilon"], allow_zero=True)
        self.mu0 = _diag_gain("mu0", given["mu0"], 3, allow_zero=True, allow_scalar=False)
        self.reset(0.0)

    def reset(self, t0: float = 0.0) -> None:
        super().reset(t0)
        self.mu_hat = self.mu0.copy()
        self.eps = self.epsilon0

    # -- the law ----------------------------------------------------------------------------------
    def _terms(self, q, qd):
        """sigma (Eq. 22 corrected), |sigma|, S = [1, |e|, |e|^2] (Eq. 27, e = [q, qd]) for checked inputs."""
        q, qd, e2 = self._inputs(q, qd)
        sigma = qd + self.Lambda * q
        return sigma, math.sqrt(float(sigma @ sigma)), (1.0, math.sqrt(e2), e2)

    def _u0(self, sigma, ns, S):
        mu = self.mu_hat
        beta = mu[0] * S[0] + mu[1] * S[1] + mu[2] * S[2]  # Eq. 29: beta_hat = S mu_hat
        den = self.eps + beta * ns
        if den <= 0.0:  # sigma = 0 and eps underflowed to 0: u0 -> 0
            return np.zeros_like(sigma)
        return (-(beta * beta) / den) * sigma  # Eq. 25

    def robust_term(self, q, qd) -> np.ndarray:
        """u0 of Eq. 25 for the current bound estimate and eps."""
        return self._u0(*self._terms(q, qd))

    def output(self, q, qd) -> np.ndarray:
        sigma, ns, S = self._terms(q, qd)
        return self._voltage(self.K_D * sigma - self._u0(sigma, ns, S))  # Eq. 20 with pinv

    def advance(self, t_new: float, q, qd) -> None:
        dt = self._step_length(t_new)
        sigma, ns, S = self._terms(q, qd)
        if dt > 0.0:
            # Eq. 28 (sign corrected); the rate is constant for held inputs, so this is exact
            self.mu_hat = self.mu_hat + self.gamma * np.array(S) * (ns * dt)
        self.t = float(t_new)
        self.eps = self.epsilon0 * math.exp(-self.K_epsilon * (self.t - self.t0))  # eps' = -K_eps eps

    def get_state(self) -> dict:
        return copy.deepcopy({"t": self.t, "t0": self.t0, "mu_hat": self.mu_hat, "eps": self.eps})

    def set_state(self, state: dict) -> None:
        s = copy.deepcopy(dict(state))
        mu = np.array(s["mu_hat"], dtype=float)
        if mu.shape != (3,) or not np.all(np.isfinite(mu)):
            _reject("state['mu_hat']", s["mu_hat"], "a vector of 3 finite numbers")
        self.t, self.t0 = float(s["t"]), float(s["t0"])
        self.mu_hat, self.eps = mu, float(s["eps"])


# ---------------------------------------------------------------------------------------------------
def nominal_actuator_matrix(params, n_modes: int = 3, basis: str = "auto") -> np.ndarray:
    """K_pea (2n, N) of the controller's own nominal plant, ``PipeModel(params, n_modes, basis).K_pea``."""
    from fmu_plant.model import PipeModel  # the only plant import: the nominal model's actuator matrix

    return PipeModel(params, n_modes, basis).K_pea.copy()


def _expand(value, n):
    """{"axial": a, "lateral": b} (a, b scalars or n-lists) -> the 2n-vector [a..., b...]."""
    if isinstance(value, dict):
        parts = []
        for key in ("axial", "lateral"):
            block = np.array(value[key], dtype=float)
            if block.ndim == 0:
                block = np.full(n, float(block))
            if block.shape != (n,):
                raise ControlLawError(f"gain block {key!r} has {block.size} entries; accepted: 1 or n = {n}")
            parts.append(block)
        return np.concatenate(parts)
    return np.array(value, dtype=float) if isinstance(value, list) else value


def gain_sets() -> list[tuple[str, int]]:
    """(basis, n_modes) of every tuned set in ``fmu_controller/data/gains.json``."""
    return [(g["basis"], int(g["n_modes"])) for g in _gains_data()["sets"]]


def default_gains(n_modes: int = 3, basis: str = "auto", raw: bool = False) -> dict:
    """The tuned gains of ``fmu_controller/data/gains.json`` for the coordinates of (basis, n_modes).

    Returns ``{"adaptive_robust": {K_D, Lambda, gamma, epsilon0, K_epsilon, mu0}, "pd": {kp, kd}}``
    with the per-coordinate gains as 2n-vectors ``[axial (q1), lateral (q2)]``; ``raw=True`` returns the
    file's set as is. ``basis`` is resolved as the plant resolves it (``auto`` is the patch basis). The
    gains act on the generalised coordinates of that basis, so another basis or n needs its own set:
    ``python tools/tune_gains.py --basis NAME --modes N --write`` tunes and adds one.
    """
    from fmu_plant.basis import resolve_basis  # names only; no model is built here

    try:
        resolved = resolve_basis(basis)
    except ValueError as exc:
        raise ControlLawError(str(exc)) from None
    data = _gains_data()
    for entry in data["sets"]:
        if entry["basis"] == resolved and entry["n_modes"] == n_modes:
            break
    else:
        have = ", ".join(f"basis {g['basis']!r} with n_modes = {g['n_modes']}" for g in data["sets"])
        raise ControlLawError(
            f"basis {resolved!r} with n_modes = {n_modes!r} has no tuned default gains; accepted: {have} (the gains "
            f"act on that model's generalised coordinates) - tune a set with python tools/tune_gains.py --basis "
            f"{resolved} --modes {n_modes} --write, or pass K_D, Lambda, ... (or kp, kd) explicitly")
    if raw:
        return copy.deepcopy(entry)
    n = int(entry["n_modes"])
    return {law: {k: _expand(v, n) for k, v in entry[law].items() if not k.startswith("_")}
            for law in ("adaptive_robust", "pd")}


def default_law_gains(n_modes: int = 3, layout: str = "seed", basis: str = "auto") -> dict:
    """Gains of the default law (``fmu_controller.robust``) tuned by tools/tune_controller.py for a patch layout.

    ``layout``: "seed" (the 0.4-0.6 m patch, both plant configurations; the FMU's defaults) or "layers-1m"
    (full-length layers); they act on the coordinates of (basis, n_modes), from the ``feedforward`` entry of
    that set in gains.json. Returns K_D, Lambda as 2n-vectors and k_I, v_fb_max, k_leak, mu_max, eps_min, slew;
    gamma, epsilon0, K_epsilon and mu0 are the seed law's of the same set (``default_gains``).
    """
    entry = default_gains(n_modes, basis, raw=True)
    layouts = {k: v for k, v in entry.get("feedforward", {}).items() if not k.startswith("_")}
    if layout not in layouts:
        raise ControlLawError(
            f"layout = {layout!r} has no tuned default-law gains for basis {entry['basis']!r}, n_modes = {n_modes}; "
            f"accepted: {', '.join(sorted(layouts)) or 'none (python tools/tune_controller.py tunes them)'}")
    n = int(entry["n_modes"])
    return {k: _expand(v, n) for k, v in layouts[layout].items()}
