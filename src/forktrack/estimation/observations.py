"""Python-level access to the observation models (tests, API): h(x), the full (m, 8) Jacobian
H(x) and the noise R of ranges, IMU and flow. The models themselves — compiled h and compact H,
one module per sensor — are in :mod:`forktrack.estimation.models`; R(α) = [[cos α, sin α],
[−sin α, cos α]] is the paper's rotation (eq. 6), world → body.
"""

from __future__ import annotations

import numpy as np

from forktrack.estimation.models import ObsKind, builtin_aux, flow_from_px4, registry
from forktrack.estimation.models.flow import FLOW_DIM
from forktrack.estimation.models.imu import IMU_DIM

__all__ = [
    "FLOW_DIM",
    "IMU_DIM",
    "ObsKind",
    "eval_model",
    "flow_from_px4",
    "flow_h",
    "flow_jacobian",
    "flow_noise_cov",
    "imu_h",
    "imu_jacobian",
    "imu_noise_cov",
    "range_h",
    "range_jacobian",
    "range_noise_cov",
]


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
    """(h(x), H(x)) of a built-in model, as new arrays."""
    code = int(kind)
    m = {ObsKind.IMU: IMU_DIM, ObsKind.FLOW: FLOW_DIM}.get(code, 0)
    if code == ObsKind.RANGE and anchors_xyz is not None:
        m = np.asarray(anchors_xyz).reshape(-1, 3).shape[0]
    if code == ObsKind.LINEAR and lin_H is not None:
        m = np.asarray(lin_H).shape[0]
    if code not in (ObsKind.RANGE, ObsKind.IMU, ObsKind.FLOW, ObsKind.LINEAR):
        raise ValueError(f"unknown observation kind {kind}")
    aux, consts = builtin_aux(code, m, anchors_xyz, tag_z_m, lever_arm_m, flow_dt_s, lin_H)
    return registry.model(code).h_and_jacobian(x, aux, consts)


def range_h(x: np.ndarray, anchors_xyz: np.ndarray, tag_z_m: float) -> np.ndarray:
    """Ranges [m] from state x to each anchor row of ``anchors_xyz`` (m, 3)."""
    return eval_model(ObsKind.RANGE, x, anchors_xyz=anchors_xyz, tag_z_m=tag_z_m)[0]


def range_jacobian(x: np.ndarray, anchors_xyz: np.ndarray, tag_z_m: float) -> np.ndarray:
    return eval_model(ObsKind.RANGE, x, anchors_xyz=anchors_xyz, tag_z_m=tag_z_m)[1]


def range_noise_cov(sigma_m: float | np.ndarray, m: int) -> np.ndarray:
    """diag(σ²) for m ranges; ``sigma_m`` scalar or per range (m,)."""
    return np.diag(np.broadcast_to(np.asarray(sigma_m, dtype=float), (m,)) ** 2)


def imu_h(x: np.ndarray) -> np.ndarray:
    """(R(θ) a [m/s²], θ [rad], ω [rad/s])."""
    return eval_model(ObsKind.IMU, x)[0]


def imu_jacobian(x: np.ndarray) -> np.ndarray:
    return eval_model(ObsKind.IMU, x)[1]


def imu_noise_cov(accel_sigma_mps2: float, yaw_sigma_rad: float, gyro_sigma_radps: float) -> np.ndarray:
    return np.diag([accel_sigma_mps2**2, accel_sigma_mps2**2, yaw_sigma_rad**2, gyro_sigma_radps**2])


def flow_h(x: np.ndarray, lever_arm_m: tuple[float, float], flow_dt_s: float) -> np.ndarray:
    """(u_x, u_y) mean body-frame velocity of the flow camera [m/s] and ω [rad/s]."""
    return eval_model(ObsKind.FLOW, x, lever_arm_m=lever_arm_m, flow_dt_s=flow_dt_s)[0]


def flow_jacobian(x: np.ndarray, lever_arm_m: tuple[float, float], flow_dt_s: float) -> np.ndarray:
    return eval_model(ObsKind.FLOW, x, lever_arm_m=lever_arm_m, flow_dt_s=flow_dt_s)[1]


def flow_noise_cov(velocity_sigma_mps: float, yaw_rate_sigma_radps: float) -> np.ndarray:
    return np.diag([velocity_sigma_mps**2, velocity_sigma_mps**2, yaw_rate_sigma_radps**2])
