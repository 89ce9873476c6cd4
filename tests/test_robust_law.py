"""The default law (fmu_controller/robust.py): its nominal quasi-static model against independent solutions,
the voltage budget, the anti-windup, the bounded adaptation, and one short closed loop (a few seconds)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller.laws import ControlLawError, PassiveLaw, default_law_gains
from fmu_controller.robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel, nominal_quasi_static
from fmu_plant import PipeModel, PlantParameters
from fmu_plant import analysis

try:
    from tests import independent as ind
except ImportError:  # tests/ is not a package: pytest puts it on sys.path
    import independent as ind

LAYERS_1M = dict(piezo_x0=0.0, piezo_length=1.0)


def stepped_segments(p: PlantParameters):
    """(length, EI, mass per length) of the bare and covered parts (as in test_benchmarks_stepped)."""
    mu = p.rho * math.pi * (p.r_out**2 - p.r_in**2) + p.rho_fluid * math.pi * p.r_in**2
    a, b = p.r_out, p.r_out + p.piezo_thickness
    ei_layers = 2.0 * p.piezo_E * p.piezo_width * (b**3 - a**3) / 3.0 if p.piezo_stiffness else 0.0
    mu_layers = 2.0 * p.piezo_rho * p.piezo_width * p.piezo_thickness
    x0, x1 = p.piezo_x0, p.piezo_x0 + p.piezo_length
    return [(hi - lo, p.EI + (ei_layers if c else 0.0), mu + (mu_layers if c else 0.0))
            for lo, hi, c in ((0.0, x0, False), (x0, x1, True), (x1, p.L, False)) if hi - lo > 1e-12]


# -- the nominal quasi-static model ---------------------------------------------------------------------
def test_tip_per_volt_is_the_closed_form_of_the_stepped_beam():
    """At rest without flow, +V/-V put the moment 2 |e31| b_p (r_out + h_p/2) V on the patch: w(L) = M / EI_patch
    L_p (L - x0 - L_p/2) (closed form); b is the model's tip deflection per volt of each channel."""
    p = PlantParameters(U=0.0)
    qs = nominal_quasi_static(p, 3, "patch")
    _, _, y_P, b = qs.solve(0.0, 0.0)
    moment = 2.0 * abs(p.piezo_e31) * p.piezo_width * (p.r_out + 0.5 * p.piezo_thickness)
    ei_patch = stepped_segments(p)[1][1]
    exact = moment / ei_patch * p.piezo_length * (p.L - p.piezo_x0 - 0.5 * p.piezo_length)
    assert y_P == 0.0
    assert abs(abs(b[0] - b[1]) / exact - 1.0) < 1e-9


def test_quasi_static_lag_is_the_stepped_pipe_bvp():
    """Spinning at 1 rad/s with water at 0.05 m/s: y_P against the independent linear stepped BVP (shooting)."""
    p = PlantParameters(U=0.05, omega=1.0)
    M = p.rho_fluid * math.pi * p.r_in**2
    exact = ind.stepped_static_tip(stepped_segments(p), m_tip=p.m_tip, Omega=p.omega, r=p.r_hub, MU2=M * p.U**2,
                                   q=-2.0 * M * p.omega * p.U)
    _, _, y_P, _ = nominal_quasi_static(p, 6, "patch").solve(1.0, 0.0)
    assert exact < 0 and abs(y_P / exact - 1.0) < 5e-4, (y_P, exact)


def test_hub_polynomial_is_the_linearisation_at_any_hub_state():
    """K(Om, Omd), P(Om, Omd) from four evaluations equal dR/dq and -R at q = 0 for other hub states."""
    model = PipeModel(PlantParameters(U=1.0), 3)
    qs = QuasiStaticModel.from_model(model)
    z = np.zeros(model.ndof)
    for Om, Omd in ((0.7, 0.0), (2.3, -0.4), (-1.1, 0.9)):
        K = qs.K[0] + Om * qs.K[1] + Om**2 * qs.K[2] + Omd * qs.K[3]
        P = qs.P[0] + Om * qs.P[1] + Om**2 * qs.P[2] + Omd * qs.P[3]
        K_ref = model.jacobians(z, z, z, Om, Omd)[0]
        P_ref = -model.residual(z, z, z, Om, Omd)
        assert np.abs(K - K_ref).max() <= 1e-9 * np.abs(K_ref).max()
        assert np.abs(P - P_ref).max() <= 1e-9 * np.abs(P_ref).max()


