"""The harness's error types: one base class, one subclass per kind of failure a user can act on."""
from __future__ import annotations

STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class HarnessError(RuntimeError):
    """A problem of the co-simulation set-up or run; the message says what and where."""


class ConnectionMismatchError(HarnessError):
    """The FMUs' ports do not fit together (unmatched inputs/outputs, type mismatch, ambiguity)."""


class ScenarioError(HarnessError):
    """A scenario, a scenarios file or a command-line value is not accepted."""


class FMUCallError(HarnessError):
    """An FMI call returned a status other than fmi2OK / fmi3OK (or the instantiation failed).

    Names the FMU instance, the FMI call and the simulation time, and carries the FMU's log messages.
    """

    def __init__(self, instance: str, call: str, time: float | None, status: int | None, messages=()):
        self.instance, self.call, self.time, self.status = instance, call, time, status
        self.messages = list(messages)
        label = STATUS_NAMES[status] if status is not None and 0 <= status < len(STATUS_NAMES) else str(status)
        when = "before the first step" if time is None else f"at t = {time:.6g} s"
        prefix = "fmi3" if call.startswith("fmi3") else "fmi2"  # the status type of the call's FMI version
        text = f"FMU '{instance}': {call} returned {prefix}{label} {when}"
        if self.messages:
            text += "\n  FMU log:\n" + "\n".join(f"    {m}" for m in self.messages)
        else:
            text += " (the FMU logged no message)"
        super().__init__(text)

    def __reduce__(self):  # picklable across worker processes (pipe-cosim run --jobs)
        return (type(self), (self.instance, self.call, self.time, self.status, self.messages))
