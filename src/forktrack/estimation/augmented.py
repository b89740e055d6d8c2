"""Priors and read-out of the locator's optional IMU-bias block (layout and dynamics:
:mod:`forktrack.estimation.motion`, measurement: :mod:`forktrack.estimation.models.imu`).

Prior, appended after the paper's 8 states (and the range offset): b_ax, b_ay ~ N(0,
``init_accel_bias_sigma_mps2``²), b_ω ~ N(0, ``init_gyro_bias_sigma_radps``²), δψ ~ N(0, σ_δψ²)
with σ_δψ = ``init_imu_yaw_error_sigma_rad``, uncorrelated. When θ was seeded from the IMU's yaw
ψ₀ (θ₀ = ψ₀ − δψ with ψ₀'s noise σ_yaw), the seed's error is the yaw error: Var θ = σ_yaw² + σ_δψ²
and Cov(θ, δψ) = −σ_δψ² — otherwise the filter would count the IMU's first yaw twice.
"""

from __future__ import annotations

import numpy as np

from forktrack.estimation.motion import (
    IMU_BIAS_AX,
    IMU_BIAS_AY,
    IMU_BIAS_STATES,
    IMU_BIAS_W,
    IMU_YAW_ERROR,
    StateIndex,
    StateLayout,
)

#: names of the IMU-bias block's states, in layout order
IMU_BIAS_NAMES = ("accel_bias_x_mps2", "accel_bias_y_mps2", "gyro_bias_radps", "imu_yaw_error_rad")


def with_imu_bias(x0, P0, cfg, layout: StateLayout, theta_seeded: bool) -> tuple[np.ndarray, np.ndarray]:
    """(x0, P0) extended by the IMU-bias block of ``layout`` (unchanged without it)."""
    if not layout.imu_bias:
        return x0, P0
    n0, b = x0.shape[0], layout.imu_base
    if n0 != b:
        raise ValueError(f"the IMU-bias block starts at {b}, the prior has {n0} states")
    n = b + IMU_BIAS_STATES  # (the anchor-offset block, if any, is appended after this one)
    x = np.zeros(n)
    x[:n0] = x0
    P = np.zeros((n, n))
    P[:n0, :n0] = P0
    var = np.zeros(IMU_BIAS_STATES)
    var[[IMU_BIAS_AX, IMU_BIAS_AY]] = cfg.init_accel_bias_sigma_mps2**2
    var[IMU_BIAS_W] = cfg.init_gyro_bias_sigma_radps**2
    var[IMU_YAW_ERROR] = cfg.init_imu_yaw_error_sigma_rad**2
    P[b:, b:] = np.diag(var)
    if theta_seeded:
        th, e = int(StateIndex.THETA), b + IMU_YAW_ERROR
        P[th, th] += var[IMU_YAW_ERROR]
        P[th, e] = P[e, th] = -var[IMU_YAW_ERROR]
    return x, P


def imu_bias_track(est) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Per output row of an :class:`~forktrack.estimation.locator.Estimate`: the IMU-bias block
    (n, 4) in :data:`IMU_BIAS_NAMES` order and its σ (n, 4) when the run kept its covariances
    (``keep_covariance=True``), or None for a run without the block."""
    layout = est.layout
    if not layout.imu_bias:
        return None
    b = layout.imu_base
    sl = slice(b, b + IMU_BIAS_STATES)
    values = est.state[:, sl].copy()
    if est.P is None:
        return values, None
    sigma = np.sqrt(np.diagonal(est.P[:, sl, sl], axis1=1, axis2=2))
    return values, sigma


def anchor_offset_track(est) -> tuple[np.ndarray, np.ndarray | None] | None:
    """Per output row of an :class:`~forktrack.estimation.locator.Estimate`: the anchor offsets
    o_k (n, K) [m] in the order of the run's anchors (estimation/anchor_offsets.py) and their σ
    (n, K) when the run kept its covariances, or None for a run without the block."""
    layout = est.layout
    if not layout.anchor_offsets:
        return None
    sl = slice(layout.offset_base, layout.offset_base + layout.anchor_offsets)
    values = est.state[:, sl].copy()
    if est.P is None:
        return values, None
    return values, np.sqrt(np.diagonal(est.P[:, sl, sl], axis1=1, axis2=2))
