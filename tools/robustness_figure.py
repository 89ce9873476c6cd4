"""The Monte Carlo robustness study of issue 12 section 3: table and figure from ``pipe-cosim sweep`` folders.

Each sweep folder holds one (case, controller) of the study, run as (docs/control.md, "Robustness"):

    pipe-cosim sweep --scenario SCENARIO --samples N --seed 12 --uncertain EI=10% --uncertain rho_fluid=20% \
        --uncertain m_tip=50% --uncertain damping_beta=x0.5..2 --set damping_beta=1e-4 --out results/mc/NAME

(the controller keeps its nominal model; with the same seed every controller sees the same plants).
``python tools/robustness_figure.py [--root results/mc] [LABEL=FOLDER ...]`` prints, per folder, the points
(ok / failed), the median and 5th percentile of the lateral RMS and peak reductions (dB against the passive twin
of the same plant), the share of unstable points (``stable`` false, i.e. an oscillation growing faster than
5 %/s after the spin-up, or a failed point: a loop that drove the plant past its limits), the largest peak
voltage, the median lateral oscillation (RMS of the deflection minus its quasi-static part) and the parameter
whose error costs most (the most negative correlation of the RMS reduction with |log(x / median x)|); and writes that table as
``robustness.md`` (which the report of ``pipe-cosim run`` into the root's parent includes) and ``robustness.png`` into the root: the distributions of both reductions side by side per
case and controller (box: quartiles, whiskers: 5th-95th percentile, dots: the points).
LABEL is ``CASE/CONTROLLER``; without arguments the folders of the study's design (``DESIGN``) that exist.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from harness.sweep.table import read_table

def _design():
    """(label CASE/CONTROLLER, folder under the root) of the study: every seed case in both configurations and
    the layers-1m cases, for the default law (adaptive-robust), PD (in layers-1m with its shipped gains, tuned for the
    seed layout: tools/data/layers-1m-pd-scenarios.json) and the sensor-based
    controller; in the two w1 U0.5 cases also the default law without adaptation and without the integral, and in
    seed-appendix the sensor-based controller with the plain filter (no disturbance states)."""
    out = []
    cases = [("appendix", "app"), ("full", "full"), ("layers-1m", "l1m")]
    runs = [("w1-u0.5", ""), ("w1-u1", "-u1"), ("w2-u0.5", "-w2u05"), ("w2-u1", "-w2u1")]
    for case, short in cases:
        for op, suffix in runs:
            base = f"{short}{suffix}"
            out.append((f"{case}-{op}/adaptive-robust", f"{base}-ar"))
            if op == "w1-u0.5" and case != "full":
                out += [(f"{case}-{op}/AR, adaptation off", f"{base}-ar-off"),
                        (f"{case}-{op}/AR, integral off", f"{base}-ar-noint")]
            out.append((f"{case}-{op}/PD" + (" (seed-layout gains)" if case == "layers-1m" else ""), f"{base}-pd"))
            out.append((f"{case}-{op}/sensor-based", f"{base}-sensor"))
            if op == "w1-u0.5" and case == "appendix":
                out.append((f"{case}-{op}/sensor-based, plain filter", f"{base}-sensor-plain"))
    return tuple(out)


DESIGN = _design()
UNCERTAIN = ("EI", "rho_fluid", "m_tip", "damping_beta")
METRICS = (("lateral_deflection_reduction_db", "RMS reduction after the spin-up (dB)"),
           ("lateral_peak_reduction_db", "peak reduction (dB)"))


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["status"] == "ok"]
    out = {"points": len(rows), "ok": len(ok), "failed": len(rows) - len(ok)}
    for key, _ in METRICS:
        v = np.array([r[key] for r in ok], float)
        v = v[np.isfinite(v)]
        out[key] = (float(np.median(v)), float(np.percentile(v, 5)), float(v.min())) if v.size else (math.nan,) * 3
    unstable = sum(1 for r in ok if r["stable"] == 0.0) + out["failed"]
    out["unstable_share"] = unstable / len(rows) if rows else math.nan
    out["peak_voltage"] = max((r["peak_voltage"] for r in ok), default=math.nan)
    # which parameter's error costs most: correlation of the RMS reduction with |log(x / x_median)| per parameter
    red = np.array([r[METRICS[0][0]] for r in ok], float)
    corr = {}
    for name in UNCERTAIN:
        x = np.array([r.get(name, math.nan) for r in ok], float)
        if len(ok) > 2 and np.all(np.isfinite(x)) and np.all(x > 0) and np.all(np.isfinite(red)):
            corr[name] = float(np.corrcoef(np.abs(np.log(x / np.median(x))), red)[0, 1])
    out["worst_parameter"] = min(corr.items(), key=lambda kv: kv[1]) if corr else ("-", math.nan)
    osc = [r["lateral_oscillation_rms"] for r in ok]
    out["oscillation"] = float(np.median(osc)) if osc else math.nan
    return out


def markdown(results: list[tuple[str, dict]]) -> str:
    lines = ["| case | controller | points (ok / failed) | RMS dB: median, 5th pct, min | peak dB: median, 5th pct, "
             "min | unstable | max V | median osc (um) | costliest error (corr.) |", "|---|---|---|---|---|---|---|---|---|"]
    for label, s in results:
        case, _, ctl = label.partition("/")
        cells = [", ".join(f"{x:.1f}" for x in s[k]) for k, _ in METRICS]
        lines.append(f"| {case} | {ctl} | {s['points']} ({s['ok']} / {s['failed']}) | {cells[0]} | {cells[1]} | "
                     f"{100 * s['unstable_share']:.0f} % | {s['peak_voltage']:.0f} | {1e6 * s['oscillation']:.3g} | "
                     f"{s['worst_parameter'][0]} ({s['worst_parameter'][1]:.2f}) |")
    return "\n".join(lines)


def figure(data: list[tuple[str, list[dict]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    height = 0.55 * len(data) + 2.0
    fig, axes = plt.subplots(1, 2, figsize=(13, height), sharey=True)
    labels = [f"{label}  (n = {sum(r['status'] == 'ok' for r in rows)})" for label, rows in data]
    for ax, (key, title) in zip(axes, METRICS):
        values = [np.array([r[key] for r in rows if r["status"] == "ok" and math.isfinite(r[key])], float)
                  for _, rows in data]
        pos = np.arange(len(values))[::-1]
        ax.boxplot(values, positions=pos, orientation="horizontal", whis=(5, 95), showfliers=False, widths=0.6)
        rng = np.random.default_rng(0)
        for y, v in zip(pos, values):
            ax.plot(v, y + rng.uniform(-0.18, 0.18, v.size), ".", ms=3, alpha=0.5)
        ax.set_title(title)
        ax.set_xlabel("dB against the passive twin of the same plant")
        ax.grid(True, axis="x", alpha=0.3)
    axes[0].set_yticks(np.arange(len(values))[::-1], labels)
    fig.suptitle("Monte Carlo: plant EI +-10 %, rho_fluid +-20 %, m_tip +-50 %, damping_beta x0.5..2 "
                 "(controller: nominal model)", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.45 / height))  # room for the suptitle above the axes' titles
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="results/mc", help="folder of the sweep folders (default results/mc)")
    parser.add_argument("runs", nargs="*", metavar="LABEL=FOLDER", help="CASE/CONTROLLER=FOLDER (under --root)")
    args = parser.parse_args(argv)
    root = Path(args.root)
    pairs = [tuple(r.split("=", 1)) for r in args.runs] if args.runs else list(DESIGN)
    data = []
    for label, folder in pairs:
        table = root / folder / "sweep.csv"
        if table.exists():
            data.append((label, read_table(table)))
        elif args.runs:
            print(f"robustness_figure: {table} not found", file=sys.stderr)
            return 2
    if not data:
        print(f"robustness_figure: no sweep folders of the design under {root}", file=sys.stderr)
        return 2
    table = markdown([(label, summary(rows)) for label, rows in data])
    print(table)
    (root / "robustness.md").write_text(table + "\n")  # the report of pipe-cosim run into root's parent includes it
    figure(data, root / "robustness.png")
    print(f"\nfigure: {root / 'robustness.png'}, table: {root / 'robustness.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
