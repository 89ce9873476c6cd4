"""Monolithic reference runner: the pure plant and a pure control law wired directly, no FMI.

It is the reference for the co-simulation's coupling error and for the FMI overhead (DESIGN.md
section 2), and the only harness code that imports the physics and the laws. Its coupling is the
co-simulation's with a fixed communication step h (zero-order hold, Jacobi order):

    at t_k = k h:  v_k = law.output(q_k, qd_k)              (plant state at the communication point)
    plant:         t_k -> t_k + h in equal Newmark sub-steps <= max_internal_step, v_a = v_k held
    law:           law.advance(t_k + h, q_k, qd_k)          (its inputs held over the step too)

Laws with ``needs_hub`` also get the hub's Omega(t_k), Omega_dot(t_k) (the plant's outputs of the same
names in the co-simulation) as the last two arguments of ``output`` and ``advance``; laws with
``needs_sensors`` get the sensor voltages v_s(q_k) instead of q_k, qd_k (and the hub motion).

The recorded ``v_a`` at t_k is the voltage held over [t_k, t_k + h).
"""
from __future__ import annotations

import math
import time as _time

import numpy as np

from fmu_plant.integrators import NewmarkIntegrator
from fmu_plant.model import PipeModel
from fmu_plant.parameters import PlantParameters
from harness.cosim.timing import whole_steps

__all__ = ["run_monolithic", "MonolithicError"]


class MonolithicError(ValueError):
    """A bad argument of the monolithic runner (names it and the accepted range)."""


def _count(name, value, step):
    """value / step as an integer, rejecting values that are not (close to) a whole multiple."""
    return whole_steps(name, value, step, MonolithicError)


def run_monolithic(plant_params: PlantParameters | None, law, n_modes: int = 3, stop_time: float = 20.0,
                   step: float = 1e-3, max_internal_step: float = 1e-3, output_interval: float | None = None,
                   q0=None, qd0=None, model: PipeModel | None = None, basis: str = "auto",
                   **integrator_options) -> dict:
    """Run plant + law from t = 0 to ``stop_time`` with communication step ``step``; return time series.

    ``law`` is a ``fmu_controller.laws.ControlLaw``; it is reset to t = 0 first. ``model`` may pass a
    prebuilt ``PipeModel`` (then ``plant_params``, ``n_modes`` and ``basis`` are ignored; ``basis``: the
    trial functions, default ``auto``, the converged patch basis, as in the FMUs). Recording every
    ``output_interval`` (default: every step; a whole multiple of ``step``), t = 0 included.

    Returns a dict of numpy arrays: ``time``, ``tip_lateral``, ``tip_axial``, ``q`` (K, 2n), ``qd``,
    ``v_a`` (K, N), ``v_s`` (K, N), ``Omega``, ``Omega_dot``, ``theta``; plus ``wall_time`` (s, float).
    """
    if model is None:
        model = PipeModel(plant_params if plant_params is not None else PlantParameters(), n_modes, basis)
    if not (isinstance(step, (int, float, np.floating)) and math.isfinite(step) and step > 0):
        raise MonolithicError(f"step = {step!r} is not accepted; accepted: a finite number > 0 s")
    if not (isinstance(max_internal_step, (int, float, np.floating)) and math.isfinite(max_internal_step)
            and max_internal_step > 0):
        raise MonolithicError(f"max_internal_step = {max_internal_step!r} is not accepted; "
                              "accepted: a finite number > 0 s")
    if law.n_channels != model.n_channels:
        raise MonolithicError(f"law has {law.n_channels} voltage channels, the plant {model.n_channels}")
    n_steps = _count("stop_time", stop_time, step)
    every = 1 if output_interval is None else _count("output_interval", output_interval, step)
    n_out = n_steps // every + 1

    wall0 = _time.perf_counter()
    plant = NewmarkIntegrator(model, 0.0, q0, qd0, **integrator_options)
    law.reset(0.0)
    n_sub = max(1, int(math.ceil(step / max_internal_step - 1e-9)))
    h_sub = step / n_sub  # one constant sub-step: the Newmark tangent is reused across steps

    m, nc = model.ndof, model.n_channels
    rec_t = np.empty(n_out)
    rec_q = np.empty((n_out, m))
    rec_qd = np.empty((n_out, m))
    rec_v = np.empty((n_out, nc))
    rec_hub = np.empty((n_out, 3))
    j = 0
    output, advance, pstep = law.output, law.advance, plant.step
    needs_hub = getattr(law, "needs_hub", False)  # laws that read Omega, Omega_dot (plant outputs too)
    needs_sensors = getattr(law, "needs_sensors", False)  # laws that read v_s, Omega, Omega_dot only
    for k in range(n_steps + 1):
        t = k * step
        q, qd = plant.q, plant.qd
        hub = model.hub(t)[:3]  # (theta, Omega, Omega_dot); spinup_profile input: set_inputs
        if needs_sensors:
            v_s = model.sensor_voltages(q)
            v = output(v_s, hub[1], hub[2])
        else:
            v = output(q, qd, hub[1], hub[2]) if needs_hub else output(q, qd)
        if k % every == 0:
            rec_t[j] = t
            rec_q[j] = q
            rec_qd[j] = qd
            rec_v[j] = v
            rec_hub[j] = hub
            j += 1
        if k == n_steps:
            break
        for _ in range(n_sub):
            pstep(h_sub, v)
        if needs_sensors:
            advance(t + step, v_s, hub[1], hub[2])
        elif needs_hub:
            advance(t + step, q, qd, hub[1], hub[2])
        else:
            advance(t + step, q, qd)
    wall = _time.perf_counter() - wall0

    n = model.n
    q2 = rec_q[:, n:]
    tip_lateral = q2 @ model.P_tip
    tip_axial = rec_q[:, :n] @ model.P_tip - 0.5 * np.einsum("ki,ij,kj->k", q2, model.G_tip, q2)
    v_s = (rec_q @ model.K_pea / model.capacitance) if model.capacitance else np.zeros((n_out, nc))
    return {
        "time": rec_t, "tip_lateral": tip_lateral, "tip_axial": tip_axial, "q": rec_q, "qd": rec_qd,
        "v_a": rec_v, "v_s": v_s, "theta": rec_hub[:, 0].copy(), "Omega": rec_hub[:, 1].copy(),
        "Omega_dot": rec_hub[:, 2].copy(), "wall_time": wall,
    }
