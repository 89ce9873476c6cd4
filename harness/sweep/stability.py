"""Stability maps from the linearisation (no time simulation): eigenvalues of the plant about its
equilibrium over an (omega, U) grid.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from harness.sweep.figures import cell_edges, save_figure
from harness.sweep.plan import LARGE_DEFLECTION, STABILITY_KEYS, STABILITY_TABLE, STATUS_COLUMNS, SweepPlan, Targets
from harness.sweep.table import cell_text

#: status of a grid point where the equilibrium branch connected to rest folds before the point (its error
#: says where); the tip deflection columns then give the deflection at the fold
NO_EQUILIBRIUM = "no equilibrium"


# -- stability map (linearisation, no time simulation) ------------------------------------------------------
def stability_map(plan: SweepPlan, out: Path, progress: bool = True) -> Path:
    """Eigenvalues of the plant linearised about its spinning equilibrium at every grid point (as
    ``pipe-cosim modes``); writes stability.csv and, for two axes, stability_map.png."""
    from tqdm import tqdm

    from fmu_plant.analysis import modal_analysis
    from fmu_plant.equilibrium import NoEquilibriumError
    from fmu_plant.errors import PlantError
    from fmu_plant.model import PipeModel

    targets = Targets(plan.paths[plan.scenario.plant], plan.paths[plan.scenario.controller])
    n_var = targets.vars["plant"].get("n_modes")
    n = int(float(n_var.start)) if n_var is not None else 3
    basis_var = targets.vars["plant"].get("basis")  # the plant FMU's trial functions (a build constant)
    basis = str(basis_var.start) if basis_var is not None else "auto"
    base = plan.scenario.settings() + list(plan.settings)
    cols = [a.name for a in plan.axes]
    columns = ["point_id"] + cols + list(STABILITY_KEYS) + list(STATUS_COLUMNS)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for p in tqdm(plan.points, desc="stability map", unit="point", disable=None if progress else True):
        row = {"point_id": p.id, **dict(p.values), "status": "ok", "error": ""}
        try:
            params = targets.plant_parameters(base + list(p.settings))
            r = modal_analysis(PipeModel(params, n, basis))
            k = int(np.argmax(r.eigenvalues.real))
            scale = max(1.0, float(np.max(np.abs(r.eigenvalues))))
            row.update(max_real_part=float(r.eigenvalues.real[k]), stable=r.stable,
                       critical_frequency_hz=float(r.frequencies_hz[k]), critical_kind=r.kinds[k],
                       unstable_modes=int(np.sum(r.eigenvalues.real > 1e-9 * scale)),
                       equilibrium_tip_lateral=float(r.tip_lateral), tip_over_length=abs(r.tip_lateral) / params.L)
        except NoEquilibriumError as exc:  # the branch from rest folds before this point: reported, not guessed
            f = exc.path.fold
            row.update(status=NO_EQUILIBRIUM, error=str(exc),
                       equilibrium_tip_lateral=float(f.tip_lateral), tip_over_length=abs(f.tip_lateral) / params.L)
        except PlantError as exc:
            row.update(status="failed", error=str(exc))
        rows.append(row)
    path = out / STABILITY_TABLE
    tmp = path.with_suffix(".csv.part")
    with tmp.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            w.writerow([cell_text(row.get(c)) for c in columns])
    tmp.replace(path)
    if len(plan.axes) == 2:
        _plot_stability(plan, rows, out / "stability_map.png", n)
    return path


def _plot_stability(plan: SweepPlan, rows, path: Path, n: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax_x, ax_y = plan.axes
    growth = np.full((len(ax_y.values), len(ax_x.values)), np.nan)
    unstable = np.full_like(growth, np.nan)
    large = np.zeros_like(growth)
    folded = []
    index = {(r[ax_x.name], r[ax_y.name]): r for r in rows}
    for j, y in enumerate(ax_y.values):
        for i, x in enumerate(ax_x.values):
            r = index[(x, y)]
            if r["status"] == "ok":
                growth[j, i] = r["max_real_part"]
                unstable[j, i] = 0.0 if r["stable"] else 1.0
                large[j, i] = 1.0 if r["tip_over_length"] > LARGE_DEFLECTION else 0.0
            elif r["status"] == NO_EQUILIBRIUM:
                folded.append((x, y))
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    lim = float(np.nanmax(np.abs(growth))) if np.isfinite(growth).any() else 1.0
    im = ax.pcolormesh(cell_edges(ax_x.values), cell_edges(ax_y.values), growth, cmap="RdBu_r", vmin=-lim, vmax=lim,
                       shading="flat")
    fig.colorbar(im, ax=ax, label="largest real part of the eigenvalues (1/s)")
    if len(ax_x.values) > 1 and len(ax_y.values) > 1 and np.nanmin(unstable) < 0.5 < np.nanmax(unstable):
        ax.contour(ax_x.values, ax_y.values, unstable, levels=[0.5], colors="k", linewidths=1.5)
    if large.any():  # hatch the cells whose equilibrium is beyond moderate deflection
        from matplotlib.patches import Rectangle

        ex, ey = cell_edges(ax_x.values), cell_edges(ax_y.values)
        for j, i in zip(*np.nonzero(large)):
            ax.add_patch(Rectangle((ex[i], ey[j]), ex[i + 1] - ex[i], ey[j + 1] - ey[j], fill=False, hatch="//",
                                   edgecolor="0.35", linewidth=0.0))
    if folded:
        ax.plot([x for x, _ in folded], [y for _, y in folded], "kx", markersize=6, linestyle="none")
    ax.set_xlabel(ax_x.name)
    ax.set_ylabel(ax_y.name)
    ax.set_title(f"stability of the linearised plant ({plan.scenario.name} plant parameters, n = {n})\n"
                 f"black: flutter boundary; hatched: |tip| > {LARGE_DEFLECTION:g} L at the equilibrium"
                 + ("; x: no equilibrium connected to rest (fold)" if folded else ""), fontsize=8)
    save_figure(fig, path)


