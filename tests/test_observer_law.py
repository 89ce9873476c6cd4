"""The sensor-based controller (fmu_controller/observer.py): the Kalman filter's discrete model is the plant's
own Newmark step for the linear nominal plant; on 3 s of the spin-up the controller that reads only v_s, Omega,
Omega_dot is within 3 dB of the full-state one in the unsaturated seed case, and above 30 dB RMS with 1 %
sensor noise where the full-state one is above 40 dB (layers-1m)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller.laws import ControlLawError, PassiveLaw, default_law_gains
from fmu_controller.observer import NominalDynamics, SensorBasedLaw
from fmu_controller.robust import FeedforwardAdaptiveRobustLaw, QuasiStaticModel
from fmu_plant import PipeModel, PlantParameters
from fmu_plant.integrators import NewmarkIntegrator

P = PlantParameters(omega=1.0, U=0.5, piezo_x0=0.0, piezo_length=1.0)


@pytest.fixture(scope="module")
def model():
    return PipeModel(P, 3)


def laws(model, layout="layers-1m"):
    g = default_law_gains(3, layout)
    full = FeedforwardAdaptiveRobustLaw(QuasiStaticModel.from_model(model), P.v_max, **g)
    inner = FeedforwardAdaptiveRobustLaw(QuasiStaticModel.from_model(model), P.v_max, **g)
    return full, SensorBasedLaw(NominalDynamics(model), inner)


class NoisySensors:
    """Adds noise of ``rel`` times |v_s| (normal, one draw per step) to the sensor voltages of a law."""

    needs_sensors = True

    def __init__(self, inner, rel, seed=12):
        self.inner, self.rel, self.rng = inner, rel, np.random.default_rng(seed)
        self.n_channels, self._t, self._e = inner.n_channels, None, None

    def reset(self, t0=0.0):
        self.inner.reset(t0)

    def _noisy(self, v_s):
        if self._t != self.inner.t:
            self._t, self._e = self.inner.t, self.rng.standard_normal(len(v_s))
        return v_s + self.rel * np.abs(v_s) * self._e

    def output(self, v_s, Om, Omd):
        return self.inner.output(self._noisy(v_s), Om, Omd)

    def advance(self, t, v_s, Om, Omd):
        self.inner.advance(t, self._noisy(v_s), Om, Omd)


def test_filter_model_is_the_newmark_step_of_the_linear_plant(model):
    """F x + G f equals one step of the project's Newmark integrator on a small state of the linearised plant
    (the nonlinear terms are O(q^2): at q ~ 1e-7 m they are far below the tolerance)."""
    dyn = NominalDynamics(model)
    rng = np.random.default_rng(3)
    q0, qd0 = 1e-7 * rng.standard_normal(6), 1e-6 * rng.standard_normal(6)
    v = np.array([0.3, -0.2])
    Om, Omd = 0.0, 0.0
    F, G = dyn.step_map(Om, Omd, 1e-3)
    x1 = F @ np.r_[q0, qd0] + G @ (dyn.load(Om, Omd) - model.K_pea @ v)
    p = PlantParameters(omega=0.0, U=0.5, piezo_x0=0.0, piezo_length=1.0)  # the hub at rest: Om = Omd = 0
    integ = NewmarkIntegrator(PipeModel(p, 3), 0.0, q0, qd0)
    integ.step(1e-3, v)
    scale = np.abs(x1).max()
    assert np.abs(np.r_[integ.q, integ.qd] - x1).max() <= 1e-6 * scale


def _reductions(model, runs):
    """{name: (peak dB, RMS dB)} of 3 s runs against the passive one (all within v_max)."""
    from harness.studies.monolithic import run_monolithic

    out = {}
    for name, law in [("passive", PassiveLaw(2))] + runs:
        r = run_monolithic(None, law, model=model, stop_time=3.0)
        assert np.abs(r["v_a"]).max() <= model.params.v_max
        out[name] = np.abs(r["tip_lateral"]).max(), math.sqrt(np.mean(r["tip_lateral"] ** 2))
    return {k: (20 * math.log10(out["passive"][0] / v[0]), 20 * math.log10(out["passive"][1] / v[1]))
            for k, v in out.items() if k != "passive"}


def test_sensor_based_controller_is_within_3_db_of_the_full_state_one_in_the_unsaturated_seed_case():
    model = PipeModel(PlantParameters(omega=1.0, U=0.5, piezo_stiffness=False), 3)
    full, sensor = laws(model, "seed")
    db = _reductions(model, [("full", full), ("sensor", sensor)])
    assert db["full"][1] >= 40.0, db
    assert db["sensor"][0] >= db["full"][0] - 3.0 and db["sensor"][1] >= db["full"][1] - 3.0, db


def test_sensor_based_controller_keeps_30_db_with_1_percent_sensor_noise(model):
    full, sensor = laws(model)
    db = _reductions(model, [("full", full), ("noisy", NoisySensors(sensor, 0.01))])
    assert db["full"][1] >= 40.0 and db["noisy"][1] >= 30.0, db


def test_bad_sensor_input_names_the_variable(model):
    _, sensor = laws(model)
    with pytest.raises(ControlLawError, match="v_s"):
        sensor.output([0.0, math.nan], 1.0, 0.0)
    with pytest.raises(ControlLawError, match="sigma_s"):
        SensorBasedLaw(NominalDynamics(model), laws(model)[0], sigma_s=0.0)


def test_sensor_controller_fmu_equals_the_pure_law(tmp_path_factory):
    """SensorController FMU (inputs v_s, Omega, Omega_dot only) with the plant FMU, 0.3 s of a 1 s spin-up at
    1 ms, stepped by hand: the voltages of SensorBasedLaw in the monolithic runner to round-off (the plant FMU's
    hub values agree with the runner's to round-off only); the model description validates."""
    from fmpy.validation import validate_fmu
    from fmu_support import VA, Instance, built_fmus

    from harness.studies.monolithic import run_monolithic

    fmus = built_fmus(tmp_path_factory)
    assert validate_fmu(str(fmus["SensorController"])) == []
    params = PlantParameters(U=0.5, omega=1.0, t_spinup=1.0, piezo_stiffness=False)
    model = PipeModel(params, 3)
    _, sensor = laws(model, "seed")
    ref = run_monolithic(None, sensor, model=model, stop_time=0.3)
    plant = Instance(fmus["RotatingPipe"], "plant").initialize(U=0.5, omega=1.0, t_spinup=1.0, piezo_stiffness=False)
    ctrl = Instance(fmus["SensorController"], "ctrl").initialize(U=0.5, piezo_stiffness=False)
    assert not [v for v in ctrl.variables if v.startswith(("q1", "q2"))]
    names = ["v_s[1]", "v_s[2]", "Omega", "Omega_dot"]
    volts = []
    for k in range(301):
        ctrl.set_reals(names, plant.reals(names))
        v = ctrl.reals(VA)
        volts.append(v)
        if k == 300:
            break
        plant.set_reals(VA, v)
        plant.fmu.doStep(k * 1e-3, 1e-3)
        ctrl.fmu.doStep(k * 1e-3, 1e-3)
    np.testing.assert_allclose(np.array(volts), ref["v_a"], rtol=0, atol=1e-5 * params.v_max)
    assert np.abs(ref["v_a"]).max() > 1.0
    plant.close()
    ctrl.close()
