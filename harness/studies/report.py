"""The metrics table (printed at the end of ``pipe-cosim run``) and ``results/report.md`` with the figures.

The report covers every run made into its folder: ``runs.json`` beside it keeps the rows (metrics, description,
whether figures exist, error text), and a later ``pipe-cosim run NAME`` into the same folder replaces the rows it
ran and keeps the others, so running one case does not turn the full report into a one-case table.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from harness.studies.plots import FIGURES

_COLUMNS = (  # (header, metrics key, scale, format)
    ("lat RMS mm", "lateral_deflection_rms", 1e3, "{:.3f}"),
    ("dB", "lateral_deflection_reduction_db", 1, "{:+.1f}"),
    ("lat peak mm", "lateral_peak", 1e3, "{:.3f}"),
    ("dB", "lateral_peak_reduction_db", 1, "{:+.1f}"),
    ("lat osc mm", "lateral_oscillation_rms", 1e3, "{:.4f}"),
    ("ax RMS mm", "axial_deflection_rms", 1e3, "{:.4f}"),
    ("dB", "axial_deflection_reduction_db", 1, "{:+.1f}"),
    ("ax peak mm", "axial_peak", 1e3, "{:.4f}"),
    ("ax osc mm", "axial_oscillation_rms", 1e3, "{:.5f}"),
    ("settle s", "settling_time", 1, "{:.2f}"),
    ("V peak", "peak_voltage", 1, "{:.1f}"),
    ("V RMS", "rms_voltage", 1, "{:.1f}"),
    ("v_max", "v_max", 1, "{:.0f}"),
    ("decay s", "lateral_decay_time", 1, "{:.2f}"),  # disturbance scenarios only
)
_OPTIONAL = {"lateral_decay_time"}  # columns shown only when some row has them


def _cell(metrics: dict, key: str, scale: float, fmt: str) -> str:
    value = metrics.get(key)
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf" if value > 0 else "nan"
    return fmt.format(value * scale)


def table_rows(results: list[dict]) -> tuple[list[str], list[list[str]]]:
    cols = [c for c in _COLUMNS if c[1] not in _OPTIONAL or any(c[1] in (r["metrics"] or {}) for r in results)]
    header = ["case"] + [c[0] for c in cols]
    rows = [[r.get("label", r["name"])] + [_cell(r["metrics"], k, s, f) for _, k, s, f in cols] for r in results if r["metrics"]]
    return header, rows


def text_table(results: list[dict]) -> str:
    header, rows = table_rows(results)
    widths = [max(len(x) for x in col) for col in zip(header, *rows)] if rows else [len(h) for h in header]
    line = lambda cells: "  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths])] + [line(r) for r in rows])


INDEX = "runs.json"
Q_NOTE = ("The generalised coordinates are those of the plant's Ritz basis; in the seed's Eq. (43) basis they are "
          "large and cancel each other (tens of mm for a tip deflection of 0.2 mm), so read the deflection from the "
          "tip-deflection figures.")


def _json_value(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def merged_rows(out_dir: Path, results: list[dict], command: str) -> list[dict]:
    """The rows of earlier runs into out_dir (from runs.json) with this run's rows replacing theirs by name."""
    path = Path(out_dir) / INDEX
    try:
        old = json.loads(path.read_text())["rows"]
    except (FileNotFoundError, ValueError, KeyError, TypeError):
        old = []
    new = {r["name"]: {"name": r["name"], "label": r.get("label", r["name"]), "description": r.get("description", ""),
                       "metrics": {k: _json_value(v) for k, v in (r.get("metrics") or {}).items()},
                       "figures": bool(r.get("figures")), "error": str(r["error"]) if r.get("error") else None,
                       "fmus": r.get("fmus", ""), "fmu_notes": list(r.get("fmu_notes", ())), "command": command} for r in results}
    rows = [new.pop(r["name"]) if r.get("name") in new else r for r in old if isinstance(r, dict) and "name" in r]
    rows += list(new.values())
    path.write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    return rows


def fmu_notes(results: list[dict]) -> dict[str, list[str]]:
    """{why an FMU is not the native one: [case, ...]} over the rows."""
    grouped: dict[str, list[str]] = {}
    for r in results:
        for note in r.get("fmu_notes") or ():
            grouped.setdefault(note, []).append(r["name"])
    return grouped


