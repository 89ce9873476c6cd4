"""RotatingPipe.fmu in FMPy: the same numbers as the pure plant code, state save/restore, serialisation,
reset and independent instances (issue 3, evidence)."""
from __future__ import annotations

import numpy as np
import pytest
from fmu_support import (PLANT_COMPARED, VA, Instance, PurePlant, built_fmus)

from fmu_plant import PlantParameters
from fmu_plant.hub import hub_motion


@pytest.fixture(scope="module")
def plant(tmp_path_factory):
    return built_fmus(tmp_path_factory)["RotatingPipe"]


def voltages(k: int) -> list[float]:
    return [150.0 * np.sin(0.05 * k), -90.0 * np.cos(0.03 * k)]


# variable communication steps, several of them subdivided (max_internal_step = 1 ms)
STEPS = [1e-3] * 60 + [2.5e-3] * 30 + [0.7e-3] * 40 + [4e-3] * 20


def run(inst: Instance, steps, k0=0) -> list[np.ndarray]:
    out = []
    for k, h in enumerate(steps, k0):
        inst.set_reals(VA, voltages(k))
        inst.step(h)
        out.append(inst.reals(PLANT_COMPARED + ["theta", "Omega", "Omega_dot"]))
    return out


def test_plant_fmu_matches_the_pure_code_bit_for_bit(plant):
    params = dict(U=1.0, omega=2.0, t_spinup=2.0, m_tip=0.05)
    inst = Instance(plant).initialize(**params)
    pure = PurePlant(PlantParameters(**params))
    assert np.array_equal(inst.reals(PLANT_COMPARED), pure.outputs())
    t = 0.0
    for k, h in enumerate(STEPS):
        inst.set_reals(VA, voltages(k))
        inst.step(h)
        pure.step(h, voltages(k))
        t += h
        assert np.array_equal(inst.reals(PLANT_COMPARED), pure.outputs()), f"step {k}"
        assert inst.reals(["theta", "Omega", "Omega_dot"]).tolist() == list(hub_motion(t, 2.0, 2.0))
    assert abs(inst.get("tip_lateral")) > 1e-4  # the run did something
    inst.close()


def test_initial_values_and_constants(plant):
    inst = Instance(plant)
    inst.fmu.setupExperiment(startTime=2.0)
    inst.fmu.enterInitializationMode()
    inst.set(omega=1.5, spinup_profile=3)  # constant: Omega = omega from the start
    assert inst.get("Omega") == 1.5 and inst.get("theta") == 3.0 and inst.get("tip_lateral") == 0.0
    assert inst.get("n_modes") == 3 and inst.get("n_channels") == 2
    assert inst.get("fmu_code").startswith("pipe-cosim")
    inst.fmu.exitInitializationMode()
    inst.t = 2.0
    inst.step(1e-3)
    assert inst.get("Omega") == 1.5
    inst.close()


def test_state_save_restore_is_bit_identical(plant):
    inst = Instance(plant).initialize(U=1.0)
    run(inst, STEPS[:50])
    saved = inst.fmu.getFMUstate()
    t_saved = inst.t
    first = run(inst, STEPS[50:], 50)
    inst.set(U=0.3)  # a tunable parameter changed after the save is restored with the state
    inst.fmu.setFMUstate(saved)
    inst.t = t_saved
    second = run(inst, STEPS[50:], 50)
    inst.fmu.setFMUstate(saved)  # the same state can be restored again
    inst.t = t_saved
    third = run(inst, STEPS[50:], 50)
    assert inst.get("U") == 1.0
    for a, b, c in zip(first, second, third):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    inst.fmu.freeFMUstate(saved)
    inst.close()


def test_serialized_state_survives_a_round_trip_and_a_new_instance(plant):
    inst = Instance(plant, "a").initialize(U=1.0, omega=2.0)
    run(inst, STEPS[:70])
    state = inst.fmu.getFMUstate()
    data = inst.fmu.serializeFMUstate(state)
    assert isinstance(data, bytes) and data.startswith(b"pipe-cosim FMU state v1\n")
    inst.fmu.freeFMUstate(state)
    t_saved = inst.t
    first = run(inst, STEPS[70:], 70)

    restored = inst.fmu.deSerializeFMUstate(data)
    inst.fmu.setFMUstate(restored)
    inst.t = t_saved
    assert all(np.array_equal(a, b) for a, b in zip(first, run(inst, STEPS[70:], 70)))
    inst.fmu.freeFMUstate(restored)

    other = Instance(plant, "b")  # fresh, not even initialised: the state carries mode, parameters, time
    s = other.fmu.deSerializeFMUstate(data)
    other.fmu.setFMUstate(s)
    other.t = t_saved
    assert other.get("U") == 1.0 and other.get("omega") == 2.0
    assert all(np.array_equal(a, b) for a, b in zip(first, run(other, STEPS[70:], 70)))
    other.fmu.freeFMUstate(s)
    inst.close()
    other.close()


def test_reset_returns_to_the_freshly_instantiated_fmu(plant):
    inst = Instance(plant).initialize(U=1.0)
    run(inst, STEPS[:40])
    inst.fmu.reset()
    assert inst.get("U") == 0.5 and inst.get("tip_lateral") == 0.0  # defaults, pipe at rest
    inst.initialize(U=1.0)
    after_reset = run(inst, STEPS[:40])
    fresh = Instance(plant, "fresh").initialize(U=1.0)
    assert all(np.array_equal(a, b) for a, b in zip(after_reset, run(fresh, STEPS[:40])))
    inst.close()
    fresh.close()


def test_two_instances_do_not_share_state(plant):
    a = Instance(plant, "a").initialize(U=0.5, omega=1.0)
    b = Instance(plant, "b").initialize(U=1.0, omega=2.0)
    pa = PurePlant(PlantParameters(U=0.5, omega=1.0))
    pb = PurePlant(PlantParameters(U=1.0, omega=2.0))
    for k, h in enumerate(STEPS[:80]):
        a.set_reals(VA, voltages(k))
        b.set_reals(VA, [0.0, 0.0])
        a.step(h)
        b.step(h)
        pa.step(h, voltages(k))
        pb.step(h, [0.0, 0.0])
        assert np.array_equal(a.reals(PLANT_COMPARED), pa.outputs())
        assert np.array_equal(b.reals(PLANT_COMPARED), pb.outputs())
    a.close()
    b.close()


def test_tunable_parameters_change_between_steps(plant):
    inst = Instance(plant).initialize(U=0.5)
    ref = Instance(plant, "ref").initialize(U=0.5)
    run(inst, STEPS[:30])
    run(ref, STEPS[:30])
    inst.set(U=1.0, damping_beta=1e-3, max_internal_step=5e-4)
    changed, same = run(inst, STEPS[30:60], 30), run(ref, STEPS[30:60], 30)
    assert not np.array_equal(changed[-1], same[-1])
    assert np.isfinite(changed[-1]).all()
    inst.close()
    ref.close()
