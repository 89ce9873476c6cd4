"""The plant FMU's system-level ports (issue 13 sections 2 and 4): Omega_in, Omega_dot_in, U_in, U_dot_in,
F_tip, hub_torque, flow_profile and spinup_profile = input, through FMPy.

- metadata: units, ranges and descriptions in the model description;
- the FMU driven through its inputs gives bit for bit what the pure code gives with PipeModel.set_inputs;
- bad values: fmi2Error naming the variable and the accepted range, the previous value stays, the instance
  keeps stepping; a step over which the flow would reverse is refused and can be retried;
- state save/restore keeps the input segment.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmu_support import PLANT_OUTPUTS_Q, PLANT_OUTPUTS_QD, Instance, built_fmus, expect_error, substeps

from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters

DRIVEN = ["Omega_in", "Omega_dot_in", "U_in", "U_dot_in", "F_tip"]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return built_fmus(tmp_path_factory)["RotatingPipe"]


@pytest.fixture
def plant(fmu):
    inst = Instance(fmu, "plant")
    yield inst
    inst.close()


def drive(k: int, h: float) -> list[float]:
    """Inputs at communication point k: a drive whose speed follows its held acceleration, a pump, a force."""
    t = k * h
    Omd = 3.0 * math.sin(2.0 * t) + 1.0
    Om = (1.5 * (1.0 - math.cos(2.0 * t)) + t) if k else 0.0  # the integral of Omd (no jumps in the speed)
    return [Om, Omd, 0.5 + 0.2 * math.sin(3.0 * t), 0.6 * math.cos(3.0 * t), 4.0 * math.sin(5.0 * t)]


def test_ports_in_the_model_description(fmu):
    inst = Instance(fmu)
    v = inst.variables
    units = {"Omega_in": "rad/s", "Omega_dot_in": "rad/s2", "U_in": "m/s", "U_dot_in": "m/s2", "F_tip": "N",
             "hub_torque": "N.m"}
    for name, unit in units.items():
        assert v[name].unit == unit, name
        assert v[name].causality == ("output" if name == "hub_torque" else "input")
        assert len(v[name].description) > 40
    assert v["U_in"].min == "0" or float(v["U_in"].min) == 0.0
    assert float(v["F_tip"].start) == 0.0
    assert "accepted: a finite number in [0, inf) m/s" in v["U_in"].description
    assert "not the hub's own inertia" in v["hub_torque"].description
    items = {t.name: [i.name for i in t.items] for t in inst.md.typeDefinitions}
    assert items["SpinupProfile"] == ["smooth", "ramp", "constant", "input"]
    assert items["FlowProfile"] == ["constant", "input"]
    # hub_torque has no direct feedthrough: it is the torque at the end of the step, with the inputs held over it
    out = {u.variable.name: u for u in inst.md.outputs}
    assert not out["hub_torque"].dependencies
    inst.close()


def test_driven_fmu_matches_the_pure_code_bit_for_bit(plant):
    h = 2.5e-3  # two internal steps of 1.25 ms per communication step
    params = dict(spinup_profile="input", flow_profile="input", m_tip=0.05)
    plant.initialize(spinup_profile=4, flow_profile=2, m_tip=0.05)
    model = PipeModel(PlantParameters(**params), 3)
    model.set_inputs(0.0, *[0.0, 0.0, 0.5, 0.0, 0.0])
    integ = NewmarkIntegrator(model)
    n, hs = substeps(h, 1e-3)
    for k in range(120):
        u = drive(k, h)
        t = plant.t  # the communication point as the master passes it (a running sum of the steps)
        plant.set_reals(DRIVEN, u)
        plant.step(h)
        model.set_inputs(t, *u)
        for _ in range(n):
            integ.step(hs)
        got = plant.reals(PLANT_OUTPUTS_Q + PLANT_OUTPUTS_QD + ["Omega", "Omega_dot", "theta", "hub_torque"])
        hub = model.hub(t + h, left=True)
        # the FMU evaluates the torque with the integrator's backend (the kernel's torque terms when compiled)
        torque_of = integ.kernel_model if integ.backend == "c" else model
        torque = torque_of.hub_torque(integ.q, integ.qd, integ.qdd, hub.Omega, hub.Omega_dot, hub.U, hub.U_dot,
                                      hub.F_tip)
        exp = np.concatenate([integ.q, integ.qd, [hub.Omega, hub.Omega_dot, hub.theta, torque]])
        assert np.array_equal(got, exp), (k, got - exp)
    assert abs(plant.get("tip_lateral")) > 1e-4 and abs(plant.get("hub_torque")) > 0.1


def test_hub_torque_in_every_profile_and_before_the_first_step(plant):
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    plant.set(spinup_profile=2, t_spinup=1.0, omega=2.0, U=0.0)  # ramp: Omega_dot = 2 from t = 0
    # at rest the pipe carries no bending moment, so the hub's torque starts near zero (the points do not
    # accelerate yet: only the trial functions' share of the rigid rotation field is resisted); "near": under 2 % of
    # the rigid pipe's I Omega_dot (about 1.36 kg m^2 x 2 rad/s^2 = 2.7 N m), a share that depends on the basis
    t0 = plant.get("hub_torque")
    assert math.isfinite(t0) and abs(t0) < 0.05
    plant.fmu.exitInitializationMode()
    h = 2.5e-3
    torques = [t0]
    for _ in range(400):
        plant.step(h)
        torques.append(plant.get("hub_torque"))
    # no flow: the torque's integral is the angular momentum the pipe has gained, H = dT/dOmega
    q = plant.reals(PLANT_OUTPUTS_Q)
    qd = plant.reals(PLANT_OUTPUTS_QD)
    p = PlantParameters(U=0.0)
    H = PipeModel(p, 3).angular_momentum(q, qd, plant.get("Omega"))
    impulse = h * (np.sum(torques) - 0.5 * (torques[0] + torques[-1]))
    assert abs(impulse - H) < 2e-3 * abs(H), (impulse, H)
    # the rigid-body estimate I Omega misses the flexible part by much more than that
    r, L = p.r_hub, p.L
    mu = p.pipe_mass_per_length + p.fluid_mass_per_length
    a, b = r + p.piezo_x0, r + p.piezo_x0 + p.piezo_length
    I = mu * ((r + L) ** 3 - r**3) / 3 + p.piezo_mass_per_length * (b**3 - a**3) / 3 + p.m_tip * (r + L) ** 2
    assert abs(I * plant.get("Omega") - H) > 10 * 2e-3 * abs(H)


@pytest.mark.parametrize("name, value, fragments", [
    ("Omega_in", math.nan, ("input 'Omega_in' = nan rad/s is not accepted", "accepted: a finite number")),
    ("Omega_dot_in", math.inf, ("input 'Omega_dot_in' = inf rad/s2 is not accepted", "accepted: a finite number")),
    ("U_in", -0.5, ("input 'U_in' = -0.5 m/s is not accepted", "accepted: a finite number in [0, inf) m/s")),
    ("U_in", math.nan, ("input 'U_in' = nan m/s is not accepted", "[0, inf) m/s")),
    ("U_dot_in", -math.inf, ("input 'U_dot_in' = -inf m/s2 is not accepted", "accepted: a finite number")),
    ("F_tip", math.nan, ("input 'F_tip' = nan N is not accepted", "accepted: a finite number")),
])
def test_bad_driven_input_is_rejected_and_the_instance_carries_on(plant, name, value, fragments):
    plant.initialize(spinup_profile=4, flow_profile=2)
    plant.set(Omega_in=0.0, Omega_dot_in=1.0, U_in=0.4)
    expect_error(plant, lambda: plant.set(**{name: value}), "fmi2SetReal", *fragments)
    assert plant.get(name) == {"Omega_in": 0.0, "Omega_dot_in": 1.0, "U_in": 0.4}.get(name, 0.0)  # kept
    # also inside a batch with valid values (the fast path hands the batch to the checked path)
    expect_error(plant, lambda: plant.set_reals(["v_a[1]", name], [10.0, value]), name)
    plant.step(1e-2)
    assert plant.get("Omega") == pytest.approx(1e-2) and math.isfinite(plant.get("hub_torque"))


def test_bad_profile_parameter_is_rejected(plant):
    plant.fmu.setupExperiment(startTime=0.0)
    plant.fmu.enterInitializationMode()
    expect_error(plant, lambda: plant.set(flow_profile=3), "parameter 'flow_profile' = 3 is not accepted",
                 "1 (constant), 2 (input)")
    expect_error(plant, lambda: plant.set(spinup_profile=5), "parameter 'spinup_profile' = 5", "4 (input)")
    plant.fmu.exitInitializationMode()
    expect_error(plant, lambda: plant.set(flow_profile=2), "parameter 'flow_profile' is fixed")


def test_step_over_which_the_flow_would_reverse_is_refused_and_can_be_retried(plant):
    plant.initialize(flow_profile=2)
    plant.set(U_in=0.01, U_dot_in=-2.0)
    expect_error(plant, lambda: plant.step(1e-2), "input 'U_dot_in' = -2.0 m/s2 is not accepted with U_in = 0.01 m/s",
                 "the flow would reverse", "accepted: U_dot_in >= -U_in / h = -1 m/s2")
    assert plant.t == 0.0
    plant.set(U_dot_in=-1.0)  # reaches U = 0 exactly at the end of the step: accepted
    plant.step(1e-2)
    assert plant.t == pytest.approx(1e-2)
    plant.set(U_in=0.0, U_dot_in=0.0)
    plant.step(1e-2)


def test_state_restore_keeps_the_input_segment(plant):
    plant.initialize(spinup_profile=4, flow_profile=2)
    h = 5e-3
    for k in range(20):
        plant.set_reals(DRIVEN, drive(k, h))
        plant.step(h)
    saved, t_saved = plant.fmu.getFMUstate(), plant.t
    names = PLANT_OUTPUTS_Q + ["Omega", "theta", "hub_torque"]
    before = plant.reals(names)

    def run():
        out = []
        for k in range(20, 40):
            plant.set_reals(DRIVEN, drive(k, h))
            plant.step(h)
            out.append(plant.reals(names))
        return np.array(out)

    first = run()
    plant.fmu.setFMUstate(saved)
    plant.t = t_saved
    assert np.array_equal(plant.reals(names), before)
    assert np.array_equal(run(), first)
    data = plant.fmu.serializeFMUstate(saved)
    plant.fmu.setFMUstate(plant.fmu.deSerializeFMUstate(data))
    plant.t = t_saved
    assert np.array_equal(run(), first)
