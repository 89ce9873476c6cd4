"""Controller FMUs in FMPy: the same voltages as the pure laws, the closed loop with the plant FMU equal to
the monolithic runner, state save/restore, serialisation, reset and independent instances. The pure laws are made
by ``make_law``, as the FMUs make theirs (compiled C where it is built, else numpy: tests/test_compiled_laws.py
compares the two)."""
from __future__ import annotations

import numpy as np
import pytest
from fmu_support import N_MODES, PLANT_OUTPUTS_Q, PLANT_OUTPUTS_QD, VA, Instance, built_fmus

from fmu_controller.kernel.compiled import make_law
from fmu_controller.laws import AdaptiveRobustLaw, PassiveLaw, PDLaw, default_gains, nominal_actuator_matrix
from fmu_plant import PlantParameters

M = 2 * N_MODES
INPUTS = PLANT_OUTPUTS_Q + PLANT_OUTPUTS_QD
NOMINAL = dict(piezo_x0=0.3, piezo_length=0.25, v_max=150.0)  # differs from the plant's defaults on purpose


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def ar_settings():
    g = default_gains(N_MODES)["adaptive_robust"]
    K_D = g["K_D"] * np.linspace(1.0, 2.0, M)
    gamma = np.array([0.5, 2.0, 3.0])
    fmu = dict(NOMINAL)
    fmu.update({f"K_D[{k + 1}]": x for k, x in enumerate(K_D)})
    fmu.update({f"gamma[{k + 1}]": x for k, x in enumerate(gamma)})
    fmu.update({"mu0[1]": 0.01, "epsilon0": 0.02, "law": 2})  # law = seed
    K = nominal_actuator_matrix(PlantParameters(**NOMINAL), N_MODES)
    law = make_law(AdaptiveRobustLaw, K, 150.0, K_D=K_D, Lambda=g["Lambda"], gamma=gamma, epsilon0=0.02,
                   K_epsilon=g["K_epsilon"], mu0=[0.01, g["mu0"][1], g["mu0"][2]])
    return fmu, law


def pd_settings():
    g = default_gains(N_MODES)["pd"]
    kp = g["kp"] * 3.0
    fmu = dict(NOMINAL, **{f"kp[{k + 1}]": x for k, x in enumerate(kp)})
    K = nominal_actuator_matrix(PlantParameters(**NOMINAL), N_MODES)
    return fmu, make_law(PDLaw, K, 150.0, kp=kp, kd=g["kd"])


SETTINGS = {"AdaptiveRobustController": ar_settings, "PDController": pd_settings,
            "PassiveController": lambda: ({}, PassiveLaw(2))}


def plant_like_inputs(k: int):
    """Deterministic q, qd sequences of plant-like size; large enough now and then to saturate."""
    s = np.sin(0.07 * k + np.arange(M)) * (1e-3 + 20.0 * (k % 37 == 0))
    c = np.cos(0.05 * k + np.arange(M)) * 1e-2
    return s, c


STEPS = [1e-3] * 40 + [3e-3] * 20 + [0.5e-3] * 30


def drive(inst: Instance, law, steps, k0=0, t0=0.0, check=True):
    """Set inputs, read v_a, step; compare with the pure law at every communication point."""
    t = t0
    out = []
    for k, h in enumerate(steps, k0):
        q, qd = plant_like_inputs(k)
        inst.set_reals(INPUTS, np.concatenate([q, qd]))
        v = inst.reals(VA)
        if law is not None:
            assert np.array_equal(v, law.output(q, qd)), f"step {k}"
            law.advance(t + h, q, qd)
        inst.step(h)
        t += h
        out.append(v)
    return out


@pytest.mark.parametrize("model", list(SETTINGS))
def test_controller_fmu_matches_its_law(fmus, model):
    fmu_values, law = SETTINGS[model]()
    law.reset(0.0)
    inst = Instance(fmus[model], model).initialize(**fmu_values)
    out = drive(inst, law, STEPS)
    if model != "PassiveController":
        assert np.abs(out).max() == 150.0  # saturation reached (v_max of the nominal plant)
        assert np.abs(out).max(axis=1).min() < 150.0  # and left
    inst.close()


def test_controller_output_is_direct_feedthrough_from_initialisation_on(fmus):
    fmu_values, law = ar_settings()
    law.reset(0.0)
    inst = Instance(fmus["AdaptiveRobustController"])
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set_values(fmu_values)
    q, qd = plant_like_inputs(3)
    inst.set_reals(INPUTS, np.concatenate([q, qd]))
    assert np.array_equal(inst.reals(VA), law.output(q, qd))  # an initial unknown, before any step
    inst.fmu.exitInitializationMode()
    assert np.array_equal(inst.reals(VA), law.output(q, qd))
    inst.close()


def test_controller_state_save_restore_and_serialization(fmus):
    fmu_values, _ = ar_settings()
    inst = Instance(fmus["AdaptiveRobustController"], "a").initialize(**fmu_values)
    drive(inst, None, STEPS[:50])
    saved = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(saved)
    t_saved = inst.t
    first = drive(inst, None, STEPS[50:], 50, t_saved)
    inst.set(**{"K_D[1]": 5.0})  # tunable gain changed after the save: restored with the state
    inst.fmu.setFMUstate(saved)
    inst.t = t_saved
    second = drive(inst, None, STEPS[50:], 50, t_saved)
    assert inst.get("K_D[1]") == fmu_values["K_D[1]"]
    other = Instance(fmus["AdaptiveRobustController"], "b")
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(data))
    other.t = t_saved
    third = drive(other, None, STEPS[50:], 50, t_saved)
    for a, b, c in zip(first, second, third):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    inst.fmu.freeFMUstate(saved)
    inst.close()
    other.close()


