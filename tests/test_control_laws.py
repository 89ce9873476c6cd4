"""Control laws (fmu_controller/laws.py): saturation, the pinv sign convention against the plant, the
corrected adaptation sign, exact integration of the internal states, state copies, argument checks."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fmu_controller import laws
from fmu_controller.laws import (AdaptiveRobustLaw, ControlLawError, PassiveLaw, PDLaw, default_gains,
                                 nominal_actuator_matrix)
from fmu_plant.analysis import static_response
from fmu_plant.model import PipeModel
from fmu_plant.parameters import PlantParameters

SEED_APPENDIX = PlantParameters(piezo_stiffness=False)


@pytest.fixture(scope="module")
def model():
    return PipeModel(SEED_APPENDIX, 3)


@pytest.fixture(scope="module")
def K_pea(model):
    return model.K_pea.copy()


def ar(K_pea, **kw):
    gains = dict(K_D=2.0, Lambda=1.5, gamma=[0.3, 0.2, 0.1], epsilon0=0.05, K_epsilon=0.7, mu0=[0.1, 0.2, 0.3])
    gains.update(kw)
    return AdaptiveRobustLaw(K_pea, 200.0, **gains)


def random_inputs(rng, m, scale=1.0):
    return scale * rng.standard_normal(m), scale * rng.standard_normal(m)


# -- saturation --------------------------------------------------------------------------------------
@pytest.mark.parametrize("make", [
    lambda K: PDLaw(K, 200.0, kp=50.0, kd=5.0),
    lambda K: ar(K, K_D=50.0),
    lambda K: PDLaw(K, 200.0),
    lambda K: AdaptiveRobustLaw(K, 200.0),
])
def test_voltage_never_exceeds_v_max(K_pea, make):
    law = make(K_pea)
    rng = np.random.default_rng(1)
    saturated = 0
    for k in range(300):
        q, qd = random_inputs(rng, K_pea.shape[0], scale=10.0 ** rng.uniform(-6, 2))
        v = law.output(q, qd)
        assert v.shape == (2,)
        assert np.all(np.abs(v) <= 200.0)
        saturated += int(np.any(np.abs(v) == 200.0))
        law.advance(law.t + 1e-3, q, qd)
    assert saturated > 10  # the limit was really reached, and held exactly


def test_output_is_pinv_of_the_desired_force(K_pea):
    """Unsaturated: v = pinv(K_pea) (K_D sigma - u0), u0 = -(beta^2/(eps + beta |sigma|)) sigma (Eq. 20, 25)."""
    law = ar(K_pea, K_D=np.linspace(1, 2, 6), Lambda=np.linspace(0.5, 3, 6))
    law.advance(0.4, np.full(6, 1e-3), np.zeros(6))  # move eps and mu_hat away from their start values
    rng = np.random.default_rng(2)
    q, qd = random_inputs(rng, 6, 1e-6)
    sigma = qd + law.Lambda * q
    e = math.sqrt(q @ q + qd @ qd)
    beta = law.mu_hat @ np.array([1.0, e, e * e])
    u0 = -(beta**2 / (law.eps + beta * np.linalg.norm(sigma))) * sigma
    expected = np.linalg.pinv(K_pea) @ (law.K_D * sigma - u0)
    assert np.all(np.abs(expected) < 200)
    np.testing.assert_allclose(law.output(q, qd), expected, rtol=1e-12, atol=0)
    np.testing.assert_allclose(law.robust_term(q, qd), u0, rtol=1e-12, atol=0)


# -- sign convention against the plant ---------------------------------------------------------------
def test_control_force_is_restoring(K_pea):
    """Plant: M qdd + ... + K_pea v_a = 0, so the force -K_pea v_a must oppose q for PD position feedback."""
    law = PDLaw(K_pea, 1e9, kp=1.0, kd=0.0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = rng.standard_normal(6)
        force = -K_pea @ law.output(q, np.zeros(6))
        P = K_pea @ np.linalg.pinv(K_pea)
        np.testing.assert_allclose(force, -P @ q, rtol=1e-10, atol=1e-14)
        assert force @ q <= 1e-14


@pytest.mark.parametrize("piezo_stiffness", [False, True])
@pytest.mark.parametrize("make", ["pd-uniform", "pd-default", "ar-default"])
def test_voltage_for_a_deflected_state_reduces_the_static_deflection(piezo_stiffness, make):
    """Static analysis: hold the law's voltage for the passive spinning equilibrium; the tip moves toward 0."""
    params = PlantParameters(piezo_stiffness=piezo_stiffness, omega=1.0, U=0.5)
    model = PipeModel(params, 3)
    q_passive = static_response(model, 1.0, 0.0)
    K = nominal_actuator_matrix(params, 3)
    law = {"pd-uniform": lambda: PDLaw(K, params.v_max, kp=0.5, kd=0.0),
           "pd-default": lambda: PDLaw(K, params.v_max),
           "ar-default": lambda: AdaptiveRobustLaw(K, params.v_max)}[make]()
    v = law.output(q_passive, np.zeros(6))
    assert np.any(v != 0)
    q_held = static_response(model, 1.0, 0.0, v)
    tip0, tip1 = model.tip_lateral(q_passive), model.tip_lateral(q_held)
    assert abs(tip1) < abs(tip0)
    assert tip0 * tip1 > 0 or abs(tip1) < 0.5 * abs(tip0)


