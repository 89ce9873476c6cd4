"""Every class of bad input through FMPy: fmi2Error (never fmi2Fatal) with a log message that names the
variable, the value and the accepted range, and the importing process (this one) carries on."""
from __future__ import annotations

import math

import pytest
from fmu_support import VA, Instance, built_fmus, expect_error


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


@pytest.fixture
def plant(fmus):
    inst = Instance(fmus["RotatingPipe"], "plant")
    yield inst
    inst.close()


def initialized(inst: Instance, **parameters) -> Instance:
    return inst.initialize(**parameters)


# -- inputs ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value, shown", [(math.nan, "nan"), (math.inf, "inf"), (-math.inf, "-inf"), (250.0, "250.0")])
def test_bad_plant_input_is_rejected(plant, value, shown):
    initialized(plant)
    expect_error(plant, lambda: plant.set(**{"v_a[1]": value}),
                 f"input 'v_a[1]' = {shown} V is not accepted", "accepted: a finite voltage in [-v_max, v_max] = "
                 "[-200, 200] V")
    assert plant.get("v_a[1]") == 0.0  # the previous value stays
    plant.step(1e-3)  # and the FMU carries on
    assert plant.get("Omega") > 0.0


def test_input_limit_follows_the_tunable_v_max(plant):
    initialized(plant, v_max=50.0)
    expect_error(plant, lambda: plant.set(**{"v_a[2]": -60.0}), "'v_a[2]' = -60.0 V", "[-50, 50] V")
    plant.set(**{"v_a[2]": -50.0})


# -- parameters --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, value, fragments", [
    ("L", math.nan, ("parameter 'L' = nan m is not accepted", "accepted: a finite number in (0, inf) m")),
    ("L", -1.0, ("parameter 'L' = -1.0 m", "(0, inf) m")),
    ("r_in", math.inf, ("parameter 'r_in' = inf m", "[0, inf) m")),
    ("t_spinup", 0.0, ("parameter 't_spinup' = 0.0 s", "(0, inf) s")),
    ("damping_beta", -1e-3, ("parameter 'damping_beta' = -0.001 s", "[0, inf) s")),
    ("max_internal_step", 0.0, ("parameter 'max_internal_step' = 0.0 s", "(0, inf) s")),
    ("spinup_profile", 7, ("parameter 'spinup_profile' = 7 is not accepted", "1 (smooth), 2 (ramp), 3 (constant)")),
    ("end_velocity", 0, ("parameter 'end_velocity' = 0", "1 (absolute), 2 (relative)")),
])
def test_bad_plant_parameter_is_rejected(plant, name, value, fragments):
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    default = plant.get(name)
    expect_error(plant, lambda: plant.set(**{name: value}), "fmi2Set", *fragments)
    assert plant.get(name) == default
    plant.fmu.exitInitializationMode()  # the defaults still make a valid FMU
    plant.step(1e-3)


@pytest.mark.parametrize("parameters, fragments", [
    (dict(piezo_x0=0.9), ("fmi2ExitInitializationMode", "parameter 'piezo_x0' = 0.9 is not accepted",
                          "[0, L - piezo_length] = [0, 0.8] m", "lies on the pipe")),
    (dict(L=0.5), ("parameter 'piezo_x0' = 0.4", "[0, 0.3] m")),
    (dict(r_in=0.03), ("parameter 'r_in' = 0.03", "[0, r_out) = [0, 0.025) m")),
    (dict(piezo_length=1.5), ("'piezo_x0'", "lies on the pipe")),
])
def test_inconsistent_parameters_fail_the_initialisation(plant, parameters, fragments):
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    plant.set_values(parameters)
    expect_error(plant, plant.fmu.exitInitializationMode, *fragments)
    expect_error(plant, lambda: plant.fmu.doStep(0.0, 1e-3), "refused", "stopped after an error", "fmi2Reset")
    plant.fmu.reset()  # recovery: back to the defaults, which initialise
    plant.initialize()
    plant.step(1e-3)


def test_fixed_parameters_and_outputs_cannot_be_set_while_stepping(plant):
    initialized(plant)
    expect_error(plant, lambda: plant.set(L=2.0), "parameter 'L' is fixed", "fmi2ExitInitializationMode")
    expect_error(plant, lambda: plant.set(tip_lateral=0.1), "'tip_lateral' has causality 'output'")
    expect_error(plant, lambda: plant.set(n_modes=4), "'n_modes' has causality 'local'")
    expect_error(plant, lambda: plant.fmu.setReal([10_000], [1.0]), "no Real variable has valueReference 10000")
    plant.set(U=1.0)  # tunable: fine
    plant.step(1e-3)