def test_controller_reset_and_two_instances(fmus):
    fmu_values, law_a = ar_settings()
    _, law_b = ar_settings()
    law_a.reset(0.0)
    law_b.reset(0.0)
    a = Instance(fmus["AdaptiveRobustController"], "a").initialize(**fmu_values)
    drive(a, None, STEPS[:20])
    a.fmu.reset()
    assert a.get("K_D[1]") == default_gains(N_MODES)["adaptive_robust"]["K_D"][0]
    a.initialize(**fmu_values)
    b = Instance(fmus["AdaptiveRobustController"], "b").initialize(**fmu_values)
    t = 0.0
    for k, h in enumerate(STEPS[:40]):  # a sees the inputs of step k, b those of step k + 100
        for inst, law, j in ((a, law_a, k), (b, law_b, k + 100)):
            q, qd = plant_like_inputs(j)
            inst.set_reals(INPUTS, np.concatenate([q, qd]))
            assert np.array_equal(inst.reals(VA), law.output(q, qd))
            law.advance(t + h, q, qd)
        a.step(h)
        b.step(h)
        t += h
    assert not np.array_equal(law_a.mu_hat, law_b.mu_hat)
    a.close()
    b.close()


def test_closed_loop_of_fmus_equals_the_monolithic_runner(fmus):
    """Plant + adaptive-robust FMUs stepped by hand (Gauss-Seidel: plant outputs -> controller -> plant),
    0.5 s at 1 ms: the same numbers as harness.studies.monolithic, bit for bit."""
    from harness.studies.monolithic import run_monolithic

    params = PlantParameters(U=1.0, omega=2.0, t_spinup=1.0)
    K = nominal_actuator_matrix(params, N_MODES)
    g = default_gains(N_MODES)["adaptive_robust"]
    ref = run_monolithic(params, make_law(AdaptiveRobustLaw, K, params.v_max, **g), N_MODES, stop_time=0.5, step=1e-3)
    plant = Instance(fmus["RotatingPipe"], "plant").initialize(U=1.0, omega=2.0, t_spinup=1.0)
    ctrl = Instance(fmus["AdaptiveRobustController"], "ctrl").initialize(law=2)  # law = seed
    states, tips, volts = [], [], []
    for k in range(501):
        y = plant.reals(INPUTS)
        ctrl.set_reals(INPUTS, y)
        v = ctrl.reals(VA)
        states.append(y)
        tips.append(plant.get("tip_lateral"))
        volts.append(v)
        if k == 500:
            break
        plant.set_reals(VA, v)
        plant.fmu.doStep(k * 1e-3, 1e-3)
        ctrl.fmu.doStep(k * 1e-3, 1e-3)
        plant.t = ctrl.t = (k + 1) * 1e-3
    assert np.array_equal(np.array(states), np.hstack([ref["q"], ref["qd"]]))
    assert np.array_equal(np.array(volts), ref["v_a"])
    # the runner evaluates the tip from the recorded q with a matrix product: equal to round-off
    np.testing.assert_allclose(tips, ref["tip_lateral"], rtol=1e-13, atol=1e-18)
    assert abs(tips[-1]) > 1e-3
    plant.close()
    ctrl.close()


def test_default_law_closed_loop_of_fmus_equals_the_monolithic_runner(fmus):
    """The default law (law = feedforward, reading the plant's Omega and Omega_dot), 0.5 s of a 1 s spin-up with
    flow at 1 ms, stepped by hand: the same voltages as the pure law in harness.studies.monolithic."""
    from fmu_controller.laws import default_law_gains
    from fmu_controller.robust import FeedforwardAdaptiveRobustLaw, nominal_quasi_static
    from harness.studies.monolithic import run_monolithic

    params = PlantParameters(U=0.5, omega=1.0, t_spinup=1.0, piezo_stiffness=False)
    law = make_law(FeedforwardAdaptiveRobustLaw, nominal_quasi_static(params, N_MODES), params.v_max,
                   **default_law_gains(N_MODES, "seed"), **{
                       k: v for k, v in default_gains(N_MODES)["adaptive_robust"].items()
                       if k in ("gamma", "epsilon0", "K_epsilon", "mu0")})
    ref = run_monolithic(params, law, N_MODES, stop_time=0.5, step=1e-3)
    plant = Instance(fmus["RotatingPipe"], "plant").initialize(U=0.5, omega=1.0, t_spinup=1.0, piezo_stiffness=False)
    ctrl = Instance(fmus["AdaptiveRobustController"], "ctrl").initialize(U=0.5, piezo_stiffness=False)
    assert ctrl.get("law") == 1
    names = INPUTS + ["Omega", "Omega_dot"]
    volts, hubs = [], []
    for k in range(501):
        y = plant.reals(names)
        hubs.append(y[-2:].copy())
        ctrl.set_reals(names, y)
        v = ctrl.reals(VA)
        volts.append(v)
        if k == 500:
            break
        plant.set_reals(VA, v)
        plant.fmu.doStep(k * 1e-3, 1e-3)
        ctrl.fmu.doStep(k * 1e-3, 1e-3)
    # the plant FMU's Omega(t) and the runner's hub_motion(k h) agree to round-off only (the FMU's time is a sum
    # of steps); fed the runner's values the FMU gives its voltages to 1e-9 V, fed the plant's the closed loops
    # drift apart by up to ~4e-4 V at a few steps of the 500 (round-off amplified in the loop)
    np.testing.assert_allclose(np.array(hubs), np.vstack([ref["Omega"], ref["Omega_dot"]]).T, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(np.array(volts), ref["v_a"], rtol=0, atol=1e-5 * params.v_max)
    assert np.abs(ref["v_a"]).max() > 10.0
    plant.close()
    ctrl.close()
