"""Sample times of a sensor from a truth stream at the simulation step.

The truth stream has one row per simulation step: row i is at t = i / step_hz [s] (t_0 = 0).
Every sensor rate divides the step rate (the scenario validates it), so a sensor sample is a
truth row and no interpolation is needed: with the decimation s = step_hz / rate_hz the sensor
uses rows 0, s, 2s, … (instantaneous sensors: IMU, UWB cycles) or rows s, 2s, … (integrating
sensors: optical flow, whose stamp is the end of its first full interval [0, s/step_hz]).
"""

from __future__ import annotations

import numpy as np

from ..streams import Truth

_RATIO_TOL = 1e-9
_STEP_TOL = 1e-3  # truth stamps may deviate from i/step_hz by 0.1 % of a step


def decimation(step_hz: float, rate_hz: float) -> int:
    """s = step_hz / rate_hz as an int ≥ 1; ``ValueError`` if the rate does not divide the step."""
    if not (rate_hz > 0 and step_hz > 0):
        raise ValueError(f"rates must be positive (step {step_hz} Hz, sensor {rate_hz} Hz)")
    ratio = step_hz / rate_hz
    s = round(ratio)
    if s < 1 or abs(ratio - s) > _RATIO_TOL * max(1.0, ratio):
        raise ValueError(f"sensor rate {rate_hz} Hz must divide the simulation step rate {step_hz} Hz")
    return int(s)


def sample_indices(
    n_rows: int, step_hz: float, rate_hz: float, *, first_full_interval: bool = False
) -> np.ndarray:
    """Indices of the truth rows a sensor at ``rate_hz`` samples, as an int64 array.

    Rows k·s for k = 0, 1, … (or k = 1, 2, … with ``first_full_interval``) while k·s < n_rows,
    with s = :func:`decimation` (step_hz, rate_hz).
    """
    s = decimation(step_hz, rate_hz)
    start = s if first_full_interval else 0
    return np.arange(start, int(n_rows), s, dtype=np.int64)


def check_truth_step(truth: Truth, step_hz: float) -> None:
    """Raise ``ValueError`` unless truth row i is at t = i / step_hz (within 0.1 % of a step)."""
    t = truth.t_s
    if t.shape[0] == 0:
        return
    dt = 1.0 / step_hz
    expected = np.arange(t.shape[0]) * dt
    if np.max(np.abs(t - expected)) > _STEP_TOL * dt:
        raise ValueError(f"truth stream is not sampled at {step_hz} Hz from t = 0")


def truth_sample_indices(
    truth: Truth, step_hz: float, rate_hz: float, *, first_full_interval: bool = False
) -> np.ndarray:
    """:func:`sample_indices` for a truth stream, after :func:`check_truth_step`."""
    check_truth_step(truth, step_hz)
    return sample_indices(len(truth), step_hz, rate_hz, first_full_interval=first_full_interval)
