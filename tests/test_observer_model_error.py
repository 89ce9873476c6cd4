"""The sensor-based controller's Kalman filter under a constant model error (fmu_controller/observer.py).

The true plant is the perturbed ``PipeModel`` (EI or rho_fluid changed) in quasi-static equilibrium along a smooth
spin-up to omega = 1 rad/s (an independent result: the perturbed model's own static solve K q = P - K_pea v at
every step), under the nominal feedforward voltage; the filter keeps the nominal model and sees only the sensor
voltages of that equilibrium, the hub motion and the voltage. At the end the estimated tip deflection is compared
with the true one, relative to the true passive lag.

With the disturbance states (the default: relative errors of rho_fluid, m_tip and the elastic stiffness) the
steady estimate is unbiased to a few % of the lag where the filter without them (sigma_* = 0, the filter before
issue 12's section 3) attributes the mismatch to the wrong states and is off by up to 76 % of it.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller.laws import ControlLawError, default_law_gains
from fmu_controller.observer import D_RANGE, NominalDynamics, SensorBasedLaw
from fmu_controller.robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel
from fmu_plant import PipeModel, PlantParameters

H = 2e-3
LAYOUTS = {"seed": dict(piezo_stiffness=False), "layers-1m": dict(piezo_x0=0.0, piezo_length=1.0)}


def _filter(model, layout, **kw):
    law = FeedforwardAdaptiveRobustLaw(QuasiStaticModel.from_model(model), model.params.v_max,
                                       **default_law_gains(3, layout))
    return SensorBasedLaw(NominalDynamics(model), law, h=H, **kw)


def _steady_estimate(layout, errors, t_up=8.0, t_end=10.0, **kw):
    """(estimated tip, true tip, true passive lag, disturbance estimate) at t_end (module docstring)."""
    nominal = PlantParameters(omega=1.0, U=0.5, **LAYOUTS[layout])
    nm = PipeModel(nominal, 3)
    pm = PipeModel(nominal.replace(**{k: getattr(nominal, k) * f for k, f in errors.items()}), 3)
    qn, qp = QuasiStaticModel.from_model(nm), QuasiStaticModel.from_model(pm)
    f = _filter(nm, layout, **kw)
    f.reset(0.0)
    n = int(round(t_end / H))
    for k in range(n + 1):
        t = k * H
        s = min(t / t_up, 1.0)
        Om = 0.5 * (1.0 - math.cos(math.pi * s))  # a smooth spin-up: the plant stays quasi-static
        Omd = 0.5 * math.pi / t_up * math.sin(math.pi * s) if t < t_up else 0.0
        _, _, y_P, b = qn.solve(Om, Omd)
        v = b / (b @ b) * y_P  # the nominal feedforward: cancels the nominal model's tip lag
        q_P, Q_v, y_P_true, _ = qp.solve(Om, Omd)
        q = q_P - Q_v @ v
        v_s = pm.sensor_voltages(q)
        if k == n:
            break
        f.observe(t + H, v_s, Om, Omd, v)
    return nm.tip_lateral(f.estimate(v_s, Om, Omd)[0]), pm.tip_lateral(q), y_P_true, f.disturbance(v_s, Om, Omd)


PLAIN = dict(sigma_rho_fluid=0.0, sigma_m_tip=0.0, sigma_stiffness=0.0)


@pytest.mark.parametrize("layout, errors, new, old, which, value", [
    ("seed", {"EI": 0.9}, 0.02, 0.4, 2, -0.1),  # measured: 0.3 %, 51 %; kappa -0.111 (the flow's stiffness is not EI's)
    ("seed", {"rho_fluid": 1.2}, 0.03, 0.05, 0, 0.2),  # 1.1 %, 7.7 %; delta_rho 0.184
    ("seed", {"rho_fluid": 0.8, "EI": 1.1}, 0.06, 0.5, 2, 0.1),  # 3.5 %, 76 %; kappa 0.088, delta_rho -0.154
    ("layers-1m", {"rho_fluid": 1.2}, 0.01, 0.015, 0, 0.2),  # 0.1 %, 1.9 %
])
def test_steady_estimate_under_a_constant_model_error_is_the_true_tip(layout, errors, new, old, which, value):
    """|estimated - true tip| <= new x lag with the disturbance states, >= old x lag without them; the disturbance
    estimate of the error is within 0.04 of its true value."""
    est, true, lag, d = _steady_estimate(layout, errors)
    assert abs(est - true) <= new * abs(lag), (est, true, lag, d)
    assert d[which] == pytest.approx(value, abs=0.04), d
    plain, true, lag, _ = _steady_estimate(layout, errors, **PLAIN)
    assert abs(plain - true) >= old * abs(lag), (plain, true, lag)


def test_nominal_plant_gives_small_disturbances_and_the_true_tip():
    """The nominal plant: what is left is the quasi-static truth against the filter's dynamic model (the spin-up's
    small dynamic lag, which the quasi-static plant does not have): 0.7 % of the lag, and delta_m_tip (the widest
    prior) takes -0.03 of it."""
    est, true, lag, d = _steady_estimate("seed", {})
    assert abs(est - true) <= 0.01 * abs(lag)
    assert np.abs(d).max() <= 0.05


def test_without_disturbance_priors_the_filter_is_the_plain_one():
    """sigma_* = 0: the disturbance states stay 0 and the estimate is the 4n-state filter's."""
    model = PipeModel(PlantParameters(omega=1.0, U=0.5, piezo_stiffness=False), 3)
    f = _filter(model, "seed", **PLAIN)
    f.reset(0.0)
    for k in range(50):
        v_s = [100.0 * math.sin(0.1 * k), -90.0 * math.sin(0.1 * k)]
        f.advance((k + 1) * H, v_s, 0.02 * k * H, 0.02)
    assert not np.any(f.disturbance(v_s, 0.02 * 50 * H, 0.02))


def test_disturbance_estimates_stay_in_their_range_and_bad_priors_name_the_variable():
    model = PipeModel(PlantParameters(omega=1.0, U=0.5, piezo_stiffness=False), 3)
    f = _filter(model, "seed")
    f.reset(0.0)
    for k in range(100):  # sensor voltages no plant gives: the estimates run to the edge of their range
        t = k * H
        f.advance(t + H, [4e3 * math.sin(30.0 * t), -2.5e3 * math.cos(17.0 * t)], 0.8 * t, 0.8)
    assert np.all(np.abs(f.disturbance([0.0, 0.0], 0.8 * 100 * H, 0.8)) <= D_RANGE)
    with pytest.raises(ControlLawError, match="sigma_stiffness"):
        _filter(model, "seed", sigma_stiffness=-0.1)
    with pytest.raises(ControlLawError, match="sigma_m_tip"):
        _filter(model, "seed", sigma_m_tip=math.nan)
