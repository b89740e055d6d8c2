"""Wheel-odometry / truck CAN-bus model: forward speed and yaw rate.

Components (one per available value, so a truck that gives only its speed has m = 1): the signed
forward speed along the heading ``v = vx cos θ + vy sin θ`` [m/s] (aux = 0) and the yaw rate ω
[rad/s], counter-clockwise positive (aux = 1). Compact H on (vx, vy, θ, ω)::

    ∂v/∂vx = cos θ,  ∂v/∂vy = sin θ,  ∂v/∂θ = −vx sin θ + vy cos θ,  ∂ω/∂ω = 1.

R = diag(σ_v², σ_ω²) (``LocatorConfig.odom_speed_sigma_mps``, ``odom_yaw_rate_sigma_radps``).
The wheels are taken at the vehicle centre (no lateral slip, no lever arm).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel, Rows

ODOM_SPEED, ODOM_YAW_RATE = 0, 1  #: aux codes of the two components


@njit(MODEL_SIG, cache=True, error_model="numpy")
def odom_evaluate(x, m, aux, consts, h, H):
    c = math.cos(x[6])
    s = math.sin(x[6])
    for j in range(m):
        for k in range(4):
            H[j, k] = 0.0
        if aux[j, 0] == ODOM_SPEED:
            h[j] = c * x[2] + s * x[3]
            H[j, 0] = c
            H[j, 1] = s
            H[j, 2] = -s * x[2] + c * x[3]
        else:
            h[j] = x[7]
            H[j, 3] = 1.0


ODOM_MODEL = MeasurementModel("odom", odom_evaluate, cols=(2, 3, 6, 7))


def odom_rows(
    t_s: np.ndarray, speed: np.ndarray, yaw_rate: np.ndarray, speed_var: float, yaw_rate_var: float
):
    """Rows of an odometry stream: per stamp the finite components (speed first); stamps with
    neither are dropped. Returns (:class:`Rows`, number of rows dropped)."""
    t_s = np.asarray(t_s, float)
    v = np.asarray(speed, float)
    w = np.asarray(yaw_rate, float)
    ok_v = np.isfinite(v)
    ok_w = np.isfinite(w)
    use = (ok_v | ok_w) & np.isfinite(t_s)
    n_per = ok_v[use].astype(np.int64) + ok_w[use].astype(np.int64)
    bounds = np.concatenate([[0], np.cumsum(n_per)]).astype(np.int64)
    comp = np.stack([np.where(ok_v, ODOM_SPEED, -1), np.where(ok_w, ODOM_YAW_RATE, -1)], axis=1)[use].reshape(
        -1
    )
    vals = np.stack([v, w], axis=1)[use].reshape(-1)
    src = np.repeat(np.flatnonzero(use), 2)
    keep = comp >= 0
    var = np.where(comp[keep] == ODOM_SPEED, speed_var, yaw_rate_var)
    rows = Rows(
        t_s[use],
        bounds,
        np.ascontiguousarray(vals[keep]),
        np.ascontiguousarray(var, float),
        np.ascontiguousarray(comp[keep].astype(float).reshape(-1, 1)),
        src[keep],
    )
    return rows, int(np.count_nonzero(~use))