def test_nominal_actuator_matrix_is_the_models():
    params = PlantParameters(piezo_x0=0.3, piezo_length=0.3)
    np.testing.assert_array_equal(nominal_actuator_matrix(params, 4), PipeModel(params, 4).K_pea)


# -- adaptation and boundary layer -------------------------------------------------------------------
def test_adaptation_grows_the_bound_estimate(K_pea):
    """Eq. 28 with the sign corrected: mu_hat_dot = +gamma S^T |sigma| >= 0."""
    law = ar(K_pea, gamma=[0.3, 0.2, 0.1], mu0=[0.0, 0.0, 0.0])
    q, qd = np.full(6, 0.01), np.full(6, -0.002)
    sigma = qd + law.Lambda * q
    e = math.sqrt(q @ q + qd @ qd)
    law.advance(0.25, q, qd)
    expected = np.array([0.3, 0.2 * e, 0.1 * e * e]) * np.linalg.norm(sigma) * 0.25
    assert np.all(law.mu_hat > 0)
    np.testing.assert_allclose(law.mu_hat, expected, rtol=1e-13)
    before = law.mu_hat.copy()
    law.advance(0.5, -q, qd)  # any error, either sign: the estimate only grows
    assert np.all(law.mu_hat > before)


def test_epsilon_decays_exactly_for_any_step_partition(K_pea):
    rng = np.random.default_rng(4)
    for _ in range(5):
        law = ar(K_pea, epsilon0=0.3, K_epsilon=1.7)
        law.reset(0.5)
        cuts = np.sort(rng.uniform(0.5, 3.5, rng.integers(1, 60)))
        q, qd = random_inputs(rng, 6, 0.01)
        for t in list(cuts) + [3.5]:
            law.advance(t, q, qd)
            assert law.eps == pytest.approx(0.3 * math.exp(-1.7 * (t - 0.5)), rel=1e-14)
        assert law.t == 3.5


def test_one_step_equals_many_steps_for_held_inputs(K_pea):
    rng = np.random.default_rng(5)
    q, qd = random_inputs(rng, 6, 0.02)
    one, many = ar(K_pea), ar(K_pea)
    one.advance(2.0, q, qd)
    for t in np.sort(rng.uniform(0, 2.0, 997)):
        many.advance(t, q, qd)
    many.advance(2.0, q, qd)
    np.testing.assert_allclose(many.mu_hat, one.mu_hat, rtol=1e-12)
    assert many.eps == pytest.approx(one.eps, rel=1e-14)
    np.testing.assert_allclose(many.output(q, qd), one.output(q, qd), rtol=1e-12)


def test_advance_rejects_time_going_backwards_and_bad_inputs(K_pea):
    law = ar(K_pea)
    law.advance(1.0, np.zeros(6), np.zeros(6))
    with pytest.raises(ControlLawError, match="t_new"):
        law.advance(0.5, np.zeros(6), np.zeros(6))
    with pytest.raises(ControlLawError, match=r"q\[3\]"):
        law.output(np.array([0, 0, np.nan, 0, 0, 0.0]), np.zeros(6))
    with pytest.raises(ControlLawError, match=r"qd\[1\]"):
        law.advance(2.0, np.zeros(6), np.array([np.inf, 0, 0, 0, 0, 0.0]))
    with pytest.raises(ControlLawError, match="q, qd"):
        law.output(np.zeros(4), np.zeros(4))


# -- state save/restore ------------------------------------------------------------------------------
def test_get_and_set_state_are_deep_copies(K_pea):
    law = ar(K_pea)
    rng = np.random.default_rng(6)
    q, qd = random_inputs(rng, 6, 0.01)
    law.advance(0.3, q, qd)
    saved = law.get_state()
    mu_saved = saved["mu_hat"].copy()
    saved["mu_hat"][:] = 1e6  # mutating the saved copy does not touch the law
    assert np.all(law.mu_hat < 1e6)
    law.mu_hat[0] += 1.0  # mutating the law does not touch a saved copy
    saved = law.get_state()
    assert saved["mu_hat"][0] == pytest.approx(mu_saved[0] + 1.0)
    law.mu_hat[0] -= 1.0

    snap = law.get_state()
    law.advance(0.7, q, qd)
    v_after = law.output(q, qd)
    law.set_state(snap)
    snap["mu_hat"][:] = -5.0  # the law keeps its own copy
    assert law.t == 0.3 and np.all(law.mu_hat >= 0)
    law.advance(0.7, q, qd)
    np.testing.assert_array_equal(law.output(q, qd), v_after)  # bit-identical after restore


def test_reset_restores_the_initial_state(K_pea):
    law = ar(K_pea)
    law.advance(1.0, np.full(6, 0.1), np.zeros(6))
    law.reset(2.0)
    assert law.t == 2.0 and law.eps == law.epsilon0
    np.testing.assert_array_equal(law.mu_hat, law.mu0)


