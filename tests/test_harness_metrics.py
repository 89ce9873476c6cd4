"""Metrics on synthetic signals, the scenarios file parser, and the system check (no FMUs run here)."""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from harness.cosim.system import Connection, System
from harness.errors import ConnectionMismatchError, HarnessError, ScenarioError
from harness.studies import metrics
from harness.studies.scenarios import parse


def synthetic(static=0.01, osc=1e-3, decay=0.5, f=0.9, stop=20.0, dt=0.01):
    t = np.arange(0.0, stop + dt / 2, dt)
    ramp = np.where(t < 8, t / 8 - np.sin(2 * np.pi * t / 8) / (2 * np.pi), 1.0)  # the smooth spin-up profile
    vib = osc * np.exp(-decay * t) * np.sin(2 * np.pi * f * t)
    return t, static * ramp, vib


def test_quasi_static_part_separates_the_spinup_lag_from_the_vibration():
    t, quasi, vib = synthetic()
    x = quasi + vib
    est = metrics.quasi_static(t, x, 0.4)
    inner = (t > 1) & (t < 19)
    assert np.abs(est - quasi)[inner].max() < 0.05 * np.abs(vib).max()
    osc = metrics.rms(x - est)
    assert osc == pytest.approx(metrics.rms(vib), rel=0.1)


def test_metrics_definitions_and_reductions():
    t, quasi, vib = synthetic()
    passive = {"time": t, "tip_lateral": quasi + vib, "tip_axial": -0.01 * quasi, "v_a[1]": 0 * t, "v_a[2]": 0 * t}
    ctrl = {"time": t, "tip_lateral": 0.1 * (quasi + vib), "tip_axial": -0.001 * quasi,
            "v_a[1]": 100 * np.ones_like(t), "v_a[2]": -50 * np.ones_like(t)}
    m = metrics.compute(ctrl, 200.0, 8.0, twin=passive)
    assert tuple(m) == metrics.KEYS
    after = t >= 8
    assert m["lateral_deflection_rms"] == pytest.approx(0.1 * metrics.rms(passive["tip_lateral"][after]))
    assert m["lateral_deflection_reduction_db"] == pytest.approx(20.0)
    assert m["lateral_peak_reduction_db"] == pytest.approx(20.0)
    assert m["axial_deflection_reduction_db"] == pytest.approx(20.0)
    assert m["peak_voltage"] == 100.0 and m["rms_voltage"] == pytest.approx(math.sqrt((100**2 + 50**2) / 2))
    assert m["v_max"] == 200.0
    alone = metrics.compute(passive, 200.0, 8.0)
    assert set(alone) == set(metrics.KEYS) - set(metrics.TWIN_KEYS)
    assert alone["peak_voltage"] == 0.0


def test_settling_time():
    t = np.linspace(0, 10, 1001)
    x = np.where(t < 3, 1.0, 0.0) + np.where((t > 6) & (t < 6.5), 0.2, 0.0)
    assert metrics.settling_time(t, x, 0.05) == pytest.approx(6.5, abs=0.011)
    assert metrics.settling_time(t, np.zeros_like(t), 0.05) == 0.0


# -- scenarios file ------------------------------------------------------------------------------------------
def test_scenario_parser_rejects_bad_entries():
    ok = {"name": "a", "controller": "PassiveController"}
    assert parse({"scenarios": [ok]})["a"].step == 1e-3
    for bad, fragment in [({"name": "a"}, "'controller' is missing"),
                          ({**ok, "step": -1}, "step = -1"),
                          ({**ok, "master": "x"}, "master = 'x'"),
                          ({**ok, "twin": "b"}, "twin 'b'"),
                          ({**ok, "parameters": [1]}, "'parameters' must be an object")]:
        with pytest.raises(ScenarioError, match=fragment.replace("(", r"\(")):
            parse({"scenarios": [bad]})
    with pytest.raises(ScenarioError, match="used twice"):
        parse({"scenarios": [ok, ok]})
    with pytest.raises(ScenarioError, match="list 'scenarios'"):
        parse({"cases": []})


