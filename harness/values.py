"""Reading numbers that users write (command-line specs, SSP attributes): one rule, each caller's error type."""
from __future__ import annotations

import math


def finite_number(text: str, label: str, error: type[Exception]) -> float:
    """``float(text)`` if it is a finite number, else ``error`` with ``label`` (what and where, e.g.
    ``"grid 'omega=0:x:3': STOP"``), the text and what is accepted."""
    try:
        value = float(text)
    except ValueError:
        raise error(f"{label} {text!r} is not a number") from None
    if not math.isfinite(value):
        raise error(f"{label} {text!r} is not accepted; accepted: a finite number")
    return value
