"""Observation models of the locator: h(x), analytic Jacobian H(x) and noise R, side by side.

Symbols (see :mod:`forktrack.estimation.motion` for x, P): ``y`` a measurement vector (m,),
``h(x)`` its predicted value, ``H = ∂h/∂x`` the (m, 8) Jacobian, ``R`` the (diagonal) measurement
noise covariance (the paper's ``Cm,j``), given here as its diagonal of variances ``r_var`` (m,).

R(α) = [[cos α, sin α], [−sin α, cos α]] is the paper's rotation (eq. 6), world → body.

- **ranges** (eq. 4, :data:`ObsKind.RANGE`): ``h_l = ‖(x, y, z̄) − b_l‖`` with the tag height z̄,
  one row per anchor b_l observed in the cycle; ``R = diag(σ_l²)``.
- **IMU** (eq. 7, :data:`ObsKind.IMU`): ``h = (R(θ) a, θ, ω)`` with a = (ax, ay): body-frame
  specific force [m/s²] (the IMU sits at the vehicle centre, planar motion), the IMU's own yaw
  [rad] and the gyro z rate [rad/s]. The θ residual is wrapped to (−π, π].
- **flow** (eq. 5, :data:`ObsKind.FLOW`): ``h = (R(θ) v + (I − R(ωΔt)) d / Δt, ω)`` — the mean
  body-frame velocity of the flow camera at lever arm d (body frame) over its integration interval
  Δt, and the yaw rate. To first order ``(I − R(ωΔt)) d / Δt = ω (−d_y, d_x) = ω × d``, the rigid-
  body term. The measured u comes from the PX4Flow fields (docs/conventions.md).
- **linear** (:data:`ObsKind.LINEAR`): ``h = H x`` for a given (m, 8) matrix (tests, external
  position fixes).

The ``*_eval`` kernels are numba-compiled, write into preallocated ``h`` and ``H`` and allocate
nothing; they store H compactly, only the columns the model depends on (:func:`obs_cols`).
:func:`obs_eval` dispatches on the kind. The plain functions at the end (``range_h``,
``range_jacobian``, ``range_noise_cov``, …) wrap them for Python callers and tests and return
the full (m, 8) H.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import njit

from forktrack.estimation.motion import N_STATE, wrap_angle

IMU_DIM = 4
FLOW_DIM = 3


class ObsKind(IntEnum):
    """Observation model codes (also the locator's sensor codes: lower codes first on ties)."""

    RANGE = 0
    IMU = 1
    FLOW = 2
    LINEAR = 3


#: state columns on which each model's h depends (the nonzero columns of H), by ObsKind code.
RANGE_COLS = (0, 1)
IMU_COLS = (4, 5, 6, 7)
FLOW_COLS = (2, 3, 6, 7)


@njit(cache=True, error_model="numpy", inline="always")
def obs_cols(kind, cols):
    """Write the state columns H depends on into ``cols``; return their number nc. The kernels
    store H compactly: ``H[j, c]`` is ∂h_j/∂x[cols[c]] (c < nc)."""
    if kind == 0:
        cols[0], cols[1] = 0, 1
        return 2
    if kind == 1 or kind == 2:
        base = 4 if kind == 1 else 2
        cols[0], cols[1], cols[2], cols[3] = base, base + 1, 6, 7
        return 4
    for k in range(N_STATE):
        cols[k] = k
    return N_STATE


@njit(cache=True, error_model="numpy", inline="always")
def range_eval(x, m, anchors, rows, tag_z, h, H):
    """Ranges to anchors ``anchors[rows[l]]`` (l < m): h (m,), compact H (m, 2) on (x, y)."""
    for j in range(m):
        b = rows[j]
        dx = x[0] - anchors[b, 0]
        dy = x[1] - anchors[b, 1]
        dz = tag_z - anchors[b, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        h[j] = d
        if d > 1e-12:
            H[j, 0] = dx / d
            H[j, 1] = dy / d
        else:
            H[j, 0] = 0.0
            H[j, 1] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def imu_eval(x, h, H):
    """IMU (R(θ) a, θ, ω): h (4,), compact H (4, 4) on (ax, ay, θ, ω)."""
    c = math.cos(x[6])
    s = math.sin(x[6])
    ax = x[4]
    ay = x[5]
    h[0] = c * ax + s * ay
    h[1] = -s * ax + c * ay
    h[2] = x[6]
    h[3] = x[7]
    for j in range(IMU_DIM):
        for k in range(4):
            H[j, k] = 0.0
    H[0, 0] = c
    H[0, 1] = s
    H[0, 2] = -s * ax + c * ay
    H[1, 0] = -s
    H[1, 1] = c
    H[1, 2] = -c * ax - s * ay
    H[2, 2] = 1.0
    H[3, 3] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def flow_eval(x, lever, flow_dt, h, H):
    """Flow (R(θ) v + (I − R(ωΔt)) d / Δt, ω): h (3,), compact H (3, 4) on (vx, vy, θ, ω)."""
    c = math.cos(x[6])
    s = math.sin(x[6])
    vx = x[2]
    vy = x[3]
    alpha = x[7] * flow_dt
    ca = math.cos(alpha)
    sa = math.sin(alpha)
    dx = lever[0]
    dy = lever[1]
    h[0] = c * vx + s * vy + ((1.0 - ca) * dx - sa * dy) / flow_dt
    h[1] = -s * vx + c * vy + (sa * dx + (1.0 - ca) * dy) / flow_dt
    h[2] = x[7]
    H[0, 0] = c
    H[0, 1] = s
    H[0, 2] = -s * vx + c * vy
    H[0, 3] = sa * dx - ca * dy
    H[1, 0] = -s
    H[1, 1] = c
    H[1, 2] = -c * vx - s * vy
    H[1, 3] = ca * dx + sa * dy
    H[2, 0] = 0.0
    H[2, 1] = 0.0
    H[2, 2] = 0.0
    H[2, 3] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def linear_eval(x, m, lin_H, h, H):
    """Linear h = H x with the given (m, 8) matrix (compact H = the full H)."""
    for j in range(m):
        acc = 0.0
        for k in range(N_STATE):
            H[j, k] = lin_H[j, k]
            acc += lin_H[j, k] * x[k]
        h[j] = acc


@njit(cache=True, error_model="numpy", inline="always")
def obs_eval(kind, x, m, anchors, rows, tag_z, lever, flow_dt, lin_H, h, H):
    """Dispatch to the model of ``kind`` (an :class:`ObsKind` code); H in the compact layout."""
    if kind == 0:
        range_eval(x, m, anchors, rows, tag_z, h, H)
    elif kind == 1:
        imu_eval(x, h, H)
    elif kind == 2:
        flow_eval(x, lever, flow_dt, h, H)
    else:
        linear_eval(x, m, lin_H, h, H)


@njit(cache=True, error_model="numpy", inline="always")
def residual(kind, j, v):
    """Residual component j of ``y − h``; the IMU heading (j = 2) is wrapped to (−π, π]."""
    if kind == 1 and j == 2:
        return wrap_angle(v)
    return v


# ---------------------------------------------------------------- Python-level models (tests, API)


def range_h(x: np.ndarray, anchors_xyz: np.ndarray, tag_z_m: float) -> np.ndarray:
    """Ranges [m] from state x to each anchor row of ``anchors_xyz`` (m, 3)."""
    return _eval(ObsKind.RANGE, x, anchors_xyz=anchors_xyz, tag_z_m=tag_z_m)[0]


def range_jacobian(x: np.ndarray, anchors_xyz: np.ndarray, tag_z_m: float) -> np.ndarray:
    return _eval(ObsKind.RANGE, x, anchors_xyz=anchors_xyz, tag_z_m=tag_z_m)[1]


def range_noise_cov(sigma_m: float | np.ndarray, m: int) -> np.ndarray:
    """diag(σ²) for m ranges; ``sigma_m`` scalar or per range (m,)."""
    return np.diag(np.broadcast_to(np.asarray(sigma_m, dtype=float), (m,)) ** 2)


def imu_h(x: np.ndarray) -> np.ndarray:
    """(R(θ) a [m/s²], θ [rad], ω [rad/s])."""
    return _eval(ObsKind.IMU, x)[0]


def imu_jacobian(x: np.ndarray) -> np.ndarray:
    return _eval(ObsKind.IMU, x)[1]


def imu_noise_cov(accel_sigma_mps2: float, yaw_sigma_rad: float, gyro_sigma_radps: float) -> np.ndarray:
    return np.diag([accel_sigma_mps2**2, accel_sigma_mps2**2, yaw_sigma_rad**2, gyro_sigma_radps**2])


def flow_h(x: np.ndarray, lever_arm_m: tuple[float, float], flow_dt_s: float) -> np.ndarray:
    """(u_x, u_y) mean body-frame velocity of the flow camera [m/s] and ω [rad/s]."""
    return _eval(ObsKind.FLOW, x, lever_arm_m=lever_arm_m, flow_dt_s=flow_dt_s)[0]


def flow_jacobian(x: np.ndarray, lever_arm_m: tuple[float, float], flow_dt_s: float) -> np.ndarray:
    return _eval(ObsKind.FLOW, x, lever_arm_m=lever_arm_m, flow_dt_s=flow_dt_s)[1]


def flow_noise_cov(velocity_sigma_mps: float, yaw_rate_sigma_radps: float) -> np.ndarray:
    return np.diag([velocity_sigma_mps**2, velocity_sigma_mps**2, yaw_rate_sigma_radps**2])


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


def eval_model(
    kind: ObsKind | int,
    x: np.ndarray,
    *,
    anchors_xyz: np.ndarray | None = None,
    tag_z_m: float = 1.5,
    lever_arm_m: tuple[float, float] = (0.0, 1.0),
    flow_dt_s: float = 0.1,
    lin_H: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(h(x), H(x)) of any model, as new arrays."""
    return _eval(
        kind, x, anchors_xyz=anchors_xyz, tag_z_m=tag_z_m, lever_arm_m=lever_arm_m, flow_dt_s=flow_dt_s,
        lin_H=lin_H,
    )  # fmt: skip


def model_args(kind, anchors_xyz=None, tag_z_m=1.5, lever_arm_m=(0.0, 1.0), flow_dt_s=0.1, lin_H=None):
    """Normalised kernel arguments ``(m, anchors, rows, tag_z, lever, flow_dt, lin_H)``."""
    kind = int(kind)
    anchors = np.zeros((1, 3)) if anchors_xyz is None else np.ascontiguousarray(anchors_xyz, dtype=float)
    lin = np.zeros((1, N_STATE)) if lin_H is None else np.ascontiguousarray(lin_H, dtype=float)
    if kind == ObsKind.RANGE:
        if anchors_xyz is None:
            raise ValueError("range model needs anchors_xyz")
        m = anchors.shape[0]
    elif kind == ObsKind.IMU:
        m = IMU_DIM
    elif kind == ObsKind.FLOW:
        if not flow_dt_s > 0:
            raise ValueError(f"flow_dt_s must be > 0, got {flow_dt_s}")
        m = FLOW_DIM
    elif kind == ObsKind.LINEAR:
        if lin_H is None or lin.ndim != 2 or lin.shape[1] != N_STATE:
            raise ValueError("linear model needs lin_H of shape (m, 8)")
        m = lin.shape[0]
    else:
        raise ValueError(f"unknown observation kind {kind}")
    rows = np.arange(anchors.shape[0], dtype=np.int64)
    lever = np.asarray(lever_arm_m, dtype=float).reshape(2)
    return m, anchors, rows, float(tag_z_m), lever, float(flow_dt_s), lin


def _eval(kind, x, **kw) -> tuple[np.ndarray, np.ndarray]:
    m, anchors, rows, tag_z, lever, flow_dt, lin = model_args(kind, **kw)
    h = np.zeros(m)
    Hc = np.zeros((m, N_STATE))
    obs_eval(int(kind), np.asarray(x, dtype=float), m, anchors, rows, tag_z, lever, flow_dt, lin, h, Hc)
    cols = np.zeros(N_STATE, dtype=np.int64)
    nc = obs_cols(int(kind), cols)
    H = np.zeros((m, N_STATE))
    H[:, cols[:nc]] = Hc[:, :nc]
    return h, H