# -- the system check on stand-in instances --------------------------------------------------------------------
def var(name, type_, causality):
    return SimpleNamespace(name=name, type=type_, causality=causality, variability="continuous", feedthrough=())


class Fake:
    def __init__(self, name, variables):
        self.name, self.model_name, self.path = name, f"Model_{name}", Path(f"{name}.fmu")
        self.variables = {v.name: v for v in variables}

    def names(self, causality):
        return [n for n, v in self.variables.items() if v.causality == causality]


def test_check_lists_unmatched_ports_of_each_fmu():
    plant = Fake("plant", [var("u", "Real", "input"), var("y", "Real", "output"), var("z", "Real", "output")])
    ctrl = Fake("controller", [var("y", "Real", "input"), var("w", "Real", "input"), var("v", "Real", "output")])
    with pytest.raises(ConnectionMismatchError) as info:
        System([plant, ctrl]).check()
    text = str(info.value)
    assert "FMU 'plant' (Model_plant, plant.fmu)" in text
    plant_part, ctrl_part = text.split("FMU 'controller'")
    assert "inputs with no output of the same name: u" in plant_part and "feed no input: z" in plant_part
    assert "inputs with no output of the same name: w" in ctrl_part and "feed no input: v" in ctrl_part
    System([plant, ctrl], unconnected={"plant": ["u"], "controller": ["w"]}).check()  # deliberately left open


def test_check_rejects_type_mismatch_and_two_sources():
    a = Fake("a", [var("x", "Real", "output")])
    b = Fake("b", [var("x", "Integer", "input")])
    with pytest.raises(ConnectionMismatchError, match=r"a.x \(Real\) -> b.x \(Integer\): types differ"):
        System([a, b]).check()
    c = Fake("c", [var("x", "Real", "output")])
    d = Fake("d", [var("x", "Real", "input")])
    with pytest.raises(ConnectionMismatchError, match="input d.x has 2 sources"):
        System([c, d, Fake("e", [var("x", "Real", "output")])]).check()
    with pytest.raises(ConnectionMismatchError, match="is not an input"):
        System([c, d], [Connection("c", "x", "d", "nope")]).check()
    with pytest.raises(HarnessError, match="same name"):
        System([c, Fake("c", [])])


