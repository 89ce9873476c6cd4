"""The checks (ids, labels, how a finding is graded and the FMI 2.0.4 text it rests on), defaults, and the
small record types shared by the child and the parent.

Grading. FMI 2.0.4 puts obligations on two sides. What it requires of the FMU (a supported calling sequence
works, fmi2Reset restarts it, a wrong value reference is refused with fmi2Error, a declared capability works)
is graded ``fail``. What it forbids the importer (a call outside the co-simulation state machine of section
4.2.4, a step size <= 0) does not oblige the FMU to answer in any particular way: section 2.1 makes the
environment guarantee the calling sequences of sections 3.2.3 and 4.2.4, and section 3.2.3 says the behaviour
of an FMU is undefined for a calling sequence the state chart does not accept. The Reference FMUs accept some
of those calls with fmi2OK: their fmi2Functions.c allows fmi2SetReal in every state where some variable may be
set, and the model files check the fixed parameters (BouncingBall's g, Dahlquist's k) for Model Exchange only
and Dahlquist's output x not at all. So the FMU's answer to a forbidden call, whatever it is
(fmi2OK, fmi2Fatal, a crash), is graded ``warn``. So are findings that go beyond the standard (non-finite
outputs, the variable-step accuracy yardstick) and fmi2Warning returned by a permitted call. ``--strict``
fails every warning.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from harness.errors import STATUS_NAMES

#: The FMU must do it: a finding fails.
REQUIRED = "required"
#: FMI 2.0.4 forbids the importer the call and leaves the FMU's answer open: every finding is a warning.
FORBIDDEN = "importer-forbidden"
#: Not in FMI 2.0.4; the checker's own expectation: a finding is a warning.
BEYOND = "beyond the standard"

_MACHINE = ("4.2.4 table (calling sequence of co-simulation): ", "; 2.1: the environment must guarantee the "
            "calling sequences of 3.2.3 and 4.2.4; 3.2.3: for another sequence the FMU's behaviour is undefined")


def _machine(text: str) -> str:
    return _MACHINE[0] + text + _MACHINE[1]


@dataclass(frozen=True)
class Check:
    id: str
    label: str
    kind: str  # REQUIRED, FORBIDDEN or BEYOND
    basis: str  # the section of FMI 2.0.4 (co-simulation) and what it says


#: In the order they run; labels are what the report prints.
CATALOG = (
    Check("sequence", "FMI 2.0 call sequence", REQUIRED,
          "4.2.4: the state machine defines the supported calling sequences (fmi2Reset allowed in Step Complete "
          "and Terminated); 3.2.3: every implementation must support them; 2.1.3: fmi2Warning is permitted "
          "(the computation can continue), so it is a warning"),
    Check("reset", "fmi2Reset restarts the FMU", REQUIRED,
          "2.1.6 fmi2Reset: the FMU goes into the same state as if fmi2Instantiate had been called, all "
          "variables have their default values"),
    Check("determinism", "determinism (two fresh instances)", REQUIRED,
          "4.1.1: co-simulation is restricted to slaves whose calculated values are time dependent functions: "
          "the same parameters and inputs from the same start give the same values"),
    Check("wrong-dostep-instantiated", "wrong state: fmi2DoStep before initialization", FORBIDDEN,
          _machine("fmi2DoStep only in Step Complete")),
    Check("wrong-dostep-initialization", "wrong state: fmi2DoStep in Initialization Mode", FORBIDDEN,
          _machine("fmi2DoStep only in Step Complete")),
    Check("wrong-enter-twice", "wrong state: fmi2EnterInitializationMode twice", FORBIDDEN,
          _machine("fmi2EnterInitializationMode only in Instantiated")),
    Check("wrong-exit-without-enter",
          "wrong state: fmi2ExitInitializationMode without fmi2EnterInitializationMode", FORBIDDEN,
          _machine("fmi2ExitInitializationMode only in Initialization Mode")),
    Check("wrong-setup-after-init", "wrong state: fmi2SetupExperiment after initialization", FORBIDDEN,
          _machine("fmi2SetupExperiment only in Instantiated (2.1.6: after fmi2Instantiate, before "
                   "fmi2EnterInitializationMode)")),
    Check("wrong-fixed-parameter", "wrong state: fmi2Set* of a fixed parameter after initialization", FORBIDDEN,
          _machine("fmi2Set* in Step Complete only for an input or a tunable parameter (condition 6)")),
    Check("wrong-set-output", "wrong call: fmi2Set* of an output", FORBIDDEN,
          _machine("fmi2Set* in Step Complete only for an input or a tunable parameter (condition 6)")),
    Check("wrong-dostep-terminated", "wrong state: fmi2DoStep after fmi2Terminate", FORBIDDEN,
          _machine("fmi2DoStep only in Step Complete")),
    Check("wrong-negative-step", "wrong call: fmi2DoStep with a negative step size", FORBIDDEN,
          "4.2.2 fmi2DoStep: communicationStepSize must be > 0.0; 4.1.1: the communication step size has to "
          "be greater than zero (an obligation of the master; the FMU's answer is not prescribed)"),
    Check("wrong-value-reference", "wrong call: fmi2Get*/fmi2Set* of a wrong value reference", REQUIRED,
          "2.1.2: a function called with a wrong fmi2ValueReference (for example, setting a constant with "
          "fmi2SetReal) has to return fmi2Error; 2.1.3: after fmi2Error, fmi2Reset must be called (4.2.4: "
          "allowed in the error state)"),
    Check("wrong-past-stop-time", "wrong call: fmi2DoStep past a defined stopTime", REQUIRED,
          "2.1.6 fmi2SetupExperiment: if stopTimeDefined = fmi2True, stopTime is the final value of the "
          "independent variable, and if the environment tries to compute past stopTime the FMU has to return "
          "fmi2Error"),
    Check("state", "fmi2GetFMUstate/fmi2SetFMUstate round trip", REQUIRED,
          "2.1.8: fmi2SetFMUstate makes a copied state the actual FMU state, to continue the simulation from "
          "it; supported if canGetAndSetFMUstate is true (4.3.1)"),
    Check("serialize", "fmi2SerializeFMUstate/fmi2DeSerializeFMUstate into a fresh instance", REQUIRED,
          "2.1.8: a serialized state, deserialized (for example from a file), restarts the simulation at that "
          "state; supported if canGetAndSetFMUstate and canSerializeFMUstate are true (4.3.1)"),
    Check("variable-steps", "variable communication steps", REQUIRED,
          "4.3.1 canHandleVariableCommunicationStepSize; 4.2.2: the slave must integrate until tc + hc. The "
          "deviation bound is the checker's yardstick, not the standard's: exceeding it, or a non-finite output, is "
          "a warning"),
    Check("finite", "finite outputs", BEYOND,
          "not in FMI 2.0.4 (2.2 forbids NAN and INF in the XML files only); 2.1.3: fmi2OK means all well, "
          "so a non-finite output returned with fmi2OK is reported as a warning"),
)
#: The last line of every FMU's report (the parent's own check).
EXIT = Check("exit", "clean process exit", REQUIRED,
             "2.1.5 fmi2FreeInstance disposes of the instance and frees its resources: unloading must not crash")
CHECKS = tuple((c.id, c.label) for c in CATALOG)
BY_ID = {c.id: c for c in CATALOG + (EXIT,)}
LABELS = {c.id: c.label for c in BY_ID.values()}
CHECK_IDS = tuple(c for c, _ in CHECKS)
#: Relative steps of the variable-step run (multiples of h, sum 6 per cycle, every partial sum exact in binary).
VARIABLE_PATTERN = (0.5, 1.5, 0.25, 0.75, 2.0, 1.0)
DEFAULT_STEPS = 20
DEFAULT_RTOL = 1e-6
DEFAULT_TIMEOUT = 300.0


class CheckFailed(Exception):
    """A check's finding (the message says what was expected and what happened); graded by the check's kind."""


class CheckWarning(Exception):
    """A finding that is a warning whatever the check's kind (fmi2Warning from a permitted call, a yardstick)."""