def test_passive_and_pd_state_roundtrip(K_pea):
    for law in (PassiveLaw(2), PDLaw(K_pea, 200.0, kp=1.0, kd=0.1)):
        law.advance(0.2, np.zeros(6), np.zeros(6))
        s = law.get_state()
        law.advance(0.9, np.zeros(6), np.zeros(6))
        law.set_state(s)
        assert law.t == 0.2
    np.testing.assert_array_equal(PassiveLaw(3).output(np.ones(6), np.ones(6)), np.zeros(3))


# -- argument checking -------------------------------------------------------------------------------
BAD_AR = [
    ("K_D", -1.0), ("K_D", 0.0), ("K_D", np.nan), ("K_D", [1.0, 2.0]), ("K_D", "big"),
    ("Lambda", 0.0), ("Lambda", np.inf), ("Lambda", np.ones(5)),
    ("gamma", -0.1), ("gamma", [1.0, 1.0]), ("gamma", [1.0, np.nan, 1.0]),
    ("epsilon0", 0.0), ("epsilon0", -1.0), ("epsilon0", np.inf),
    ("K_epsilon", -0.5), ("K_epsilon", np.nan),
    ("mu0", [1.0, 2.0]), ("mu0", [-1.0, 0.0, 0.0]), ("mu0", 1.0),
    ("v_max", 0.0), ("v_max", -200.0), ("v_max", np.nan),
]


@pytest.mark.parametrize("name,value", BAD_AR)
def test_bad_adaptive_robust_gains_name_the_argument(K_pea, name, value):
    gains = dict(K_D=1.0, Lambda=1.0, gamma=1.0, epsilon0=0.1, K_epsilon=0.1, mu0=[0, 0, 0], v_max=200.0)
    gains[name] = value
    with pytest.raises(ValueError, match=rf"^{name} = .* accepted: "):
        AdaptiveRobustLaw(K_pea, **gains)


@pytest.mark.parametrize("name,value", [("kp", -1.0), ("kd", np.inf), ("kp", np.ones(3)), ("v_max", 0.0)])
def test_bad_pd_gains_name_the_argument(K_pea, name, value):
    gains = dict(kp=1.0, kd=0.1, v_max=200.0)
    gains[name] = value
    with pytest.raises(ControlLawError, match=rf"^{name} = .* accepted: "):
        PDLaw(K_pea, **gains)


@pytest.mark.parametrize("K", [np.zeros((6, 2)), np.ones((5, 2)), np.ones(6), np.full((6, 2), np.nan)])
def test_bad_actuator_matrix(K):
    with pytest.raises(ControlLawError, match="^K_pea"):
        PDLaw(K, 200.0, kp=1.0, kd=1.0)


def test_bad_channel_count():
    with pytest.raises(ControlLawError, match="^n_channels"):
        PassiveLaw(0)


# -- default gains -----------------------------------------------------------------------------------
def test_gains_file_has_one_set_per_basis_and_n():
    data = json.loads(laws.GAINS_FILE.read_text())
    assert "comment" in data
    keys = [(g["basis"], g["n_modes"]) for g in data["sets"]]
    assert len(keys) == len(set(keys)) and ("patch", 3) in keys and ("seed", 3) in keys
    assert all(b != "auto" for b, _ in keys)  # sets name resolved bases
    assert laws.gain_sets() == keys
    for g in data["sets"]:
        assert g["procedure"] and {"adaptive_robust", "pd"} <= set(g)


def test_gains_differ_per_basis_and_auto_is_patch():
    assert np.array_equal(default_gains(3, "auto")["pd"]["kp"], default_gains(3, "patch")["pd"]["kp"])
    assert not np.array_equal(default_gains(3, "seed")["pd"]["kp"], default_gains(3, "patch")["pd"]["kp"])
    with pytest.raises(ControlLawError, match="basis 'modal' with n_modes = 3 has no tuned default gains.*"
                                              "tools/tune_gains.py --basis modal --modes 3"):
        default_gains(3, "modal")
    with pytest.raises(ControlLawError, match="basis 'fourier' is not accepted"):
        default_gains(3, "fourier")


def test_default_gains_are_the_laws_defaults(K_pea):
    d = default_gains(3)
    law = AdaptiveRobustLaw(K_pea, 200.0)
    for k in ("K_D", "Lambda"):
        np.testing.assert_array_equal(getattr(law, k), d["adaptive_robust"][k])
        assert getattr(law, k).shape == (6,)
    np.testing.assert_array_equal(law.mu0, d["adaptive_robust"]["mu0"])
    pd = PDLaw(K_pea, 200.0)
    np.testing.assert_array_equal(pd.kp, d["pd"]["kp"])
    # the PD law is the adaptive-robust law's linear part: kp = K_D Lambda, kd = K_D
    np.testing.assert_allclose(pd.kp, law.K_D * law.Lambda, rtol=1e-6)
    np.testing.assert_array_equal(pd.kd, law.K_D)
    with pytest.raises(ControlLawError, match="n_modes = 4"):
        default_gains(4)