def test_a_tunable_change_is_checked_against_the_whole_parameter_set(plant):
    initialized(plant)
    expect_error(plant, lambda: plant.set(U=-1.0), "parameter 'U' = -1.0 m/s", "[0, inf) m/s")
    assert plant.get("U") == 0.5


@pytest.mark.parametrize("model", ["RotatingPipe", "PassiveController"])
def test_calls_in_the_wrong_state_are_refused(fmus, model):
    """FMI 2.0 co-simulation state machine (section 4.2.4): fmi2SetupExperiment only after fmi2Instantiate or
    fmi2Reset, fmi2EnterInitializationMode once, fmi2ExitInitializationMode only after it."""
    inst = Instance(fmus[model], model)
    expect_error(inst, inst.fmu.exitInitializationMode, "fmi2ExitInitializationMode: refused in mode 'instantiated'",
                 "accepted: after fmi2EnterInitializationMode")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    expect_error(inst, inst.fmu.enterInitializationMode, "refused in mode 'initialization'",
                 "accepted: once, after fmi2Instantiate or fmi2Reset")
    inst.fmu.exitInitializationMode()
    inst.step(1e-3)
    expect_error(inst, lambda: inst.fmu.setupExperiment(startTime=0.0), "fmi2SetupExperiment: refused in mode "
                 "'stepping'", "before fmi2EnterInitializationMode")
    expect_error(inst, inst.fmu.enterInitializationMode, "refused in mode 'stepping'")
    inst.step(1e-3)  # the refused calls changed nothing: the FMU's time is still 1 ms
    inst.fmu.reset()
    inst.initialize()
    inst.close()


# -- steps -------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf])
def test_bad_step_size_is_rejected(plant, h):
    initialized(plant)
    expect_error(plant, lambda: plant.fmu.doStep(0.0, h), f"communicationStepSize = {h!r} s is not accepted",
                 "accepted: a finite number > 0 s")
    plant.step(1e-3)  # a rejected step leaves the FMU usable


def test_step_from_the_wrong_time_is_rejected(plant):
    initialized(plant)
    plant.step(1e-3)
    expect_error(plant, lambda: plant.fmu.doStep(0.5, 1e-3), "currentCommunicationPoint = 0.5 s is not accepted",
                 "the FMU's time 0.001 s")
    plant.step(1e-3)


def test_step_needing_too_many_substeps_is_rejected(plant):
    initialized(plant, max_internal_step=1e-9)
    expect_error(plant, lambda: plant.fmu.doStep(0.0, 10.0), "needs 10000000000 internal steps",
                 "max_internal_step = 1e-09 s")


def test_diverging_state_stops_with_an_error_and_a_saved_state_recovers(plant):
    initialized(plant, U=40.0, omega=2.0, t_spinup=1.0)  # far beyond flutter: the pipe whips out
    saved = plant.fmu.getFMUstate()
    message = None
    for _ in range(200):
        try:
            plant.step(1e-2)
        except Exception:
            message = plant.errors()[-1]
            break
    assert message is not None, "the state did not diverge"
    assert "deflection larger than the pipe" in message and "L = 1 m" in message and "fmi2DoStep" in message
    expect_error(plant, lambda: plant.fmu.doStep(plant.t, 1e-2), "refused", "fmi2SetFMUstate")
    plant.fmu.setFMUstate(saved)  # FMI's way back after fmi2Error
    plant.t = 0.0
    plant.set(U=0.5)
    plant.step(1e-2)
    assert abs(plant.get("tip_lateral")) < 0.1
    plant.fmu.freeFMUstate(saved)


# -- states ------------------------------------------------------------------------------------------------
def test_foreign_or_corrupt_serialized_states_are_rejected(fmus, plant):
    initialized(plant)
    expect_error(plant, lambda: plant.fmu.deSerializeFMUstate(b"not a state"),
                 "not a state serialized by this FMU", plant.md.guid)
    ctrl = Instance(fmus["PassiveController"], "ctrl").initialize()
    data = ctrl.fmu.serializeFMUstate(ctrl.fmu.getFMUstate())
    expect_error(plant, lambda: plant.fmu.deSerializeFMUstate(data), "not a state serialized by this FMU")
    good = plant.fmu.serializeFMUstate(plant.fmu.getFMUstate())
    broken = good[:-20] + b"garbage"  # right header, damaged payload
    state = plant.fmu.deSerializeFMUstate(broken)
    expect_error(plant, lambda: plant.fmu.setFMUstate(state), "fmi2SetFMUstate", "could not be decoded")
    plant.step(1e-3)
    ctrl.close()


