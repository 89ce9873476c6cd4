"""Figures of one scenario in the style of the seed's Figs. 3-18: tip deflections and generalised coordinates
against time, controlled and uncontrolled on the same axes, plus the actuator voltages.

Making a figure, its axes and their ticks is most of matplotlib's cost here, and the five figures of every case
have the same axes, labels and sizes: only the lines, the limits, the legends and the title change. So each
process keeps one figure per kind (and number of axes) and redraws it for the next case (``reuse=True``, the
default): the lines and legends of the last case are removed, the axes keep their ticks, and the PNG has the same
pixels as a figure made afresh (tests/test_plots_reuse.py). matplotlib is imported on the first figure, not with
this module (``pipe-cosim run`` imports the report, which names the figures, in a process that draws none).
"""
from __future__ import annotations

import re
import textwrap
import threading
from contextlib import nullcontext
from pathlib import Path

import numpy as np

FIGURES = ("tip_lateral.png", "tip_axial.png", "q_lateral.png", "q_axial.png", "voltages.png")
_STYLE = {"controlled": dict(color="C0", lw=1.3), "uncontrolled": dict(color="C3", lw=1.0, ls="--")}


def _indexed(series, prefix):
    pat = re.compile(re.escape(prefix) + r"\[(\d+)\]$")
    found = sorted((int(m.group(1)), k) for k in series for m in [pat.match(k)] if m)
    return [k for _, k in found]


#: Figure width in pixels (6.4 in at 90 dpi): a series longer than ENVELOPE_FACTOR points per pixel column is
#: drawn as its min/max envelope per column (the same pixels: no peak is lost), so long runs draw fast.
WIDTH_PX = int(6.4 * 90)
ENVELOPE_FACTOR = 4


def envelope(t, y, columns: int = WIDTH_PX):
    """(t, y) reduced to the minimum and the maximum of each of ``columns`` equal slices, in time order; the
    series itself when it has at most ENVELOPE_FACTOR * columns points."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    n = len(t)
    if n <= ENVELOPE_FACTOR * columns:
        return t, y
    edges = np.linspace(0, n, columns + 1).astype(int)
    keep = []
    for a, b in zip(edges[:-1], edges[1:]):
        seg = y[a:b]
        keep += [a, b - 1]
        if not np.isnan(seg).all():  # NaN (a stopped run's gap) stays a gap: its first and last points are kept
            keep += [a + int(np.nanargmin(seg)), a + int(np.nanargmax(seg))]
    keep = np.array(sorted(set(keep)))
    return t[keep], y[keep]


def _plot(ax, t, y, **style):
    return ax.plot(*envelope(t, y), **style)


def _curves(ax, series, twin, column, scale, label, twin_label):
    _plot(ax, series["time"], series[column] * scale, label=label, **_STYLE["controlled"])
    if twin is not None and column in twin:
        _plot(ax, twin["time"], twin[column] * scale, label=twin_label, **_STYLE["uncontrolled"])


def _tick_chars(ax) -> int:
    """The longest y tick label of ``ax`` in characters (from its locator and formatter: nothing drawn)."""
    lo, hi = ax.get_ylim()
    locs = [x for x in ax.yaxis.get_major_locator()() if lo <= x <= hi]
    labels = ax.yaxis.get_major_formatter().format_ticks(locs) if locs else []
    return max((len(label) for label in labels), default=1)


def _layout(fig, title_lines: int, axes_title_lines: int = 0) -> None:
    """Fixed margins in inches sized from the title lines and the longest tick label: the room tight_layout
    would give these figures, at a fraction of its cost (it draws every figure once more to measure it)."""
    w, h = fig.get_size_inches()
    chars = max(_tick_chars(ax) for ax in fig.axes)
    left = 0.42 + 0.075 * chars
    top = 0.12 + 0.15 * title_lines + 0.17 * axes_title_lines
    n = len(fig.axes)
    gap = 0.22  # in between stacked axes (room for an offset text such as 1e-6)
    fig.subplots_adjust(left=left / w, right=1 - 0.12 / w, bottom=0.48 / h, top=1 - top / h,
                        hspace=gap * n / max(h - 0.48 - top - gap * (n - 1), 0.5) if n > 1 else 0.2)


DPI = 90  # matplotlib's default PNG settings: zlib level 1 instead saved 0-7 % of a case's figure time (files 9 %
# larger); the draw, not the encoding, is what costs (benchmarks/bench_figures.py, docs/harness.md)
_TIP = (("tip_lateral", "tip_lateral.png", "lateral tip deflection w2(L, t)"),
        ("tip_axial", "tip_axial.png", "axial tip deflection w1(L, t)"))
_Q = (("q2", "q_lateral.png", "lateral"), ("q1", "q_axial.png", "axial (stretch)"))
_SUBPLOT = ("left", "right", "bottom", "top", "wspace", "hspace")
_figures: dict = {}  # (figure name, number of axes) -> (Figure, axes): this process's figures for reuse
_reusing = threading.Lock()  # one case at a time draws into them (threads of one process)


def _figure(key: tuple, n_axes: int, height: float, reuse: bool, setup):
    """The figure ``key`` (its file name and what decides its axes) with ``n_axes`` stacked axes, empty of lines
    and legends: this process's one from the last case (reuse) or a new one, which ``setup(axes)`` labels."""
    if reuse and key in _figures:
        import matplotlib

        fig, axes = _figures[key]
        # a new figure's subplot geometry: _layout sizes the margins from the ticks the axes would have in it
        fig.subplots_adjust(**{k: matplotlib.rcParams[f"figure.subplot.{k}"] for k in _SUBPLOT})
        for ax in axes:
            for line in list(ax.lines):
                line.remove()
            if ax.legend_ is not None:
                ax.legend_.remove()
            ax.relim()  # no data left: the next lines set the limits as in a new axes
            ax.set_xlim(0.0, 1.0, auto=None)  # a new axes' limits (kept if no line comes)
            ax.set_ylim(0.0, 1.0, auto=None)
        return fig, axes
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, height))
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(n_axes, 1, sharex=n_axes > 1, squeeze=False)[:, 0])
    setup(axes)
    if reuse:
        _figures[key] = (fig, axes)
    return fig, axes


