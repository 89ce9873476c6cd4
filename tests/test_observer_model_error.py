"""The sensor-based controller's Kalman filter under a constant model error (fmu_controller/observer.py).

The true plant is the perturbed ``PipeModel`` (EI or rho_fluid changed) in quasi-static equilibrium along a smooth
spin-up to omega = 1 rad/s (an independent result: the perturbed model's own static solve K q = P - K_pea v at
every step), under the nominal feedforward voltage; the filter keeps the nominal model and sees only the sensor
voltages of that equilibrium, the hub motion and the voltage. At the end the estimated tip deflection is compared
with the true one, relative to the true passive lag.

With the disturbance states (the default) the estimate is unbiased for the errors the two layers can tell apart:
an EI error in the seed patch layout (the filter finds kappa = -0.108; 2 % of the lag left) and a fluid-density
error with full-length layers (it finds the +20 % of the Coriolis load; 0.5 % left). The filter without them
(sigma_load = sigma_stiffness = 0, the filter before issue 12's section 3) attributes the mismatch to the wrong
states: off by 51 % of the lag for the EI error, 1.9 % for the density error. (A fluid-density error in the seed
layout is not in this list: there the two layers cannot tell it from a stiffness error, docs/control.md.)
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller.laws import ControlLawError, default_law_gains
from fmu_controller.observer import D_MAX, NominalDynamics, SensorBasedLaw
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


def test_stiffness_error_seed_layout_estimate_is_unbiased_and_the_old_filter_is_not():
    """EI -10 %, seed patch (0.4-0.6 m), no layer stiffness: the elastic stiffness is the pipe's, kappa = -0.1."""
    est, true, lag, d = _steady_estimate("seed", {"EI": 0.9})
    assert abs(est - true) <= 0.03 * abs(lag), (est, true, lag)
    assert d[3] == pytest.approx(-0.1, abs=0.02)  # -0.108: the flow's stiffness is not scaled by EI
    old, true, lag, _ = _steady_estimate("seed", {"EI": 0.9}, sigma_load=0.0, sigma_stiffness=0.0)
    assert abs(old - true) >= 0.3 * abs(lag), (old, true, lag)


def test_fluid_density_error_full_length_layers_estimate_is_unbiased():
    """rho_fluid +20 %, full-length layers: the Coriolis load (proportional to the fluid mass) is 20 % larger."""
    est, true, lag, d = _steady_estimate("layers-1m", {"rho_fluid": 1.2})
    assert abs(est - true) <= 0.01 * abs(lag), (est, true, lag)  # 0.5 %
    assert d[1] == pytest.approx(0.2, abs=0.02)
    old, true, lag, _ = _steady_estimate("layers-1m", {"rho_fluid": 1.2}, sigma_load=0.0, sigma_stiffness=0.0)
    assert abs(old - true) >= 0.015 * abs(lag), (old, est, true, lag)  # 1.9 %


def test_nominal_plant_gives_small_disturbances_and_the_true_tip():
    """The nominal plant: what is left is the quasi-static truth against the filter's dynamic model (the spin-up's
    small dynamic lag, which the quasi-static plant does not have), 0.4 % of the lag."""
    est, true, lag, d = _steady_estimate("seed", {})
    assert abs(est - true) <= 0.01 * abs(lag)
    assert np.abs(d).max() <= 0.01


def test_without_disturbance_priors_the_filter_is_the_plain_one():
    """sigma_load = sigma_stiffness = 0: the disturbance states stay 0 and the estimate is the 4n-state filter's."""
    model = PipeModel(PlantParameters(omega=1.0, U=0.5, piezo_stiffness=False), 3)
    f = _filter(model, "seed", sigma_load=0.0, sigma_stiffness=0.0)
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
    assert np.abs(f.disturbance([0.0, 0.0], 0.8 * 100 * H, 0.8)).max() <= D_MAX
    with pytest.raises(ControlLawError, match="sigma_stiffness"):
        _filter(model, "seed", sigma_stiffness=-0.1)
    with pytest.raises(ControlLawError, match="sigma_load"):
        _filter(model, "seed", sigma_load=math.nan)
