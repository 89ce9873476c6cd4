"""Figure reuse (harness/studies/plots.write_figures(reuse=True)): a process redraws its figures of the last case
for the next one; every PNG must have the same pixels as a figure made afresh for that case, whatever the cases
before it drew (other limits and tick labels, a twin or none, fewer coordinates, no voltage limit, a gap)."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from harness.studies import plots


def _series(n_q: int, scale: float, n: int = 2001, gap: bool = False, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 20.0, n)
    out = {"time": t,
           "tip_lateral": scale * 1e-4 * (1 - np.exp(-t / 3)) + 1e-6 * rng.standard_normal(n),
           "tip_axial": -scale * 3e-7 * np.sin(t) ** 2}
    for k in range(1, n_q + 1):
        out[f"q1[{k}]"] = scale * 1e-5 * k * np.cos(k * t / 4)
        out[f"q2[{k}]"] = scale * 2e-3 / k * np.tanh(t - 5 * k)
    for k in (1, 2):
        out[f"v_a[{k}]"] = scale * 40 * np.sin(t + k)
        out[f"v_s[{k}]"] = scale * 0.02 * np.cos(3 * t / k)
    if gap:  # a stopped run's NaN tail
        for key in out:
            if key != "time":
                out[key][n // 2:] = np.nan
    return out


CASES = [  # (title, series, twin, v_max): one after the other, as the cases of a run in one worker
    ("first case (AdaptiveRobustController, seed-appendix)", _series(3, 1.0), _series(3, 4.0, seed=1), 200.0),
    ("its twin, alone (PassiveController, seed-appendix)", _series(3, 4.0, seed=1), None, None),
    ("much smaller, two coordinates, a long title that the figure wraps onto a second line because it is longer "
     "than ninety characters", _series(2, 1e-3, seed=2), _series(2, 5e-3, seed=3), 50.0),
    ("large and long (envelope)", _series(3, 300.0, n=12001, seed=4), _series(3, 100.0, n=12001, seed=5), 200.0),
    ("stopped halfway", _series(3, 2.0, gap=True, seed=6), None, 200.0),
    ("no coordinates", _series(0, 1.0, seed=7), None, None),
    ("first case again", _series(3, 1.0), _series(3, 4.0, seed=1), 200.0),
]


def _pixels(path):
    return np.asarray(Image.open(path))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("figures")
    plots._figures.clear()
    for k, (title, series, twin, v_max) in enumerate(CASES):
        for way, reuse in (("fresh", False), ("reused", True)):
            paths = plots.write_figures(root / way / str(k), title, series, twin, v_max, reuse=reuse)
            assert [p.name for p in paths] == list(plots.FIGURES)
    return root


@pytest.mark.parametrize("case", range(len(CASES)))
def test_a_reused_figure_has_the_pixels_of_a_new_one(written, case):
    for name in plots.FIGURES:
        fresh, reused = _pixels(written / "fresh" / str(case) / name), _pixels(written / "reused" / str(case) / name)
        assert fresh.shape == reused.shape, name
        differ = int((fresh != reused).any(axis=-1).sum())
        assert differ == 0, f"case {case} {name}: {differ} pixels differ"


def test_one_figure_is_kept_per_kind_and_number_of_axes(written):
    # tip figures and voltages: one each; q figures: one per number of coordinates seen (3, 2, 0)
    assert sorted(plots._figures) == sorted([("tip_lateral.png",), ("tip_axial.png",), ("voltages.png",)]
                                            + [(name, n) for name in ("q_lateral.png", "q_axial.png")
                                               for n in (0, 2, 3)])
    fig, axes = plots._figures[("q_lateral.png", 3)]
    assert len(fig.axes) == 3 and all(len(ax.lines) == 2 for ax in axes)  # the last case's lines only
