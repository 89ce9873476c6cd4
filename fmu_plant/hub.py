"""Prescribed hub motion theta(t), Omega(t), Omega_dot(t).

The seed says only that the hub spins up "from rest to a constant angular velocity omega during 8
seconds". Profiles (docs/model.md):

- ``smooth`` (default): Omega = omega (t/T - sin(2 pi t/T) / (2 pi)) for t < T, omega after; the profile
  of the rotating-beam literature the seed validates against (Cai et al. 2004). Omega_dot starts and
  ends at zero, so little residual vibration is excited.
- ``ramp``: constant angular acceleration omega/T for t < T; the jumps of Omega_dot at 0 and T excite
  residual vibration.
- ``constant``: Omega = omega from t = 0.
- ``input``: the hub motion is set from outside, piece by piece (``PipeModel.set_inputs``); not handled here.
"""
from __future__ import annotations

import math


def hub_breakpoints(t_spinup: float, profile: str) -> tuple[float, ...]:
    """Times at which Omega_dot jumps; integrators stop there and restart with consistent accelerations."""
    return (0.0, t_spinup) if profile == "ramp" else ()


def hub_motion(t: float, omega: float, t_spinup: float, profile: str = "smooth",
               left: bool = False) -> tuple[float, float, float]:
    """Return (theta, Omega, Omega_dot) at time t (rad, rad/s, rad/s^2). Before t = 0 the hub rests.

    At a jump of Omega_dot (``hub_breakpoints``) the right limit is returned, or the left limit with
    ``left=True`` (what a step that ends there must see).
    """
    if profile == "constant":
        return omega * max(t, 0.0), omega, 0.0
    T = t_spinup
    if t < 0.0 or (left and t == 0.0):
        return 0.0, 0.0, 0.0
    if profile == "smooth":
        if t < T:
            a = 2.0 * math.pi * t / T
            Omega = omega * (t / T - math.sin(a) / (2.0 * math.pi))
            Omega_dot = omega / T * (1.0 - math.cos(a))
            theta = omega * (t * t / (2.0 * T) + (math.cos(a) - 1.0) * T / (4.0 * math.pi**2))
            return theta, Omega, Omega_dot
        return omega * (T / 2.0 + (t - T)), omega, 0.0
    if profile == "ramp":
        if t < T or (left and t == T):
            return omega * t * t / (2.0 * T), omega * t / T, omega / T
        return omega * (T / 2.0 + (t - T)), omega, 0.0
    if profile == "input":
        raise ValueError("spinup_profile 'input' takes the hub motion from PipeModel.set_inputs, not from hub_motion")
    raise ValueError(f"spinup_profile {profile!r} is not accepted; accepted: smooth, ramp, constant, input")
