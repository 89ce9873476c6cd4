"""System-level co-simulation through the plant's driven ports (issue 13 section 2), with the harness's engine.

1. Two-way coupled spin-up: the plant FMU with ``spinup_profile = input`` and a small drive FMU written here
   (pythonfmu, built in the test): a speed-controlled motor with a torque limit, J dOmega/dt = tau_m - hub_torque,
   that reads the plant's ``hub_torque`` and feeds ``Omega_in``, ``Omega_dot_in``. Checked against physics:
   - total angular momentum: J Omega + H_pipe = int tau_m dt (no flow, so no outflow), to the coupling error of
     the explicit exchange (the torque the drive sees lags by one step: at most h/2 max|hub_torque| in total);
   - while the motor is at its limit the hub accelerates at tau_max / (J + I_pipe) (I_pipe in closed form from
     the parameters), the flexible pipe's lag averaging out over several of its periods;
   - the speed control settles on Omega_ref;
   - with flow, the steady drive torque is the flow's Coriolis torque M U Omega ((r + L)^2 - r^2).
2. Inputs from a scenario's time tables (``inputs``): a hub speed table with its slope as the acceleration, a flow
   table with its slope as U_dot, a tip-force table; the recorded plant equals the pure code driven by
   PipeModel.set_inputs with the same values.
"""
from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest
from fmu_support import built_fmus

from fmu_plant import NewmarkIntegrator, PipeModel, PlantParameters
from harness.cosim.fmi import FMUInstance
from harness.cosim.master import MasterAlgorithm
from harness.cosim.recorder import Recorder
from harness.cosim.system import Connection, System
from harness.cosim.tables import TimeTable, parse_table
from harness.errors import HarnessError, ScenarioError
from harness.studies.run import run_scenario
from harness.studies.scenarios import parse

DRIVE_SOURCE = textwrap.dedent('''
    from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


    class SpeedDrive(Fmi2Slave):
        """Speed-controlled motor with a torque limit turning a hub: J dOmega/dt = tau_m - hub_torque,
        tau_m = clip(Kp (Omega_ref - Omega), -tau_max, tau_max). Omega_dot depends directly on hub_torque;
        over a step the acceleration of its start is held, so Omega ramps exactly as the plant assumes."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.J = 1.0
            self.tau_max = 1.0
            self.Kp = 10.0
            self.Omega_ref = 2.0
            self.hub_torque = 0.0
            self.Omega = 0.0
            self.impulse = 0.0
            for name in ("J", "tau_max", "Kp", "Omega_ref"):
                self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                            variability=Fmi2Variability.fixed))
            self.register_variable(Real("hub_torque", causality=Fmi2Causality.input))
            self.register_variable(Real("Omega", causality=Fmi2Causality.output))
            self.register_variable(Real("Omega_dot", causality=Fmi2Causality.output, getter=self._acceleration))
            self.register_variable(Real("torque", causality=Fmi2Causality.output, getter=self._motor))
            self.register_variable(Real("impulse", causality=Fmi2Causality.output))

        def _motor(self):
            return max(-self.tau_max, min(self.tau_max, self.Kp * (self.Omega_ref - self.Omega)))

        def _acceleration(self):
            return (self._motor() - self.hub_torque) / self.J

        def do_step(self, current_time, step_size):
            a = self._acceleration()
            self.impulse += self._motor() * step_size
            self.Omega += a * step_size
            return True
''')


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    return built_fmus(tmp_path_factory)