def fmu_lines(results: list[dict]) -> list[str]:
    """The report's FMUs paragraph: which cases ran on the native FMUs, which on the Python FMUs and why."""
    kinds: dict[str, list[str]] = {}
    for r in results:
        if r.get("fmus"):
            kinds.setdefault(r["fmus"], []).append(r["name"])
    if not kinds:
        return []
    names = {"native": "the native FMUs (dist/native/, plain C)", "python": "the Python FMUs (dist/)",
             "native + python": "a native and a Python FMU"}
    lines = ["", "## FMUs", ""]
    lines += [f"- {len(cases)} case(s) on {names.get(kind, kind)}" + (": " + ", ".join(cases) if kind != "native"
                                                                      else "") for kind, cases in kinds.items()]
    for note, cases in fmu_notes(results).items():
        lines.append(f"- {note}: {', '.join(cases)}")
    return lines


#: written by tools/robustness_figure.py into the Monte Carlo root (default results/mc/)
ROBUSTNESS_TABLE, ROBUSTNESS_FIGURE = Path("mc") / "robustness.md", Path("mc") / "robustness.png"


def robustness_lines(out_dir: Path) -> list[str]:
    """The report's Monte Carlo section: the table of ``<out>/mc/robustness.md`` (and its figure) when the study
    has been run into this folder, else how to run it (8200 points, not part of ``pipe-cosim run``)."""
    lines = ["", "## Robustness (Monte Carlo over the plant's parameters)", ""]
    table = out_dir / ROBUSTNESS_TABLE
    if table.is_file():
        lines += [f"From `{ROBUSTNESS_TABLE.as_posix()}` (tools/robustness_figure.py over the sweeps in "
                  f"`{ROBUSTNESS_TABLE.parent.as_posix()}/`; definitions and findings: docs/control.md, \"Robustness "
                  "and disturbances\").", "", table.read_text().strip()]
        if (out_dir / ROBUSTNESS_FIGURE).is_file():
            lines += ["", f"![Monte Carlo distributions]({ROBUSTNESS_FIGURE.as_posix()})"]
    else:
        lines.append("Not part of this run: one `pipe-cosim sweep --samples 200 ... --out "
                     f"{(out_dir / 'mc').as_posix()}/NAME` per case and controller, then `python "
                     "tools/robustness_figure.py` writes the table and figure there, which the next report into this "
                     "folder includes (commands and the measured table: docs/control.md, \"Robustness and "
                     "disturbances\").")
    return lines


def write_report(out_dir: Path, results: list[dict], command: str = "pipe-cosim run") -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = merged_rows(out_dir, results, command)
    header, rows = table_rows(results)
    commands = sorted({r.get("command", command) for r in results} - {command})
    earlier = (f" Rows of earlier runs into this folder are kept ({', '.join(f'`{c}`' for c in commands)}; "
               f"index: `{INDEX}`)." if commands else "")
    lines = [
        "# pipe-cosim results", "",
        f"Produced by `{command}`.{earlier} Per case: `<case>/timeseries.csv`, `<case>/metrics.json`, figures. "
        "Reductions (dB) are against the case's uncontrolled twin (PassiveController); RMS from the end of the "
        "spin-up to the end of the run, peaks over the whole run, oscillation = deflection minus its quasi-static "
        "part (zero-phase low-pass), settling time to within 5 % of the peak (definitions: docs/harness.md).", "",
        "| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += fmu_lines(results)
    lines += robustness_lines(out_dir)
    failed = [r for r in results if r.get("error")]
    if failed:
        lines += ["", "## Failed runs", ""]
        for r in failed:
            lines += [f"### {r['name']}", "", "```", str(r["error"]), "```", ""]
    for r in results:
        if not r.get("figures"):
            continue
        lines += ["", f"## {r['name']}", "", r.get("description", ""), ""]
        for fig in FIGURES:
            if (out_dir / r["name"] / fig).exists():
                if fig.startswith("q_"):
                    lines += ["", Q_NOTE, ""]
                lines.append(f"![{r['name']} {fig[:-4]}]({r['name']}/{fig})")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
