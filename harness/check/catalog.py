"""The checks (ids, labels, defaults) and the small record types shared by the child and the parent.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from harness.errors import STATUS_NAMES

#: (id, label) in the order they run; labels are what the report prints.
CHECKS = (
    ("sequence", "FMI 2.0 call sequence"),
    ("reset", "fmi2Reset restarts the FMU"),
    ("determinism", "determinism (two fresh instances)"),
    ("wrong-dostep-instantiated", "wrong state: fmi2DoStep before initialization"),
    ("wrong-dostep-initialization", "wrong state: fmi2DoStep in Initialization Mode"),
    ("wrong-enter-twice", "wrong state: fmi2EnterInitializationMode twice"),
    ("wrong-exit-without-enter", "wrong state: fmi2ExitInitializationMode without fmi2EnterInitializationMode"),
    ("wrong-setup-after-init", "wrong state: fmi2SetupExperiment after initialization"),
    ("wrong-fixed-parameter", "wrong state: fmi2Set* of a fixed parameter after initialization"),
    ("wrong-set-output", "wrong call: fmi2Set* of an output"),
    ("wrong-dostep-terminated", "wrong state: fmi2DoStep after fmi2Terminate"),
    ("wrong-negative-step", "wrong call: fmi2DoStep with a negative step size"),
    ("state", "fmi2GetFMUstate/fmi2SetFMUstate round trip"),
    ("serialize", "fmi2SerializeFMUstate/fmi2DeSerializeFMUstate into a fresh instance"),
    ("variable-steps", "variable communication steps"),
    ("finite", "finite outputs"),
)
LABELS = dict(CHECKS) | {"exit": "clean process exit"}
CHECK_IDS = tuple(c for c, _ in CHECKS)
#: Relative steps of the variable-step run (multiples of h, sum 6 per cycle, every partial sum exact in binary).
VARIABLE_PATTERN = (0.5, 1.5, 0.25, 0.75, 2.0, 1.0)
DEFAULT_STEPS = 20
DEFAULT_RTOL = 1e-6
DEFAULT_TIMEOUT = 300.0


class CheckFailed(Exception):
    """A check's finding (the message says what was expected and what happened)."""


class NotApplicable(Exception):
    """The check does not apply to this FMU (the message says why)."""


# ---------------------------------------------------------------------------------------------------
# the child: exercise one FMU
@dataclass
class Run:
    """Recorded outputs of one run: times and, per communication point, the Real and the other values."""
    times: list = field(default_factory=list)
    reals: list = field(default_factory=list)
    others: list = field(default_factory=list)

    def same_as(self, other: "Run", first: int = 0) -> str | None:
        """None if bit-identical from point ``first`` on, else where they first differ."""
        import numpy as np

        a, b = self.reals[first:], other.reals[first:]
        if len(a) != len(b):
            return f"{len(a)} against {len(b)} communication points"
        for k, (x, y, u, v) in enumerate(zip(a, b, self.others[first:], other.others[first:])):
            x, y = np.asarray(x, float), np.asarray(y, float)
            if x.tobytes() != y.tobytes() or u != v:
                return f"differ at t = {self.times[first + k]!r} s (max |difference| {_maxdiff(x, y):.3g})"
        return None


def _maxdiff(x, y) -> float:
    import numpy as np

    d = np.abs(np.asarray(x, float) - np.asarray(y, float))
    return float(np.nanmax(d)) if d.size and not np.all(np.isnan(d)) else 0.0


def count_text(items, noun: str) -> str:
    return f"{len(items)} {noun}" + ("" if len(items) == 1 else "s")


def status_name(status) -> str:
    return f"fmi2{STATUS_NAMES[status]}" if isinstance(status, int) and 0 <= status < len(STATUS_NAMES) else \
        f"status {status}"


