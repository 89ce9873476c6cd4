"""The metrics table (printed at the end of ``pipe-cosim run``) and ``results/report.md`` with the figures."""
from __future__ import annotations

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
)


def _cell(metrics: dict, key: str, scale: float, fmt: str) -> str:
    value = metrics.get(key)
    if value is None:
        return "-"
    if isinstance(value, float) and not math.isfinite(value):
        return "inf" if value > 0 else "nan"
    return fmt.format(value * scale)


def table_rows(results: list[dict]) -> tuple[list[str], list[list[str]]]:
    header = ["case"] + [c[0] for c in _COLUMNS]
    rows = [[r.get("label", r["name"])] + [_cell(r["metrics"], k, s, f) for _, k, s, f in _COLUMNS] for r in results if r["metrics"]]
    return header, rows


def text_table(results: list[dict]) -> str:
    header, rows = table_rows(results)
    widths = [max(len(x) for x in col) for col in zip(header, *rows)] if rows else [len(h) for h in header]
    line = lambda cells: "  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths])] + [line(r) for r in rows])


def write_report(out_dir: Path, results: list[dict], command: str = "pipe-cosim run") -> Path:
    out_dir = Path(out_dir)
    header, rows = table_rows(results)
    lines = [
        "# pipe-cosim results", "",
        f"Produced by `{command}`. Per case: `<case>/timeseries.csv`, `<case>/metrics.json`, figures. "
        "Reductions (dB) are against the case's uncontrolled twin (PassiveController); RMS from the end of the "
        "spin-up to the end of the run, peaks over the whole run, oscillation = deflection minus its quasi-static "
        "part (zero-phase low-pass), settling time to within 5 % of the peak (definitions: docs/harness.md).", "",
        "| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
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
                lines.append(f"![{r['name']} {fig[:-4]}]({r['name']}/{fig})")
    path = out_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
