"""Optical-flow model (paper eq. 5 in its rigid-body limit): ``h = (R(θ) v + ω (−d_y, d_x), ω)``,
at mid-interval.

The PX4Flow reports the mean over its integration interval (t − Δt, t]; eq. 5 evaluated at the
report stamp t lags that mean by half an interval (a·Δt/2 in velocity, α·Δt/2 in yaw rate: above
the flow σ at forklift accelerations). Flow rows are therefore *processed at their mid-interval
stamp* t − Δt/2 (:func:`~forktrack.estimation.models.builtin.prepare_flow`), where the state's
v, θ and ω equal the interval means to first order in Δt — including ω, which a model at t could
not correct (the state has no yaw acceleration).

The lever-arm term. Eq. 5 writes it as (I − R(ωΔt)) d / Δt, the displacement of the camera
between *two frames* Δt apart. A PX4Flow accumulates its flow over many frames (its camera runs
at ~250–400 Hz) into the reported integral over Δt, so what it measures is the mean of the
instantaneous body-frame velocity of the sensor point, R(θ)v + ω ẑ × d = R(θ)v + ω (−d_y, d_x) —
eq. 5's limit for a frame interval → 0. The two-frame form over the whole report interval adds a
spurious (1 − cos ωΔt) d / Δt ≈ ω²Δt d / 2 (0.025 m/s lateral at ω = 1 rad/s, 20 Hz, d = 1 m:
twice the flow σ while turning); on a simulated B run it raised the lateral residual at the true
state from 1.03 σ² to 1.55 σ² in the turns (docs/fidelity.md). The model therefore uses the limit.

The mean body-frame velocity u [m/s] of the flow camera at lever arm d = (consts[0], consts[1])
(body frame [m]) and the yaw rate ω [rad/s]; aux[0, 0] is the row's integration interval Δt [s]
(kept for the interface; the limit does not use it). Compact H on (vx, vy, θ, ω). The measured u
comes from the PX4Flow fields (:func:`flow_from_px4`, docs/conventions.md). R = diag(Var u,
Var u, σ_ω²) per row, Var u from the row's quality (:mod:`.flow_quality`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel

FLOW_DIM = 3


@njit(MODEL_SIG, cache=True, error_model="numpy")
def flow_evaluate(x, m, aux, consts, h, H):
    c = math.cos(x[6])
    s = math.sin(x[6])
    vx = x[2]
    vy = x[3]
    w = x[7]
    dx = consts[0]
    dy = consts[1]
    h[0] = c * vx + s * vy - w * dy
    h[1] = -s * vx + c * vy + w * dx
    h[2] = w
    H[0, 0] = c
    H[0, 1] = s
    H[0, 2] = -s * vx + c * vy
    H[0, 3] = -dy
    H[1, 0] = -s
    H[1, 1] = c
    H[1, 2] = -c * vx - s * vy
    H[1, 3] = dx
    H[2, 0] = 0.0
    H[2, 1] = 0.0
    H[2, 2] = 0.0
    H[2, 3] = 1.0


FLOW_MODEL = MeasurementModel("flow", flow_evaluate, cols=(2, 3, 6, 7), dim=FLOW_DIM)


def flow_from_px4(
    integrated_x_rad: np.ndarray,
    integrated_y_rad: np.ndarray,
    integrated_zgyro_rad: np.ndarray,
    distance_m: np.ndarray,
    integration_time_s: np.ndarray,
) -> np.ndarray:
    """PX4Flow fields → measurement rows (n, 3) of (u_x, u_y, ω) (docs/conventions.md):
    u_x = integrated_y·h/Δt, u_y = −integrated_x·h/Δt, ω = integrated_zgyro/Δt."""
    dt = np.asarray(integration_time_s, dtype=float)
    h = np.asarray(distance_m, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.column_stack(
            [integrated_y_rad * h / dt, -np.asarray(integrated_x_rad) * h / dt, integrated_zgyro_rad / dt]
        )