def test_errors_are_reported_with_logging_off(fmus):
    inst = Instance(fmus["RotatingPipe"], "quiet", logging=False).initialize()
    expect_error(inst, lambda: inst.set(**{VA[0]: math.nan}), "'v_a[1]' = nan")
    inst.close()


# -- controllers --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["AdaptiveRobustController", "PDController", "PassiveController"])
def test_bad_controller_input_is_rejected(fmus, model):
    inst = Instance(fmus[model], model).initialize()
    expect_error(inst, lambda: inst.set(**{"q2[1]": math.nan}), "input 'q2[1]' = nan m is not accepted",
                 "a finite number in (-inf, inf) m")
    expect_error(inst, lambda: inst.set(**{"q1_dot[3]": -math.inf}), "'q1_dot[3]' = -inf m/s")
    assert inst.get("v_a[1]") == 0.0
    inst.step(1e-3)
    inst.close()


@pytest.mark.parametrize("model, name, value, fragments", [
    ("AdaptiveRobustController", "K_D[1]", 0.0, ("parameter 'K_D[1]' = 0.0 N.s/m", "(0, inf) N.s/m")),
    ("AdaptiveRobustController", "Lambda[6]", math.nan, ("'Lambda[6]' = nan 1/s", "(0, inf) 1/s")),
    ("AdaptiveRobustController", "gamma[2]", -1.0, ("'gamma[2]' = -1.0 N/m2", "[0, inf) N/m2")),
    ("AdaptiveRobustController", "epsilon0", 0.0, ("'epsilon0' = 0.0 W", "(0, inf) W")),
    ("AdaptiveRobustController", "piezo_length", 0.0, ("'piezo_length' = 0.0 m", "(0, inf) m")),
    ("PDController", "kd[2]", -0.1, ("'kd[2]' = -0.1 N.s/m", "[0, inf) N.s/m")),
    ("PDController", "v_max", 0.0, ("'v_max' = 0.0 V", "(0, inf) V")),
])
def test_bad_controller_parameter_is_rejected(fmus, model, name, value, fragments):
    inst = Instance(fmus[model], model)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    expect_error(inst, lambda: inst.set(**{name: value}), *fragments)
    inst.fmu.exitInitializationMode()
    inst.step(1e-3)
    inst.close()


def test_controller_nominal_patch_outside_the_pipe_fails_the_initialisation(fmus):
    inst = Instance(fmus["AdaptiveRobustController"], "ar")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(piezo_x0=0.95)
    expect_error(inst, inst.fmu.exitInitializationMode, "parameter 'piezo_x0' = 0.95", "lies on the pipe")
    inst.close()


# -- the experiment's stop time ------------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["RotatingPipe", "AdaptiveRobustController", "PassiveController"])
def test_a_step_past_the_defined_stop_time_is_an_error(fmus, model):
    """FMI 2.0.4 section 2.1.6: with stopTimeDefined, a step past stopTime returns fmi2Error; steps that end on
    it (up to round-off of the summed steps) are fine, and the instance stays usable through fmi2Reset."""
    inst = Instance(fmus[model], "stop")
    try:
        inst.fmu.setupExperiment(startTime=0.0, stopTime=0.003)
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        t = 0.0
        for _ in range(3):  # 0.1 + 0.1 + 0.1 ms style round-off: 3 x 1e-3 lands on 0.003 within an ulp or two
            inst.fmu.doStep(t, 1e-3)
            t += 1e-3
        expect_error(inst, lambda: inst.fmu.doStep(t, 1e-3), "past stopTime = 0.003 s", "at or before stopTime")
        inst.fmu.reset()
        inst.fmu.setupExperiment(startTime=0.0)  # no stop time: any number of steps
        inst.fmu.enterInitializationMode()
        inst.fmu.exitInitializationMode()
        for k in range(5):
            inst.fmu.doStep(k * 1e-3, 1e-3)
    finally:
        inst.close()


def test_a_stop_time_before_the_start_is_an_error(fmus):
    inst = Instance(fmus["PassiveController"], "stop")
    try:
        expect_error(inst, lambda: inst.fmu.setupExperiment(startTime=1.0, stopTime=0.5),
                     "stopTime = 0.5 s is not accepted", "accepted: a finite time >= startTime = 1.0 s")
    finally:
        inst.close()
