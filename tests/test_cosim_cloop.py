"""The master's Jacobi loop in C (harness/cosim/cloop.py, cosim_loop.c) against the Python loop it stands in for:
the same native FMUs, the same calls, so the same time series bit for bit and the same error at the same time."""
from __future__ import annotations

import numpy as np
import pytest

from harness.cosim import cloop
from harness.cosim.master import MasterAlgorithm
from harness.studies.run import run_scenario
from harness.studies.scenarios import load

SCENARIOS = load()


def _run(monkeypatch, scenario, plant, controller, settings=(), c_loop=True):
    calls = []
    real = cloop.run

    def counted(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(cloop, "run", counted)
    monkeypatch.setattr(MasterAlgorithm, "c_loop", c_loop)
    result = run_scenario(scenario, plant, controller, None, settings, progress=False)
    return result, bool(calls)


@pytest.mark.parametrize("master", ["jacobi", "jacobi-delayed"])
def test_the_c_loop_gives_the_python_loops_series_bit_for_bit(native, monkeypatch, master):
    assert cloop.library() is not None, cloop.unavailable()
    case = SCENARIOS["appendix-w1-u0.5-ar"].with_(stop_time=2.0, master=master)
    c, used = _run(monkeypatch, case, native["RotatingPipe"], native["AdaptiveRobustController"])
    assert used and c.error is None
    py, used = _run(monkeypatch, case, native["RotatingPipe"], native["AdaptiveRobustController"], c_loop=False)
    assert not used and py.error is None
    assert list(c.series) == list(py.series) and len(c.series["time"]) == 201
    for name in py.series:
        assert np.array_equal(c.series[name], py.series[name]), name
    assert np.max(np.abs(c.series["v_a[1]"])) > 0  # the controller acted


def test_the_c_loop_stops_with_the_python_loops_error(native, monkeypatch):
    # U = 40 m/s drives the plant past its deflection limit (as in tests/test_sweep.py)
    case = SCENARIOS["full-w2-u1-passive"].with_(stop_time=3.0, step=0.01, output_interval=0.01)
    settings = [("U", "40"), ("t_spinup", "1")]
    c, used = _run(monkeypatch, case, native["RotatingPipe"], native["PassiveController"], settings)
    assert used and c.error is not None
    py, _ = _run(monkeypatch, case, native["RotatingPipe"], native["PassiveController"], settings, c_loop=False)
    assert str(c.error) == str(py.error) and "fmi2DoStep returned fmi2Error at t = " in str(c.error)
    assert c.error.time == py.error.time and c.error.messages == py.error.messages
    assert len(c.series["time"]) == len(py.series["time"]) > 1
    for name in py.series:
        assert np.array_equal(c.series[name], py.series[name]), name