@pytest.fixture(scope="module")
def drive_fmu(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder

    d = tmp_path_factory.mktemp("drive")
    script = d / "SpeedDrive.py"
    script.write_text(DRIVE_SOURCE)
    return FmuBuilder.build_FMU(script, dest=d)


def rigid_inertia(p: PlantParameters) -> float:
    r, L = p.r_hub, p.L
    mu = p.rho * math.pi * (p.r_out**2 - p.r_in**2) + p.rho_fluid * math.pi * p.r_in**2
    a, b = r + p.piezo_x0, r + p.piezo_x0 + p.piezo_length
    return (mu * ((r + L) ** 3 - r**3) / 3 + 2 * p.piezo_rho * p.piezo_width * p.piezo_thickness * (b**3 - a**3) / 3
            + p.m_tip * (r + L) ** 2)


Q = [f"q1[{k}]" for k in (1, 2, 3)] + [f"q2[{k}]" for k in (1, 2, 3)]
QD = [f"q1_dot[{k}]" for k in (1, 2, 3)] + [f"q2_dot[{k}]" for k in (1, 2, 3)]


def test_two_way_coupled_spinup_with_a_torque_limited_drive(fmus, drive_fmu):
    J, tau_max, Omega_ref, h, stop = 1.0, 1.0, 2.0, 5e-3, 6.0
    plant = FMUInstance(fmus["RotatingPipe"], "plant")
    drive = FMUInstance(drive_fmu, "drive")
    try:
        conns = [Connection("plant", "hub_torque", "drive", "hub_torque"),
                 Connection("drive", "Omega", "plant", "Omega_in"),
                 Connection("drive", "Omega_dot", "plant", "Omega_dot_in")]
        left = [n for n in plant.names("input") if n not in ("Omega_in", "Omega_dot_in")]
        system = System([plant, drive], conns, unconnected={"plant": left})
        system.check()
        master = MasterAlgorithm(system, h, "jacobi")
        assert master.order == ["plant", "drive"]  # the drive's Omega_dot depends on hub_torque
        rec = Recorder([(plant, ["Omega", "Omega_dot_in", "hub_torque"] + Q + QD),
                        (drive, ["Omega_dot", "torque", "impulse"])])
        master.initialize({"plant": {"spinup_profile": "input", "U": 0.0},
                           "drive": {"J": J, "tau_max": tau_max, "Omega_ref": Omega_ref}}, stop)
        master.run(stop, rec, h)
        s = rec.series()
    finally:
        plant.close()
        drive.close()
    t = s["time"]
    assert np.array_equal(s["Omega_dot_in"], s["Omega_dot"])  # the plant ramps with what the drive applies
    # total angular momentum of drive + pipe against the motor's impulse (H = dT/dOmega from the plant's state)
    p = PlantParameters(U=0.0)
    m = PipeModel(p, 3)
    H = np.array([m.angular_momentum(np.array([s[n][i] for n in Q]), np.array([s[n][i] for n in QD]), s["Omega"][i])
                  for i in range(len(t))])
    lag = h / 2 * np.max(np.abs(s["hub_torque"]))  # the explicit exchange's bound
    assert np.max(np.abs(J * s["Omega"] + H - s["impulse"])) <= 1.01 * lag, (np.max(np.abs(J * s["Omega"] + H
                                                                                           - s["impulse"])), lag)
    assert lag < 2e-3 * s["impulse"][-1]
    # torque-limited phase: the acceleration is tau_max / (J + I_pipe)
    limited = s["torque"] >= tau_max - 1e-12
    t_lim = t[limited].max()
    assert t_lim > 4.0  # several periods of the pipe's first mode (0.93 Hz)
    sel = (t > 0.2) & (t < t_lim - 0.05)
    slope = np.polyfit(t[sel], s["Omega"][sel], 1)[0]
    expected = tau_max / (J + rigid_inertia(p))
    assert abs(slope - expected) < 0.01 * expected, (slope, expected)
    # speed control settles on the reference
    assert abs(s["Omega"][-1] - Omega_ref) < 0.01 * Omega_ref


def test_coupled_drive_carries_the_coriolis_torque_of_the_flow(fmus, drive_fmu):
    """With flow the fluid leaves the tip with more angular momentum than it brings in: at constant speed the
    drive must supply M U Omega ((r + L)^2 - r^2) (rigid estimate; the tip deflection changes it by ~0.4 %), and its
    proportional speed control settles where Kp (Omega_ref - Omega) equals that torque."""
    Kp, Omega_ref, U, h, stop = 20.0, 1.0, 1.0, 5e-3, 8.0
    plant = FMUInstance(fmus["RotatingPipe"], "plant")
    drive = FMUInstance(drive_fmu, "drive")
    try:
        conns = [Connection("plant", "hub_torque", "drive", "hub_torque"),
                 Connection("drive", "Omega", "plant", "Omega_in"),
                 Connection("drive", "Omega_dot", "plant", "Omega_dot_in")]
        left = [n for n in plant.names("input") if n not in ("Omega_in", "Omega_dot_in")]
        system = System([plant, drive], conns, unconnected={"plant": left})
        master = MasterAlgorithm(system, h, "jacobi")
        rec = Recorder([(plant, ["Omega", "hub_torque"]), (drive, ["torque"])])
        master.initialize({"plant": {"spinup_profile": "input", "U": U},
                           "drive": {"J": 1.0, "tau_max": 2.0, "Omega_ref": Omega_ref, "Kp": Kp}}, stop)
        master.run(stop, rec, h)
        s = rec.series()
    finally:
        plant.close()
        drive.close()
    late = s["time"] >= 6.0
    p = PlantParameters(U=U)
    Om = s["Omega"][late].mean()
    coriolis = p.fluid_mass_per_length * U * Om * ((p.r_hub + p.L) ** 2 - p.r_hub**2)
    torque = s["torque"][late].mean()
    assert abs(torque - coriolis) < 0.01 * coriolis, (torque, coriolis)
    assert abs(s["hub_torque"][late].mean() - torque) < 1e-3 * torque  # steady: the drive does not accelerate
    assert abs(Kp * (Omega_ref - Om) - torque) < 1e-3 * torque


# ------------------------------------------------------------------------------------------------------------
def test_time_table_values_and_slopes():
    tab = TimeTable((0.0, 1.0, 3.0), (0.0, 2.0, 1.0), "rate")
    assert [tab.value(t) for t in (-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 9.0)] == [0.0, 0.0, 1.0, 2.0, 1.5, 1.0, 1.0]
    assert [tab.slope(t) for t in (-1.0, 0.0, 0.5, 1.0, 2.0, 3.0)] == [0.0, 2.0, 2.0, -0.5, -0.5, 0.0]
    assert parse_table(4.5, "x").value(7.0) == 4.5


@pytest.mark.parametrize("spec", [math.nan, "fast", {"t": [0, 1], "value": [1]}, {"t": [1, 0], "value": [0, 1]},
                                  {"t": [0, 1], "value": [0, math.inf]}, {"t": [0], "value": [1], "slope": "x"},
                                  {"t": [0, 1], "value": [0, 1], "rate": ""}])
def test_bad_time_tables_are_rejected(spec):
    with pytest.raises(HarnessError, match=r"inputs\['F_tip'\] = .* is not accepted; accepted: a finite number, or"):
        parse({"scenarios": [{"name": "x", "controller": "PassiveController", "inputs": {"F_tip": spec}}]})
    with pytest.raises(ScenarioError):
        parse({"scenarios": [{"name": "x", "controller": "PassiveController", "inputs": {"F_tip": spec}}]})


def test_scenario_drives_the_plant_from_time_tables(fmus, tmp_path):
    doc = {"scenarios": [{
        "name": "table-spinup", "controller": "PassiveController", "step": 0.005, "stop_time": 0.6,
        "output_interval": 0.005,
        "plant_parameters": {"spinup_profile": "input", "flow_profile": "input"},
        "inputs": {"Omega_in": {"t": [0.0, 0.3, 0.6], "value": [0.0, 1.5, 1.5], "rate": "Omega_dot_in"},
                   "plant.U_in": {"t": [0.0, 0.2, 0.4], "value": [0.5, 1.0, 0.8], "rate": "U_dot_in"},
                   "F_tip": {"t": [0.1, 0.1001], "value": [0.0, 3.0]}}}]}
    scenario = parse(doc)["table-spinup"]
    result = run_scenario(scenario, fmus["RotatingPipe"], fmus["PassiveController"], None, progress=False)
    assert result.error is None, result.error
    s = result.series
    # the pure code driven by the same values at the same communication points
    model = PipeModel(PlantParameters(spinup_profile="input", flow_profile="input"), 3)
    om, u, f = (scenario.inputs[("plant", n)] for n in ("Omega_in", "U_in", "F_tip"))
    model.set_inputs(0.0, om.value(0.0), om.slope(0.0), u.value(0.0), u.slope(0.0), f.value(0.0))
    integ = NewmarkIntegrator(model)
    for k, t in enumerate(s["time"][:-1]):
        assert s["Omega_in"][k] == om.value(t) and s["Omega_dot_in"][k] == om.slope(t)
        assert s["U_in"][k] == u.value(t) and s["U_dot_in"][k] == u.slope(t) and s["F_tip"][k] == f.value(t)
        model.set_inputs(t, om.value(t), om.slope(t), u.value(t), u.slope(t), f.value(t))
        for _ in range(5):  # as the FMU: ceil(h / max_internal_step) equal sub-steps
            integ.step(0.005 / 5)
        assert np.array_equal([s[n][k + 1] for n in Q], integ.q), k
    # the table's speed is followed exactly (the ramp over each step is the table's segment)
    assert np.allclose(s["Omega"], [om.value(t) for t in s["time"]], rtol=0, atol=1e-12)
    assert abs(s["tip_lateral"][-1]) > 1e-3


def test_table_and_connection_on_the_same_input_is_rejected(fmus):
    doc = {"scenarios": [{"name": "clash", "controller": "PassiveController", "stop_time": 0.01,
                          "inputs": {"v_a[1]": 10.0}}]}
    result = run_scenario(parse(doc)["clash"], fmus["RotatingPipe"], fmus["PassiveController"], None, progress=False)
    assert isinstance(result.error, ScenarioError)
    assert "plant.v_a[1] is fed both by controller.v_a[1] and by a time table" in str(result.error)