class NotApplicable(Exception):
    """The check does not apply to this FMU (the message says why)."""


def label(check_id: str, fmi_version: str = "2.0") -> str:
    """The check's label for an FMU of that FMI version (an FMI 3.0 FMU is checked with the FMI 3.0 calls)."""
    text = LABELS[check_id]
    if not fmi_version.startswith("3."):
        return text
    if check_id == "wrong-setup-after-init":
        return "wrong state: fmi3EnterConfigurationMode in Step Mode"
    return text.replace("fmi2", "fmi3").replace("FMUstate", "FMUState").replace("DeSerialize", "Deserialize") \
        .replace("FMI 2.0 call", "FMI 3.0 call")


def grade(check_id: str, finding: str, forbidden_call_made: bool) -> str:
    """``fail`` or ``warn`` for a finding of ``check_id``: ``finding`` is ``"finding"`` (CheckFailed),
    ``"warning"`` (CheckWarning) or ``"error"`` (an FMI call failed, the process died or hung)."""
    kind = BY_ID[check_id].kind
    if finding == "warning":
        return "warn"
    if finding == "finding":
        return "fail" if kind == REQUIRED else "warn"
    # an error: in the permitted calls before the forbidden one it fails; after it the behaviour is undefined
    return "warn" if kind == FORBIDDEN and forbidden_call_made else "fail"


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
