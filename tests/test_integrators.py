"""Newmark integrator: order of convergence against the adaptive reference, energy conservation,
restarts at input jumps, state save/restore and input checks."""
import numpy as np
import pytest

from fmu_plant import DivergenceError, InputError, NewmarkIntegrator, PipeModel, PlantParameters, ScipyReference
from fmu_plant.analysis import static_response


def sample(integ, t_end, dt_out, h):
    out = []
    for k in range(int(round(t_end / dt_out))):
        integ.advance((k + 1) * dt_out, h)
        out.append((integ.model.tip_lateral(integ.q), integ.model.tip_axial(integ.q)))
    return np.array(out)


@pytest.fixture(scope="module")
def ramp_case():
    # Constant-acceleration spin-up with flow: Omega_dot jumps at t = 0 and t = t_spinup = 0.4 s,
    # so this also checks the restarts at the hub breakpoints (without them the order drops to one).
    p = PlantParameters(spinup_profile="ramp", t_spinup=0.4, omega=2.0, U=1.0)
    # the seed basis: its stiffest mode (n = 2) is slow enough for 0.5-2 ms steps to be in the asymptotic
    # range; the patch basis's layers' static shape has an axial/lateral mode near 4000 rad/s (omega h ~ 4)
    model = PipeModel(p, 2, "seed")
    ref = sample(ScipyReference(model, rtol=1e-11, atol=1e-16), 0.8, 0.01, 0.01)
    return model, ref


def test_newmark_is_second_order_against_adaptive_reference(ramp_case):
    model, ref = ramp_case
    # RMS over the trajectory of the tip deflections (lateral, axial), sampled every 10 ms
    errors = np.array([np.sqrt(np.mean((sample(NewmarkIntegrator(model), 0.8, 0.01, h) - ref) ** 2, axis=0))
                       for h in (2e-3, 1e-3, 5e-4)])
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all(errors[-1] < 1e-4 * np.max(np.abs(ref), axis=0))
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


def test_jacobi_integral_conserved_to_the_order_of_the_method():
    # U = 0, constant Omega, no damping, no control: T2 - T0 + V is a first integral.
    p = PlantParameters(U=0.0, spinup_profile="constant", omega=2.0)
    model = PipeModel(p, 3)
    q_eq = static_response(model, 2.0)
    q0 = static_response(model, 2.0, 0.0, v_a=[150.0, -150.0])  # released from a voltage-held shape
    e_osc = model.jacobi_integral(q0, np.zeros(6), 2.0) - model.jacobi_integral(q_eq, np.zeros(6), 2.0)
    drifts = []
    for h in (2e-3, 1e-3):
        integ = NewmarkIntegrator(model, q0=q0)
        h0 = model.jacobi_integral(integ.q, integ.qd, 2.0)
        worst = 0.0
        for _ in range(int(round(0.6 / h))):
            integ.step(h)
            worst = max(worst, abs(model.jacobi_integral(integ.q, integ.qd, 2.0) - h0))
        drifts.append(worst / e_osc)
    assert drifts[0] < 2e-5 and drifts[1] < drifts[0] / 2.5, drifts


def test_voltage_jump_keeps_second_order():
    # A step of actuator voltage at t = 0: the integrator restarts with the consistent acceleration.
    p = PlantParameters(U=0.0, omega=0.0, spinup_profile="constant")
    model = PipeModel(p, 2, "seed")  # asymptotic range at 1-2 ms, as in ramp_case
    v = np.array([100.0, -100.0])

    def run(cls, h, **kw):
        integ = cls(model, **kw)
        out = []
        for k in range(10):
            integ.advance((k + 1) * 0.03, h, v)
            out.append(model.tip_lateral(integ.q))
        return np.array(out)

    ref = run(ScipyReference, 0.03, rtol=1e-11, atol=1e-15)
    e = [np.max(np.abs(run(NewmarkIntegrator, h) - ref)) for h in (2e-3, 1e-3)]
    assert 1.8 < np.log2(e[0] / e[1]) < 2.2, e


def test_state_restore_is_bit_identical_and_deep():
    model = PipeModel(PlantParameters(), 3)
    integ = NewmarkIntegrator(model)
    integ.advance(0.5, 1e-3)
    saved = integ.get_state()
    integ.advance(0.6, 1e-3, [50.0, 20.0])
    first = integ.q.copy()
    integ.q[:] = 99.0  # mutating the live state must not touch the saved copy
    integ.set_state(saved)
    integ.advance(0.6, 1e-3, [50.0, 20.0])
    assert np.array_equal(first, integ.q)
    assert saved["t"] == pytest.approx(0.5) and not np.any(saved["q"] == 99.0)


def test_advance_subdivides_and_lands_on_time():
    model = PipeModel(PlantParameters(), 2)
    a, b = NewmarkIntegrator(model), NewmarkIntegrator(model)
    a.advance(0.01, 1e-3)
    for _ in range(10):
        b.step(1e-3)
    assert a.t == pytest.approx(0.01, abs=1e-15)
    np.testing.assert_allclose(a.q, b.q, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("h", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_step_is_rejected(h):
    integ = NewmarkIntegrator(PipeModel(PlantParameters(), 2))
    with pytest.raises(InputError, match="step size"):
        integ.step(h)


@pytest.mark.parametrize("v, text", [([float("nan"), 0.0], "v_a\\[1\\]"), ([0.0, float("inf")], "v_a\\[2\\]"),
                                     ([0.0, 250.0], "v_max"), ([1.0], "2")])
def test_bad_voltage_is_rejected(v, text):
    integ = NewmarkIntegrator(PipeModel(PlantParameters(), 2))
    with pytest.raises(InputError, match=text):
        integ.step(1e-3, v)


def test_flutter_divergence_is_reported():
    # Far above the flutter speed (u ~ 20 >> u_cr ~ 7) an initial disturbance grows until the
    # deflection exceeds the pipe length: the integrator stops with DivergenceError.
    p = PlantParameters(omega=0.0, spinup_profile="constant", U=50.0, piezo_length=0.0, m_tip=0.0)
    model = PipeModel(p, 3)
    q0 = np.zeros(6)
    q0[3] = 1e-3
    integ = NewmarkIntegrator(model, q0=q0)
    with pytest.raises(DivergenceError, match="deflection larger than the pipe|non-finite|converge"):
        integ.advance(30.0, 1e-3)
