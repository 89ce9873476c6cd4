"""The figures' min/max envelope (harness/studies/plots.envelope): a long series is drawn from the minimum and
maximum of each pixel column, so no peak is lost; a short one is drawn as it is."""
from __future__ import annotations

import numpy as np

from harness.studies.plots import ENVELOPE_FACTOR, WIDTH_PX, envelope


def test_short_series_is_drawn_as_it_is():
    t = np.linspace(0.0, 20.0, 2001)
    y = np.sin(t)
    te, ye = envelope(t, y)
    assert te is not None and np.array_equal(te, t) and np.array_equal(ye, y)


def test_long_series_keeps_every_column_extreme_and_the_time_order():
    rng = np.random.default_rng(3)
    n = 20 * ENVELOPE_FACTOR * WIDTH_PX
    t = np.linspace(0.0, 200.0, n)
    y = np.sin(7 * t) + 0.1 * rng.standard_normal(n)
    y[12345] = 9.0  # a single-sample spike
    te, ye = envelope(t, y)
    assert len(te) <= 4 * WIDTH_PX and np.all(np.diff(te) > 0)
    assert ye.max() == 9.0 and ye.min() == y.min() and te[0] == t[0] and te[-1] == t[-1]
    edges = np.linspace(0, n, WIDTH_PX + 1).astype(int)
    for a, b in zip(edges[:-1], edges[1:]):  # every column's min and max is among the points drawn
        inside = (te >= t[a]) & (te <= t[b - 1])
        assert ye[inside].max() == y[a:b].max() and ye[inside].min() == y[a:b].min()