def freeze_heap() -> None:
    """Collect garbage once, then leave every object alive now (the modules, this process's figures) out of the
    garbage collector's later passes (``gc.freeze``): matplotlib makes many short-lived objects, and each pass
    of the oldest generation walked the whole heap of the kept figures (~15 % of a case's figure time). For a
    worker process that draws case after case; objects made later are collected as usual."""
    import gc

    gc.collect()
    gc.freeze()


def write_figures(out_dir: Path, title: str, series: dict, twin: dict | None = None, v_max: float | None = None,
                  label: str = "controlled", twin_label: str = "uncontrolled", reuse: bool = True) -> list[Path]:
    """The five PNGs of one case (FIGURES) into out_dir; ``reuse``: redraw this process's figures of the last
    case (the same pixels as new ones, a fraction of the cost)."""
    with _reusing if reuse else nullcontext():
        return _write_figures(Path(out_dir), title, series, twin, v_max, label, twin_label, reuse)


def _write_figures(out_dir, title, series, twin, v_max, label, twin_label, reuse) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    lines = textwrap.wrap(title, 90)

    def save(fig, name, axes_title_lines=0):
        fig.suptitle("\n".join(lines), fontsize=8)  # a short title, wrapped, never cut
        _layout(fig, len(lines), axes_title_lines)
        path = out_dir / name
        fig.savefig(path, dpi=DPI)
        paths.append(path)

    for column, name, what in _TIP:
        def setup(axes, what=what):
            axes[0].set_xlabel("time (s)")
            axes[0].set_ylabel(f"{what} (mm)")
            axes[0].grid(alpha=0.3)

        fig, (ax,) = _figure((name,), 1, 3.6, reuse, setup)
        _curves(ax, series, twin, column, 1e3, label, twin_label)
        ax.legend(fontsize=8)
        save(fig, name)
    for prefix, name, what in _Q:
        cols = _indexed(series, prefix)

        def setup(axes, what=what, n=len(cols)):
            for ax in axes[:n]:  # no grid on the empty axes of a series without coordinates
                ax.grid(alpha=0.3)
            axes[0].set_title(f"{what} generalised coordinates\n(in the seed basis large and cancelling: read the "
                              "tip deflection)", fontsize=8)
            axes[-1].set_xlabel("time (s)")

        fig, axes = _figure((name, len(cols)), len(cols) or 1, 1.8 + 1.6 * max(len(cols), 1), reuse, setup)
        for ax, col in zip(axes, cols):
            _curves(ax, series, twin, col, 1e3, label, twin_label)
            ax.set_ylabel(f"{col} (mm)")
        if axes[0].get_legend_handles_labels()[0]:  # a case without generalised coordinates draws no curves
            axes[0].legend(fontsize=8)
        save(fig, name, axes_title_lines=2)

    def setup(axes):
        for ax in axes:
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("actuator voltage (V)")
        axes[1].set_ylabel("sensor voltage (V)")
        axes[1].set_xlabel("time (s)")

    fig, axes = _figure(("voltages.png",), 2, 5.0, reuse, setup)
    for k, col in enumerate(_indexed(series, "v_a")):
        _plot(axes[0], series["time"], series[col], lw=1.0, color=f"C{k}", label=col)
    if v_max:
        for s in (1, -1):
            axes[0].axhline(s * v_max, color="k", lw=0.6, ls=":")
    for k, col in enumerate(_indexed(series, "v_s")):
        _plot(axes[1], series["time"], series[col], lw=1.0, color=f"C{k}", label=col)
    for ax in axes:
        if ax.lines:
            ax.legend(fontsize=8)
    save(fig, "voltages.png")
    return paths