def test_the_harness_talks_to_fmus_only():
    """Master, system, recorder, scenarios, metrics, plots, report and run import neither the physics nor the laws."""
    import subprocess
    import sys

    code = ("import sys, harness.cosim.fmi, harness.cosim.system, harness.cosim.master, harness.cosim.recorder, harness.studies.scenarios, "
            "harness.studies.metrics, harness.studies.plots, harness.studies.report, harness.studies.run; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('fmu_plant', 'fmu_controller')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# -- stability of a run (pipe-cosim sweep columns) ------------------------------------------------------------
@pytest.mark.parametrize("sigma", [-0.3, 0.0, 0.02, 0.2])
def test_oscillation_growth_rate_is_the_exponent_of_the_oscillation(sigma):
    """x = quasi-static ramp + exp(sigma t) sin(2 pi 3 t): the rate over the window after the spin-up is sigma
    (the thirds' RMS ratio of an exponential envelope is exp(sigma * distance of their centres))."""
    t = np.arange(0.0, 20.0 + 1e-9, 0.01)
    x = 1e-2 * np.minimum(t / 8.0, 1.0) + 1e-3 * np.exp(sigma * (t - 8.0)) * np.sin(2 * np.pi * 3.0 * t)
    g = metrics.oscillation_growth_rate(t, x, 8.0, 0.4)
    assert abs(g - sigma) < 2e-3, (g, sigma)
    s = metrics.stability({"time": t, "tip_lateral": x}, 8.0)
    assert s["stable"] is (sigma <= metrics.STABLE_GROWTH)


def test_growth_rate_is_undefined_without_a_window_or_an_oscillation():
    t = np.arange(0.0, 9.0 + 1e-9, 0.01)  # 1 s after the spin-up: too short
    x = 1e-3 * np.sin(2 * np.pi * 3.0 * t)
    assert math.isnan(metrics.oscillation_growth_rate(t, x, 8.0, 0.4))
    t = np.arange(0.0, 20.0 + 1e-9, 0.01)
    steady = np.full_like(t, -1e-2)  # a held deflection: no oscillation to grow or decay
    assert metrics.stability({"time": t, "tip_lateral": steady}, 8.0)["stable"] is None
    assert math.isnan(metrics.oscillation_growth_rate(t, steady, 8.0, 0.4))


# -- decay time of the oscillation after a disturbance (issue 12 section 3) ------------------------------------
@pytest.mark.parametrize("tau, f_hz", [(0.4, 8.0), (2.5, 0.9), (3.0, 5.5)])
def test_decay_time_of_a_damped_oscillation_is_its_time_constant(tau, f_hz):
    """x = held quasi-static deflection + a step of it at t_d + A exp(-(t - t_d) / tau) sin(2 pi f (t - t_d)):
    the 1/e decay time after t_d is tau (crests on the envelope times a constant factor, log-linear between).
    Through the 0.4 Hz quasi-static low-pass, a 0.9 Hz ring (the seed-appendix first mode) loses part of its
    start to the quasi-static part: 5.5 % shorter; at 5.5 and 8 Hz the result is within 2 % (the earlier
    vibration, 2 % of the ring, adds to the crests)."""
    t = np.arange(0.0, 20.0 + 1e-9, 1e-3)
    td = 12.0
    after = t >= td
    ring = np.where(after, 1e-3 * np.exp(-(t - td) / tau) * np.sin(2 * np.pi * f_hz * (t - td)), 0.0)
    assert metrics.decay_time(t, ring, td) == pytest.approx(tau, rel=2e-3)
    # with a quasi-static deflection (and a small earlier vibration) through the metric's own low-pass
    x = -1e-2 * np.minimum(t / 8.0, 1.0) + 2e-5 * np.sin(2 * np.pi * f_hz * t) * (t < td) + ring
    got = metrics.lateral_decay_time({"time": t, "tip_lateral": x}, td, 0.4)
    assert got == pytest.approx(tau, rel=0.06 if f_hz < 1 else 0.03), (got, tau)
    m = metrics.compute({"time": t, "tip_lateral": x, "tip_axial": 0 * t, "v_a[1]": 0 * t}, 200.0, 8.0,
                        disturbance_time=td)
    assert m["lateral_decay_time"] == got and "lateral_decay_time" not in metrics.compute(
        {"time": t, "tip_lateral": x, "tip_axial": 0 * t, "v_a[1]": 0 * t}, 200.0, 8.0)


def test_decay_time_is_inf_when_the_oscillation_does_not_decay_and_nan_without_one():
    t = np.arange(0.0, 20.0 + 1e-9, 1e-3)
    steady = 1e-3 * np.sin(2 * np.pi * 2.0 * t)
    assert metrics.decay_time(t, steady, 12.0) == math.inf
    assert math.isnan(metrics.decay_time(t, np.zeros_like(t), 12.0))


def test_disturbance_time_of_a_scenario_is_checked():
    doc = {"scenarios": [{"name": "a", "controller": "PassiveController", "disturbance_time": 12.0}]}
    assert parse(doc)["a"].disturbance_time == 12.0
    assert parse({"scenarios": [{"name": "a", "controller": "PassiveController"}]})["a"].disturbance_time is None
    for bad in (-1.0, 20.0, "12", True):
        doc["scenarios"][0]["disturbance_time"] = bad
        with pytest.raises(ScenarioError, match="disturbance_time"):
            parse(doc)
