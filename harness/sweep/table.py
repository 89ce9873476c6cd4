"""The results table ``sweep.csv``: one row per point written (and flushed) as results arrive, keyed by the
point id, so an interrupted sweep keeps its finished points and a rerun skips them.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from harness.sweep.plan import SweepError


# -- the results table --------------------------------------------------------------------------------------
def cell_text(x) -> str:
    if x is None:
        return ""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    return str(x)


class ResultTable:
    """``sweep.csv``: one row per point id, appended and flushed as results arrive."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = Path(path)
        self.columns = list(columns)
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            self._load()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists()
        self._file = self.path.open("a", newline="")
        self._writer = csv.writer(self._file)
        if new:
            self._writer.writerow(self.columns)
            self._file.flush()

    def _load(self) -> None:
        with self.path.open(newline="") as f:
            text = f.read()
        reader = csv.reader(text.splitlines(keepends=True))
        try:
            header = next(reader)
        except (StopIteration, csv.Error):
            header = []
        if header != self.columns:
            raise SweepError(f"{self.path} holds a table with other columns ({', '.join(header) or 'none'}); "
                             f"expected {', '.join(self.columns)}: use another --out, or remove the file")
        clean = True
        try:
            for cells in reader:
                row = dict(zip(self.columns, cells))
                if len(cells) != len(self.columns) or row["status"] not in ("ok", "failed"):
                    clean = False  # a row cut short by an interruption: that point runs again
                    continue
                if row["point_id"] in self.rows:
                    clean = False
                self.rows[row["point_id"]] = row
        except csv.Error:
            clean = False
        if not text.endswith("\n"):
            clean = False
        if not clean:
            self.rewrite()

    def append(self, row: dict) -> bool:
        """Write the row unless its point is already in the table; True if written."""
        if row["point_id"] in self.rows:
            return False
        cells = {k: cell_text(row.get(k)) for k in self.columns}
        self._writer.writerow([cells[k] for k in self.columns])
        self._file.flush()
        self.rows[row["point_id"]] = cells
        return True

    def drop(self, ids) -> None:
        for i in ids:
            self.rows.pop(i, None)
        self.rewrite()

    def rewrite(self, order: list[str] | None = None) -> None:
        """Rewrite the file from the rows (in ``order``, then the others), atomically."""
        ids = [i for i in (order or []) if i in self.rows]
        ids += [i for i in self.rows if i not in set(ids)]
        tmp = self.path.with_suffix(".csv.part")
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(self.columns)
            for i in ids:
                w.writerow([self.rows[i].get(k, "") for k in self.columns])
        if getattr(self, "_file", None) is not None:
            self._file.close()
        tmp.replace(self.path)
        self._file = self.path.open("a", newline="")
        self._writer = csv.writer(self._file)

    def close(self) -> None:
        self._file.close()


def read_table(path: Path) -> list[dict]:
    """A sweep.csv (or stability.csv) back as dicts: numbers as float ('' -> nan), point_id/status/error/kind
    as text."""
    text_cols = {"point_id", "status", "error", "critical_kind", "fmus", "plant_fmu", "fmu_notes"}
    out = []
    with Path(path).open(newline="") as f:
        for row in csv.DictReader(f):
            out.append({k: v if k in text_cols else (float(v) if v not in ("", "true", "false")
                                                    else {"": math.nan, "true": 1.0, "false": 0.0}[v])
                        for k, v in row.items()})
    return out


def error_summary(error: str) -> str:
    """One line of a point's error: its first line and the FMU's own error messages (the log lines of status
    Error/Fatal, e.g. "fmi2SetReal: parameter 'EI' = 9.57 N.m2 is not accepted; accepted: ... only (compiled into
    this native FMU; ...)"), which the first line alone does not show."""
    lines = (error or "").splitlines()
    if not lines:
        return ""
    own = [line.strip().split("] ", 1)[-1] for line in lines[1:]
           if line.strip().startswith("[") and any(f"status {k}]" in line for k in (3, 4))]
    return lines[0] + "".join(f": {m}" for m in own)


def write_series(path: Path, series: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(series)
    np.savetxt(path, np.column_stack([series[c] for c in cols]), delimiter=",", header=",".join(cols),
               comments="", fmt="%.10g")


