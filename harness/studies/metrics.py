"""Control-performance metrics of one run (definitions in docs/harness.md, "Metrics").

- ``*_deflection_rms``: RMS of the whole tip deflection from the end of the spin-up to the end of the run.
- ``*_peak``: largest |tip deflection| over the whole run.
- ``*_reduction_db``: 20 log10(uncontrolled twin / this case) of the RMS (and of the peak); only with a twin.
- ``*_oscillation_rms``: RMS over the whole run of the deflection minus its quasi-static part; the
  quasi-static part is the deflection low-passed without phase shift (4th-order Butterworth, forward and
  backward, cut-off ``quasi_static_cutoff_hz``, default 0.4 Hz, below the pipe's first bending frequency
  and above the spin-up's 1/8 Hz), so the lag during spin-up and the steady Coriolis deflection are
  quasi-static and the free vibration is the oscillation.
- ``settling_time``: the earliest time after which the lateral tip deflection stays within
  ``settling_band`` (default 5 %) of its peak around its final value (mean over the last second).
- ``peak_voltage``/``rms_voltage``: max |v_a| and RMS over all channels and the whole run, with ``v_max``.
- ``lateral_decay_time`` (only for a scenario with a ``disturbance_time`` t_d, e.g. a tip force pulse or a hub
  speed step): the 1/e decay time of the lateral oscillation (deflection minus its quasi-static part) after the
  disturbance, ``decay_time`` below; inf when the oscillation is not down to 1/e before the run ends.

Decay time (``decay_time``): the crests of |y| for t >= t_d (local maxima of |y| sampled, y the oscillation),
reduced to their running maximum from the end (the envelope: the largest crest still to come); from the
largest crest A0 at t0, the time at which that envelope falls to A0 / e, interpolated linearly in log amplitude
between the two crests around it, minus t0. For y = A exp(-(t - t_d) / tau) sin(w t + phi) every crest is the
envelope times the same factor, so the result is tau (to the sampling; ``tests/test_harness_metrics.py``).

Stability of a run (``stability``; columns of ``pipe-cosim sweep``, not of metrics.json):

- ``oscillation_growth_rate`` (1/s): of the lateral oscillation (deflection minus quasi-static part) after
  the spin-up, ln(RMS over the last third / RMS over the first third) / (time between the thirds' centres):
  the exponent sigma of an oscillation growing or decaying like exp(sigma t); nan when less than
  ``STABILITY_MIN_WINDOW`` s follow the spin-up, or the oscillation is below ``STABILITY_FLOOR`` of the
  peak deflection (nothing left to grow or decay).
- ``stable``: the growth rate is at most ``STABLE_GROWTH`` (an oscillation bounded to within 5 % per second:
  decaying, steady or a saturated limit cycle); None where the growth rate is nan.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import butter, sosfiltfilt

KEYS = ("lateral_deflection_rms", "lateral_deflection_reduction_db", "lateral_peak", "lateral_peak_reduction_db",
        "lateral_oscillation_rms", "axial_deflection_rms", "axial_deflection_reduction_db", "axial_peak",
        "axial_oscillation_rms", "settling_time", "peak_voltage", "rms_voltage", "v_max")
TWIN_KEYS = ("lateral_deflection_reduction_db", "lateral_peak_reduction_db", "axial_deflection_reduction_db")


DISTURBANCE_KEYS = ("lateral_decay_time",)  # metrics.json keys of a scenario with a disturbance_time

STABILITY_KEYS = ("oscillation_growth_rate", "stable")
STABILITY_MIN_WINDOW = 2.0  # s after the spin-up
STABILITY_FLOOR = 1e-9  # of the peak |tip_lateral|
STABLE_GROWTH = 0.05  # 1/s


def quasi_static(time: np.ndarray, x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """Zero-phase low-pass of x (4th-order Butterworth, filtered forward and backward)."""
    if len(x) < 16:
        return np.full_like(x, x.mean() if len(x) else 0.0)
    dt = float(np.median(np.diff(time)))
    nyquist = 0.5 / dt
    if cutoff_hz >= nyquist:
        return x.copy()
    sos = butter(4, cutoff_hz, fs=1.0 / dt, output="sos")
    padlen = min(len(x) - 1, int(3.0 / (cutoff_hz * dt)))
    return sosfiltfilt(sos, x, padtype="odd", padlen=padlen)


def rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def reduction_db(uncontrolled: float, controlled: float) -> float | None:
    if not (uncontrolled > 0 and math.isfinite(uncontrolled)):
        return None
    if controlled <= 0:
        return math.inf
    return 20.0 * math.log10(uncontrolled / controlled)


def settling_time(time, x, band: float, final_window: float = 1.0) -> float:
    x = np.asarray(x, float)
    peak = float(np.abs(x).max()) if x.size else 0.0
    if peak == 0.0:
        return float(time[0]) if len(time) else 0.0
    final = float(x[time >= time[-1] - final_window].mean())
    outside = np.flatnonzero(np.abs(x - final) > band * peak)
    if outside.size == 0:
        return float(time[0])
    k = outside[-1] + 1
    return float(time[min(k, len(time) - 1)])


def voltage_columns(series: dict) -> list[str]:
    return sorted(k for k in series if k.startswith("v_a["))


def deflection_metrics(series: dict, spinup_end: float, cutoff_hz: float) -> dict:
    t = series["time"]
    after = t >= spinup_end - 1e-12
    if not after.any():
        after = np.ones_like(t, dtype=bool)
    out = {}
    for which, col in (("lateral", "tip_lateral"), ("axial", "tip_axial")):
        x = series[col]
        out[f"{which}_deflection_rms"] = rms(x[after])
        out[f"{which}_peak"] = float(np.abs(x).max())
        out[f"{which}_oscillation_rms"] = rms(x - quasi_static(t, x, cutoff_hz))
    return out


def decay_time(time, y, t_start: float) -> float:
    """1/e decay time (s) of the oscillation y after ``t_start`` (module docstring); nan without two crests,
    inf when the envelope does not fall to 1/e of its largest crest before the end."""
    time, y = np.asarray(time, float), np.abs(np.asarray(y, float))
    keep = time >= t_start - 1e-12
    t, a = time[keep], y[keep]
    if t.size < 3:
        return math.nan
    k = np.flatnonzero((a[1:-1] >= a[:-2]) & (a[1:-1] > a[2:])) + 1  # crests of |y|
    if k.size < 2:
        return math.nan
    tc, ac = t[k], a[k]
    i0 = int(np.argmax(ac))
    tc, ac = tc[i0:], np.maximum.accumulate(ac[i0:][::-1])[::-1]  # envelope: the largest crest still to come
    target = ac[0] / math.e
    below = np.flatnonzero(ac <= target)
    if ac[0] <= 0.0 or below.size == 0:
        return math.inf
    j = int(below[0])
    la, lb, lt = math.log(ac[j - 1]), math.log(ac[j]), math.log(target)
    tj = tc[j - 1] + (tc[j] - tc[j - 1]) * ((la - lt) / (la - lb) if la > lb else 1.0)
    return float(tj - tc[0])


def lateral_decay_time(series: dict, t_disturbance: float, cutoff_hz: float) -> float:
    """``decay_time`` of the lateral tip oscillation (deflection minus its quasi-static part) after t_d."""
    t, x = series["time"], series["tip_lateral"]
    return decay_time(t, x - quasi_static(t, x, cutoff_hz), t_disturbance)


def compute(series: dict, v_max: float, spinup_end: float, cutoff_hz: float = 0.4, band: float = 0.05,
            twin: dict | None = None, disturbance_time: float | None = None) -> dict:
    """The metrics.json dict of one run (``twin``: the uncontrolled twin's series, or None; with
    ``disturbance_time`` also the decay time of the oscillation after it)."""
    m = deflection_metrics(series, spinup_end, cutoff_hz)
    volts = np.concatenate([np.abs(series[c]) for c in voltage_columns(series)]) if voltage_columns(series) \
        else np.zeros(1)
    out = {
        "lateral_deflection_rms": m["lateral_deflection_rms"],
        "lateral_peak": m["lateral_peak"],
        "lateral_oscillation_rms": m["lateral_oscillation_rms"],
        "axial_deflection_rms": m["axial_deflection_rms"],
        "axial_peak": m["axial_peak"],
        "axial_oscillation_rms": m["axial_oscillation_rms"],
        "settling_time": settling_time(series["time"], series["tip_lateral"], band),
        "peak_voltage": float(volts.max()),
        "rms_voltage": rms(volts),
        "v_max": float(v_max),
    }
    if twin is not None:
        u = deflection_metrics(twin, spinup_end, cutoff_hz)
        out["lateral_deflection_reduction_db"] = reduction_db(u["lateral_deflection_rms"], m["lateral_deflection_rms"])
        out["lateral_peak_reduction_db"] = reduction_db(u["lateral_peak"], m["lateral_peak"])
        out["axial_deflection_reduction_db"] = reduction_db(u["axial_deflection_rms"], m["axial_deflection_rms"])
    out = {k: out[k] for k in KEYS if k in out}
    if disturbance_time is not None:
        out["lateral_decay_time"] = lateral_decay_time(series, disturbance_time, cutoff_hz)
    return out


def oscillation_growth_rate(time, x, spinup_end: float, cutoff_hz: float) -> float:
    """Growth rate (1/s) of the oscillatory part of x after the spin-up (module docstring); nan if undefined."""
    time, x = np.asarray(time, float), np.asarray(x, float)
    osc = x - quasi_static(time, x, cutoff_hz)
    after = time >= spinup_end - 1e-12
    t, y = time[after], osc[after]
    if t.size < 6 or t[-1] - t[0] < STABILITY_MIN_WINDOW:
        return math.nan
    third = (t[-1] - t[0]) / 3.0
    first, last = t <= t[0] + third, t >= t[-1] - third
    r_first, r_last = rms(y[first]), rms(y[last])
    peak = float(np.abs(x).max())
    if not (r_first > STABILITY_FLOOR * peak and r_last > STABILITY_FLOOR * peak):
        return math.nan
    centres = float(np.mean(t[last]) - np.mean(t[first]))
    return math.log(r_last / r_first) / centres


def stability(series: dict, spinup_end: float, cutoff_hz: float = 0.4) -> dict:
    """{"oscillation_growth_rate": sigma (1/s), "stable": bool or None} of one run's lateral tip deflection."""
    g = oscillation_growth_rate(series["time"], series["tip_lateral"], spinup_end, cutoff_hz)
    return {"oscillation_growth_rate": g, "stable": None if math.isnan(g) else bool(g <= STABLE_GROWTH)}