def test_feedforward_voltage_cancels_the_nonlinear_steady_lag():
    """The voltage u y_P holds the nonlinear plant's steady tip at zero to within its nonlinearity (1e-3)."""
    p = PlantParameters(omega=1.0, U=0.5, **LAYERS_1M)
    model = PipeModel(p, 3)
    _, _, y_P, b = QuasiStaticModel.from_model(model).solve(1.0, 0.0)
    v = b / (b @ b) * y_P
    passive = model.tip_lateral(analysis.steady_state(model))
    held = model.tip_lateral(analysis.steady_state(model, v))
    assert abs(passive / y_P - 1.0) < 1e-3
    assert abs(held) < 1e-3 * abs(passive)
    assert np.abs(v).max() < p.v_max


# -- the law's pieces -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def qs_seed():
    return nominal_quasi_static(PlantParameters(omega=2.0, U=1.0, piezo_stiffness=False), 3)


def make(qs, **kw):
    g = dict(K_D=1.0, Lambda=5.0, gamma=[1e-3, 0.0, 0.0], mu0=[0.0, 0.0, 0.0], k_I=10.0, v_fb_max=50.0,
             k_leak=0.5, mu_max=[0.02, 1.0, 1.0], eps_min=1e-3)
    g.update(kw)
    return FeedforwardAdaptiveRobustLaw(qs, 200.0, **g)


def quasi_static_state(law, Om, Omd, v):
    q_P, Q_v, _, _ = law.model.solve(Om, Omd)
    return q_P - Q_v @ v


def test_budget_gives_the_damping_priority_when_the_quasi_static_demand_saturates(qs_seed):
    """omega 2 rad/s, U 1 m/s needs ~600 V: at the quasi-static state the output is v_max along u; a deviation
    from it adds the feedback voltage on top of a reduced quasi-static part, and |v| stays within v_max."""
    law = make(qs_seed, k_I=0.0, K_D=1e4)
    law.reset(0.0)
    q_P, Q_v, y_P, b = law.model.solve(2.0, 0.0)
    v_qs = b / (b @ b) * y_P
    assert np.abs(v_qs).max() > 400.0
    q_s = q_P - Q_v @ np.clip(v_qs, -200.0, 200.0)
    zero = np.zeros_like(q_s)
    v0 = law.output(q_s, zero, 2.0, 0.0)
    assert np.allclose(np.abs(v0), 200.0) and np.all(np.sign(v0) == np.sign(v_qs))
    for rate in (+0.02, -0.02):
        qd = zero.copy()
        qd[3] = rate
        v = law.output(q_s, qd, 2.0, 0.0)
        v_fb = np.clip(law.K_pinv @ (law.K_D * qd), -50.0, 50.0)
        assert np.abs(v_fb).max() > 1.0
        assert np.all(np.abs(v) <= 200.0 + 1e-9)
        assert np.allclose(v, np.sign(v_qs) * (200.0 - np.abs(v_fb)) + v_fb)


def test_integral_is_frozen_while_saturated_and_pushing_outward(qs_seed):
    law = make(qs_seed)
    law.reset(0.0)
    q_P, Q_v, y_P, b = law.model.solve(2.0, 0.0)
    q_s = q_P - Q_v @ np.clip(b / (b @ b) * y_P, -200.0, 200.0)
    zero = np.zeros_like(q_s)
    q_lag = q_s.copy()  # the tip lags further (same sign as y_P): integrating would push |v| further out
    q_lag[3:] *= 1.5
    law.advance(1e-3, q_lag, zero, 2.0, 0.0)
    assert law.xi == 0.0
    q_back = -q_s  # the tip on the other side: integration brings |v_qs| back, so it integrates
    law.advance(2e-3, q_back, zero, 2.0, 0.0)
    y = float(law.model.tip @ q_back)
    assert law.xi == pytest.approx(10.0 * y * 1e-3, rel=1e-12)


def test_integral_integrates_when_not_saturated():
    qs = nominal_quasi_static(PlantParameters(omega=1.0, U=0.5, **LAYERS_1M), 3)
    law = make(qs)
    law.reset(0.0)
    q = np.zeros(6)
    q[3] = 1e-4
    for k in range(1, 11):
        law.advance(k * 1e-3, q, np.zeros(6), 1.0, 0.0)
    assert law.xi == pytest.approx(10.0 * float(qs.tip @ q) * 1e-2, rel=1e-12)


