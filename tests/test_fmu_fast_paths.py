"""The batched fmi2GetReal / fmi2SetReal fast paths of the FMUs (fmu_common/slave.py) answer exactly as
the general per-variable path: same values, same rejections, the outputs of the last completed step."""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmu_support import (N_MODES, PLANT_COMPARED, PLANT_OUTPUTS_Q, PLANT_OUTPUTS_QD, VA, Instance, built_fmus,
                         expect_error)

from fmu_controller.laws import AdaptiveRobustLaw, nominal_actuator_matrix
from fmu_plant import PlantParameters

OUTPUTS = PLANT_COMPARED + ["theta", "Omega", "Omega_dot"]
INPUTS = PLANT_OUTPUTS_Q + PLANT_OUTPUTS_QD


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


def test_plant_batched_reads_equal_the_general_path_and_follow_steps_and_states(fmus):
    inst = Instance(fmus["RotatingPipe"], "plant").initialize(U=1.0, omega=2.0, t_spinup=0.5)
    for k in range(20):
        inst.set_reals(VA, [100.0 * math.sin(0.1 * k), -50.0])
        inst.step(1e-3)
    fast = inst.reals(OUTPUTS)
    general = inst.reals(["U"] + OUTPUTS)  # a parameter first: not a planned list, per-variable path
    assert general[0] == 1.0 and np.array_equal(general[1:], fast)
    mixed = inst.reals(OUTPUTS[::-1] + VA + ["v_max"])  # outputs (any order), then other variables
    assert np.array_equal(mixed[:len(OUTPUTS)], fast[::-1]) and mixed[-3:].tolist() == [
        100.0 * math.sin(1.9), -50.0, 200.0]
    saved = inst.fmu.getFMUstate()
    inst.step(1e-3)
    assert not np.array_equal(inst.reals(OUTPUTS), fast)  # new values after a step
    inst.fmu.setFMUstate(saved)
    assert np.array_equal(inst.reals(OUTPUTS), fast)  # a restored state's outputs, without a step
    inst.fmu.freeFMUstate(saved)
    inst.close()


def test_plant_outputs_stay_at_the_last_completed_step_after_a_failed_step(fmus):
    inst = Instance(fmus["RotatingPipe"], "plant").initialize(U=40.0, omega=2.0, t_spinup=1.0)  # diverges
    for _ in range(200):
        good = inst.reals(OUTPUTS)
        try:
            inst.step(1e-2)
        except Exception:
            break
    else:
        pytest.fail("the state did not diverge")
    assert "deflection larger than the pipe" in inst.errors()[-1]
    assert np.array_equal(inst.reals(OUTPUTS), good)
    inst.close()


def test_a_batched_set_with_one_bad_value_rejects_that_value_only(fmus):
    plant = Instance(fmus["RotatingPipe"], "plant").initialize()
    plant.set_reals(VA, [1.0, 2.0])
    expect_error(plant, lambda: plant.set_reals(VA, [10.0, 250.0]), "input 'v_a[2]' = 250.0 V is not accepted")
    assert plant.reals(VA).tolist() == [10.0, 2.0]  # as one set per variable: the good value is stored
    plant.close()

    ctrl = Instance(fmus["AdaptiveRobustController"], "ctrl").initialize(law=2)  # law = seed
    law = AdaptiveRobustLaw(nominal_actuator_matrix(PlantParameters(), N_MODES), 200.0)
    law.reset(0.0)
    x = np.linspace(-1e-3, 1e-3, len(INPUTS))
    for y in (-x, x):  # a new batch of inputs, a new output
        ctrl.set_reals(INPUTS, y)
        assert np.array_equal(ctrl.reals(VA), law.output(y[:6], y[6:]))
    bad = 2 * x
    bad[INPUTS.index("q2[2]")] = math.nan
    expect_error(ctrl, lambda: ctrl.set_reals(INPUTS, bad), "input 'q2[2]' = nan m is not accepted")
    stored = np.where(np.isnan(bad), x, bad)
    assert np.array_equal(ctrl.reals(INPUTS), stored)
    assert np.array_equal(ctrl.reals(VA), law.output(stored[:6], stored[6:]))  # from the stored inputs
    ctrl.close()


def test_harness_bound_calls_check_the_status_like_call(fmus):
    from harness.cosim.fmi import FMUInstance
    from harness.errors import FMUCallError

    inst = FMUInstance(fmus["RotatingPipe"], "plant")
    inst.setup_experiment(0.0)
    inst.enter_initialization_mode()
    inst.exit_initialization_mode()
    vrs, values = inst.buffer(VA)
    set_va, get_va = inst.setter(vrs, values), inst.getter(vrs, values)
    values[0], values[1] = 250.0, 1.0
    with pytest.raises(FMUCallError) as info:
        set_va()
    assert info.value.call == "fmi2SetReal" and info.value.status == 3
    assert any("'v_a[1]' = 250.0 V is not accepted" in m for m in info.value.messages)
    values[0] = values[1] = 0.0
    get_va()
    assert list(values) == [0.0, 1.0]
    inst.close()
    with pytest.raises(FMUCallError):  # a closed instance is reported, not called
        get_va()


def test_plant_reuses_its_input_segment_with_the_same_numbers():
    """With a prescribed hub and flow the plant keeps the input segment of the last step while the driven values
    stay the same (fmu_plant/fmi/plant.py step): bit for bit what a new segment per step gives, through a tip-force
    jump and back, a saved and restored FMU state and a tunable change."""
    from harness.packaging.native_fmu import python_slave

    def plant(reuse: bool):
        s = python_slave("RotatingPipe", N_MODES)
        s.enter_initialization_mode()
        s.set_real([s.port["U"].value_reference, s.port["t_spinup"].value_reference], [0.8, 0.3])
        s.exit_initialization_mode()
        return s, reuse

    names = PLANT_OUTPUTS_Q + PLANT_OUTPUTS_QD + ["tip_lateral", "hub_torque", "theta"]
    runs = [plant(True), plant(False)]
    traces = [[], []]
    for (s, reuse), trace in zip(runs, traces):
        vr = {n: s.port[n].value_reference for n in names + VA + ["F_tip", "U"]}
        t, saved = 0.0, None
        for k in range(160):
            if k in (40, 80):
                s.set_real([vr["F_tip"]], [5.0 if k == 40 else 0.0])
            if k == 100:
                s.set_real([vr["U"]], [0.9])  # tunable: a new model continues the motion
            if k == 120:
                saved = s._get_fmu_state()
            if k == 140:
                s._set_fmu_state(saved)
                t = 120e-3
            s.set_real([vr["v_a[1]"], vr["v_a[2]"]], [80.0 * math.sin(0.05 * k), -30.0])
            if not reuse:
                s._held = None  # a new segment at every step, as before the reuse
            assert s.do_step(t, 1e-3)
            if reuse and k not in (40, 80):  # a jump of F_tip starts a segment that is not kept (a restart there)
                assert s._held is not None, k  # prescribed hub and flow: the segment is kept
            t += 1e-3
            trace.append(s.get_real([vr[n] for n in names]))
    assert np.array_equal(np.array(traces[0]), np.array(traces[1]))
    assert np.isfinite(np.array(traces[0])).all()
