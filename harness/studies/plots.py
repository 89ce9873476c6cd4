"""Figures of one scenario in the style of the seed's Figs. 3-18: tip deflections and generalised coordinates
against time, controlled and uncontrolled on the same axes, plus the actuator voltages."""
from __future__ import annotations

import re
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

FIGURES = ("tip_lateral.png", "tip_axial.png", "q_lateral.png", "q_axial.png", "voltages.png")
_STYLE = {"controlled": dict(color="C0", lw=1.3), "uncontrolled": dict(color="C3", lw=1.0, ls="--")}


def _indexed(series, prefix):
    pat = re.compile(re.escape(prefix) + r"\[(\d+)\]$")
    found = sorted((int(m.group(1)), k) for k in series for m in [pat.match(k)] if m)
    return [k for _, k in found]


def _curves(ax, series, twin, column, scale, label, twin_label):
    ax.plot(series["time"], series[column] * scale, label=label, **_STYLE["controlled"])
    if twin is not None and column in twin:
        ax.plot(twin["time"], twin[column] * scale, label=twin_label, **_STYLE["uncontrolled"])


def write_figures(out_dir: Path, title: str, series: dict, twin: dict | None = None, v_max: float | None = None,
                  label: str = "controlled", twin_label: str = "uncontrolled") -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []

    def save(fig, name):
        fig.suptitle("\n".join(textwrap.wrap(title, 90)), fontsize=8)  # a short title, wrapped, never cut
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)

    for column, name, what in (("tip_lateral", "tip_lateral.png", "lateral tip deflection w2(L, t)"),
                               ("tip_axial", "tip_axial.png", "axial tip deflection w1(L, t)")):
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        _curves(ax, series, twin, column, 1e3, label, twin_label)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{what} (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, name)
    for prefix, name, what in (("q2", "q_lateral.png", "lateral"), ("q1", "q_axial.png", "axial (stretch)")):
        cols = _indexed(series, prefix)
        fig, axes = plt.subplots(len(cols) or 1, 1, figsize=(6.4, 1.8 + 1.6 * max(len(cols), 1)), sharex=True,
                                 squeeze=False)
        for ax, col in zip(axes[:, 0], cols):
            _curves(ax, series, twin, col, 1e3, label, twin_label)
            ax.set_ylabel(f"{col} (mm)")
            ax.grid(alpha=0.3)
        axes[0, 0].set_title(f"{what} generalised coordinates\n(in the seed basis large and cancelling: read the tip "
                             "deflection)", fontsize=8)
        axes[0, 0].legend(fontsize=8)
        axes[-1, 0].set_xlabel("time (s)")
        save(fig, name)
    cols = _indexed(series, "v_a")
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    for k, col in enumerate(cols):
        axes[0].plot(series["time"], series[col], lw=1.0, color=f"C{k}", label=col)
    if v_max:
        for s in (1, -1):
            axes[0].axhline(s * v_max, color="k", lw=0.6, ls=":")
    axes[0].set_ylabel("actuator voltage (V)")
    for k, col in enumerate(_indexed(series, "v_s")):
        axes[1].plot(series["time"], series[col], lw=1.0, color=f"C{k}", label=col)
    axes[1].set_ylabel("sensor voltage (V)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
    save(fig, "voltages.png")
    return paths