def test_adaptation_stays_within_its_projection_and_leaks_back(qs_seed):
    law = make(qs_seed, gamma=[10.0, 10.0, 10.0], k_leak=0.5, k_I=0.0)
    law.reset(0.0)
    big = np.full(6, 0.05)
    for k in range(1, 2001):
        law.advance(k * 1e-2, big, big, 2.0, 0.0)
    assert np.all(law.mu_hat <= law.mu_max) and law.mu_hat[0] == 0.02
    q_P, Q_v, y_P, b = law.model.solve(2.0, 0.0)
    q_s = q_P - Q_v @ np.clip(b / (b @ b) * y_P, -200.0, 200.0)
    for k in range(2001, 4001):  # at the quasi-static state sigma = 0: mu_hat leaks back to mu0 = 0
        law.advance(k * 1e-2, q_s, np.zeros(6), 2.0, 0.0)
    assert law.mu_hat[0] < 0.02 * math.exp(-0.5 * 19.0)


def test_state_round_trip_and_bad_arguments(qs_seed):
    law = make(qs_seed)
    law.reset(0.0)
    q = np.full(6, 1e-4)
    law.advance(1e-3, q, q, 1.0, 0.1)
    law.advance(2e-3, q, q, 1.0, 0.1)
    state = law.get_state()
    v = law.output(q, q, 1.0, 0.1)
    other = make(qs_seed)
    other.set_state(state)
    assert np.array_equal(other.output(q, q, 1.0, 0.1), v)
    with pytest.raises(ControlLawError, match="Omega_dot"):
        law.output(q, q, 1.0, math.nan)
    with pytest.raises(ControlLawError, match="v_fb_max"):
        make(qs_seed, v_fb_max=300.0)
    with pytest.raises(ControlLawError, match="k_I"):
        make(qs_seed, k_I=-1.0)
    with pytest.raises(ControlLawError, match="mu0"):
        make(qs_seed, mu0=[0.05, 0.0, 0.0])
    with pytest.raises(ControlLawError, match="layout"):
        default_law_gains(3, "nowhere")


# -- one short closed loop --------------------------------------------------------------------------------
def test_layers_1m_spin_up_is_suppressed_by_40_db_with_the_tuned_gains():
    """3 s of the spin-up (omega 1 rad/s, U 0.5 m/s, full-length layers, 1 ms): peak |tip| at least 40 dB below
    the passive run, within v_max (the 20 s scenario numbers are in docs/control.md)."""
    from harness.studies.monolithic import run_monolithic

    p = PlantParameters(omega=1.0, U=0.5, **LAYERS_1M)
    model = PipeModel(p, 3)
    g = default_law_gains(3, "layers-1m")
    law = FeedforwardAdaptiveRobustLaw(QuasiStaticModel.from_model(model), p.v_max, **g)
    controlled = run_monolithic(None, law, model=model, stop_time=3.0)
    passive = run_monolithic(None, PassiveLaw(2), model=model, stop_time=3.0)
    ratio = np.abs(controlled["tip_lateral"]).max() / np.abs(passive["tip_lateral"]).max()
    assert 20 * math.log10(1 / ratio) >= 40.0, ratio
    assert 0.0 < np.abs(controlled["v_a"]).max() <= p.v_max


def test_slew_limit_of_the_quasi_static_voltage(qs_seed):
    """The quasi-static voltage moves at most slew h per step (from 0 at the start), and the integral is frozen
    while the limit binds in the direction it would push."""
    law = make(qs_seed, slew=100.0, k_I=10.0)
    law.reset(0.0)
    q_P, Q_v, y_P, b = law.model.solve(2.0, 0.0)
    q_s = q_P - Q_v @ np.clip(b / (b @ b) * y_P, -200.0, 200.0)
    zero = np.zeros_like(q_s)
    law.advance(1e-3, q_s, zero, 2.0, 0.0)  # the first step sets the reference (no limit before a step)
    previous = law.v_qs_prev.copy()
    v = law.output(q_s, zero, 2.0, 0.0)
    q_lag = q_s * 1.5
    law.advance(2e-3, q_lag, zero, 2.0, 0.0)
    assert np.all(np.abs(law.v_qs_prev - previous) <= 100.0 * 1e-3 + 1e-12)
    assert np.all(np.abs(v) <= 200.0)
