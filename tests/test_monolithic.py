"""Monolithic reference runner (harness/studies/monolithic.py): coupling, recording, argument checks, and the
closed loop reducing the lateral tip deflection against the passive twin."""
from __future__ import annotations

import numpy as np
import pytest

from fmu_controller.laws import AdaptiveRobustLaw, PassiveLaw, PDLaw, nominal_actuator_matrix
from fmu_plant.integrators import NewmarkIntegrator
from fmu_plant.model import PipeModel
from fmu_plant.parameters import PlantParameters
from harness.studies.monolithic import MonolithicError, run_monolithic

SEED_CASE = PlantParameters(piezo_stiffness=False, omega=1.0, U=0.5)  # seed-appendix, omega 1, U 0.5


def test_passive_run_is_the_plain_integrator():
    params = PlantParameters(omega=2.0, U=1.0)
    r = run_monolithic(params, PassiveLaw(2), n_modes=3, stop_time=0.5, step=1e-3)
    model = PipeModel(params, 3)
    it = NewmarkIntegrator(model)
    for _ in range(500):
        it.step(1e-3, np.zeros(2))
    np.testing.assert_array_equal(r["q"][-1], it.q)
    np.testing.assert_array_equal(r["qd"][-1], it.qd)
    assert r["time"][-1] == pytest.approx(0.5)
    assert r["tip_lateral"][-1] == pytest.approx(model.tip_lateral(it.q), rel=1e-13)
    assert r["tip_axial"][-1] == pytest.approx(model.tip_axial(it.q), rel=1e-12)
    np.testing.assert_allclose(r["v_s"][-1], model.sensor_voltages(it.q), rtol=1e-12)
    hub = model.hub(0.5)
    assert (r["Omega"][-1], r["Omega_dot"][-1]) == pytest.approx((hub.Omega, hub.Omega_dot))


def test_recording_shapes_and_output_interval():
    K = nominal_actuator_matrix(SEED_CASE, 3)
    full = run_monolithic(SEED_CASE, PDLaw(K, 200.0), stop_time=0.2, step=1e-3)
    coarse = run_monolithic(SEED_CASE, PDLaw(K, 200.0), stop_time=0.2, step=1e-3, output_interval=0.05)
    assert full["q"].shape == (201, 6) and full["v_a"].shape == (201, 2) and full["v_s"].shape == (201, 2)
    for key in ("time", "tip_lateral", "tip_axial", "Omega", "Omega_dot", "theta"):
        assert full[key].shape == (201,)
    np.testing.assert_allclose(coarse["time"], [0.0, 0.05, 0.1, 0.15, 0.2])
    np.testing.assert_array_equal(coarse["q"], full["q"][::50])
    np.testing.assert_array_equal(coarse["v_a"], full["v_a"][::50])


def test_voltage_is_the_law_output_at_the_communication_point():
    """v_a(t_k) = law.output(q(t_k), qd(t_k)), held over the step; the law advanced with held inputs."""
    K = nominal_actuator_matrix(SEED_CASE, 3)
    r = run_monolithic(SEED_CASE, AdaptiveRobustLaw(K, 200.0), stop_time=0.3, step=2e-3, max_internal_step=5e-4)
    law = AdaptiveRobustLaw(K, 200.0)
    for k in range(len(r["time"])):
        np.testing.assert_array_equal(law.output(r["q"][k], r["qd"][k]), r["v_a"][k])
        if k + 1 < len(r["time"]):
            law.advance(r["time"][k + 1], r["q"][k], r["qd"][k])


@pytest.mark.parametrize("kw,name", [
    (dict(step=0.0), "step"), (dict(step=np.nan), "step"), (dict(max_internal_step=-1.0), "max_internal_step"),
    (dict(stop_time=0.0105, step=1e-3), "stop_time"), (dict(output_interval=0.0015), "output_interval"),
])
def test_bad_arguments_name_themselves(kw, name):
    args = dict(stop_time=0.01, step=1e-3)
    args.update(kw)
    with pytest.raises(MonolithicError, match=rf"^{name} = "):
        run_monolithic(SEED_CASE, PassiveLaw(2), **args)


def test_channel_mismatch_is_rejected():
    with pytest.raises(MonolithicError, match="channels"):
        run_monolithic(SEED_CASE, PassiveLaw(3), stop_time=0.01)


def test_closed_loop_reduces_the_lateral_tip_deflection():
    """Seed case omega = 1 rad/s, U = 0.5 m/s, seed-appendix plant, default gains, 1 ms, first 6 s of the
    spin-up (the deflection builds up from the Euler and fluid-Coriolis loads): both laws cut the RMS of
    the tip deflection by more than 10 dB within v_max; the full 20 s runs are in gains.json."""
    K = nominal_actuator_matrix(SEED_CASE, 3)
    runs = {name: run_monolithic(SEED_CASE, law, stop_time=6.0, step=1e-3)
            for name, law in (("passive", PassiveLaw(2)), ("pd", PDLaw(K, 200.0)),
                              ("ar", AdaptiveRobustLaw(K, 200.0)))}
    rms = {k: float(np.sqrt(np.mean(r["tip_lateral"] ** 2))) for k, r in runs.items()}
    assert rms["passive"] > 5e-3  # the passive pipe really deflects (about 10 mm RMS over the window)
    for k in ("pd", "ar"):
        assert 20 * np.log10(rms["passive"] / rms[k]) > 10.0, (k, rms)
        assert np.max(np.abs(runs[k]["v_a"])) <= 200.0
        assert np.max(np.abs(runs[k]["v_a"])) > 50.0  # the actuator is really used
