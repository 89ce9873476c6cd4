"""The plant layer's error types: one base class, messages a user can act on."""
from __future__ import annotations


class PlantError(Exception):
    """Base class of every error raised by the plant model."""


class ParameterError(PlantError, ValueError):
    """A parameter value outside its accepted range; names the parameter, the value and the range."""

    def __init__(self, name: str, value, accepted: str):
        self.name = name
        self.value = value
        self.accepted = accepted
        super().__init__(f"parameter {name!r} = {value!r} is not accepted; accepted: {accepted}")


class InputError(PlantError, ValueError):
    """A run-time input (voltage, step size, state) that is not acceptable."""


class DivergenceError(PlantError, RuntimeError):
    """The integration diverged: non-finite state or a deflection larger than the pipe."""
