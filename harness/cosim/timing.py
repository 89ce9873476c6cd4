"""Time-grid checks shared by the co-simulation master and the monolithic reference runner."""
from __future__ import annotations

import math

import numpy as np


def whole_steps(name: str, value: float, step: float, error: type[Exception]) -> int:
    """value / step as an integer >= 1; raise ``error`` naming the value unless it is (close to) a whole
    multiple of the communication step."""
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise error(f"{name} = {value!r} is not accepted; accepted: a finite number > 0 s")
    k = int(round(value / step))
    if k < 1 or abs(k * step - value) > 1e-9 * max(value, step):
        raise error(f"{name} = {value!r} s is not accepted; accepted: a whole multiple of the "
                    f"communication step {step!r} s")
    return k
