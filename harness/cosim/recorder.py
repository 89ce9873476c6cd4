"""Recorder (libcosim's "observer"): samples chosen Real variables of FMU instances into memory, writes CSV."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.errors import HarnessError


class Recorder:
    """Samples ``[(instance, [names])]`` at the master's output points; columns are the variable names."""

    def __init__(self, sources, capacity: int = 1024):
        self._sources = []
        self._raw = []  # (instance, vrs, values, first column) of each source, for harness.cosim.cloop
        self.columns = ["time"]
        for inst, names in sources:
            names = [n for n in names if inst.variable(n).type == "Real"]
            if not names:
                continue
            dup = set(names) & set(self.columns)
            if dup:
                raise HarnessError(f"recorder: column(s) {', '.join(sorted(dup))} recorded twice")
            vrs, values = inst.buffer(names)
            col = len(self.columns)
            self._sources.append((inst.getter(vrs, values), np.ctypeslib.as_array(values), col, col + len(names)))
            self._raw.append((inst, vrs, values, col))
            self.columns += names
        self._data = np.empty((max(int(capacity), 1), len(self.columns)))
        self._n = 0

    def sample(self, t: float) -> None:
        if self._n == len(self._data):
            self._data = np.concatenate([self._data, np.empty_like(self._data)])
        row = self._data[self._n]
        row[0] = t
        for get, view, start, end in self._sources:  # one fmi2GetReal per FMU
            get()
            row[start:end] = view
        self._n += 1

    # -- for the C master loop (harness.cosim.cloop), which writes the rows itself ------------------------------
    def raw_sources(self):
        """[(ctypes function, arguments, instance, FMI name)] of each source's get, or None if one has no plain
        ctypes function (``FMUInstance.raw``)."""
        out = []
        for inst, vrs, values, col in self._raw:
            raw = inst.raw("fmi2GetReal", vrs, len(vrs), values)
            if raw is None:
                return None
            out.append((*raw, inst, col))
        return out

    def reserve(self, rows: int) -> None:
        """Room for ``rows`` more rows."""
        while len(self._data) < self._n + rows:
            self._data = np.concatenate([self._data, np.empty_like(self._data)])

    def row_pointer(self) -> int:
        """The address of the (C-contiguous, float64) data array's first row."""
        return self._data.ctypes.data

    @property
    def row_length(self) -> int:
        return self._data.shape[1]

    @property
    def rows(self) -> int:
        return self._n

    @rows.setter
    def rows(self, n: int) -> None:
        self._n = n

    @property
    def data(self) -> np.ndarray:
        return self._data[:self._n]

    def series(self) -> dict[str, np.ndarray]:
        d = self.data
        return {name: d[:, k].copy() for k, name in enumerate(self.columns)}

    def write_csv(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".csv.part")
        np.savetxt(tmp, self.data, delimiter=",", header=",".join(self.columns), comments="", fmt="%.10g")
        tmp.replace(path)
        return path


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A timeseries.csv back as {column: array}."""
    path = Path(path)
    with path.open() as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, k] for k, name in enumerate(header)}
