"""Figures and the terminal summary of a finished sweep.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from harness.sweep.plan import SweepPlan
from harness.sweep.table import error_summary


# -- figures and summary ------------------------------------------------------------------------------------
def _main_metric(rows: list[dict], keys) -> str:
    return "lateral_deflection_reduction_db" if "lateral_deflection_reduction_db" in keys else "lateral_deflection_rms"


def write_figures(plan: SweepPlan, rows: list[dict], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metric = _main_metric(rows, plan.metric_keys)
    paths = []
    ok = [r for r in rows if r["status"] == "ok"]
    label = {"lateral_deflection_reduction_db": "reduction of the lateral tip RMS (dB)",
             "lateral_deflection_rms": "lateral tip RMS (m)"}[metric]
    title = f"{plan.scenario.name} ({Path(plan.scenario.controller).stem})"
    if len(plan.axes) == 2:
        ax_x, ax_y = plan.axes
        grid = np.full((len(ax_y.values), len(ax_x.values)), np.nan)
        for j, y in enumerate(ax_y.values):
            for i, x in enumerate(ax_x.values):
                vals = [r[metric] for r in ok if r[ax_x.name] == x and r[ax_y.name] == y]
                if vals:
                    grid[j, i] = float(np.nanmean(vals))
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        im = ax.pcolormesh(cell_edges(ax_x.values), cell_edges(ax_y.values), grid, cmap="viridis", shading="flat")
        fig.colorbar(im, ax=ax, label=label + (" (mean over samples)" if plan.samples else ""))
        if grid.size <= 100:
            for j, y in enumerate(ax_y.values):
                for i, x in enumerate(ax_x.values):
                    ax.text(x, y, "failed" if np.isnan(grid[j, i]) else f"{grid[j, i]:.3g}", ha="center",
                            va="center", fontsize=7, color="w")
        ax.set_xlabel(ax_x.name)
        ax.set_ylabel(ax_y.name)
        ax.set_title(title, fontsize=9)
        paths.append(save_figure(fig, out / "sweep_heatmap.png"))
    elif len(plan.axes) == 1:
        a = plan.axes[0]
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        xs = [r[a.name] for r in ok]
        ax.plot(xs, [r[metric] for r in ok], "o", ms=4)
        ax.set_xlabel(a.name)
        ax.set_ylabel(label)
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
        paths.append(save_figure(fig, out / "sweep_line.png"))
    if plan.samples:
        vals = np.array([r[metric] for r in ok], float)
        vals = vals[np.isfinite(vals)]
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        ax.hist(vals, bins=max(5, min(40, int(np.sqrt(max(len(vals), 1))) * 2)), color="C0")
        ax.set_xlabel(label)
        ax.set_ylabel("points")
        failed = sum(r["status"] == "failed" for r in rows)
        ax.set_title(f"{title}: {len(vals)} points" + (f", {failed} failed" if failed else ""), fontsize=9)
        paths.append(save_figure(fig, out / "sweep_histogram.png"))
    return paths


def cell_edges(values) -> np.ndarray:
    v = np.asarray(values, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def save_figure(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def summary_text(plan: SweepPlan, rows: list[dict], worst: int = 5) -> str:
    metric = _main_metric(rows, plan.metric_keys)
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r for r in rows if r["status"] == "failed"]
    lines = [f"{len(rows)} point(s): {len(ok)} ok, {len(failed)} failed"]
    vals = np.array([r[metric] for r in ok], float)
    vals = vals[np.isfinite(vals)]
    if vals.size:
        lines.append(f"{metric}: mean {vals.mean():.4g}, std {vals.std():.3g}, min {vals.min():.4g}, "
                     f"5th percentile {np.percentile(vals, 5):.4g}, max {vals.max():.4g}")
    if plan.samples and ok:
        pcols = plan.parameter_columns
        # worst: the smallest reduction (or the largest residual RMS)
        sign = 1.0 if metric.endswith("_db") else -1.0
        ranked = sorted(ok, key=lambda r: sign * (r[metric] if math.isfinite(r[metric]) else math.inf))[:worst]
        lines.append(f"worst {len(ranked)} point(s) by {metric}:")
        lines.append("  " + "  ".join(f"{c:>{16 if c == 'point_id' else 12}}" for c in ["point_id"] + pcols)
                     + f"  {metric}")
        for r in ranked:
            lines.append("  " + "  ".join(f"{r[c]:>12.6g}" if c != "point_id" else f"{r[c]:>16}"
                                          for c in ["point_id"] + pcols + [metric]))
    for r in failed[:worst]:
        first = error_summary(r["error"])
        lines.append(f"failed {r['point_id']}: " + ", ".join(f"{c} = {r[c]:g}" for c in plan.parameter_columns)
                     + f": {first}")
    return "\n".join(lines)


