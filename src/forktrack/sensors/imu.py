"""IMU: truth → :class:`~forktrack.streams.ImuStream` with Gazebo's Gaussian noise + bias model.

Gazebo's ``GaussianNoiseModel`` (one per axis): when the sensor loads, a bias
b ~ N(bias_mean, bias_sigma) is drawn once and negated with probability 0.5; every sample then
reads y = y_true + b + n with white noise n ~ N(noise_mean, noise_sigma). The defaults of
:class:`~forktrack.scenario.ImuSensor` are the paper's §6.2.2 values (Gazebo's defaults).

True values at the IMU, mounted level at lever arm r_b (body frame [m]) on the vehicle:

- specific force [m/s²], body frame: (ax, ay) = R(θ) a_imu, with the world-frame acceleration of
  the IMU point a_imu = a_c + α ẑ × r + ω ẑ × (ω ẑ × r) = a_c + α (−r_y, r_x) − ω² r, where a_c is
  the centre's acceleration and r = R(θ)ᵀ r_b the lever arm in the world frame; az = +g (a level
  IMU at rest reads +g upwards). This is the quantity of the paper's eq. 7, R(θ)a.
- angular rate [rad/s]: (0, 0, ω).
- yaw [rad]: the IMU's own orientation estimate (sensor_msgs/Imu.orientation), modelled as an
  AHRS yaw with white error and no drift: wrap(θ + N(0, yaw_noise_sigma_rad)).

Noise and bias apply to all three axes of both the accelerometer and the gyro.
Random draws, in order: accel bias (3) and its sign flips (3), gyro bias (3) and flips (3), then
standard normals for all samples (accel (K, 3), gyro (K, 3), yaw (K,)) scaled afterwards, so the
stream of draws does not depend on the noise parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import body_to_world, world_to_body, wrap_angles
from ..scenario import ImuSensor
from ..streams import ImuStream, Truth
from .sampling import truth_sample_indices


@dataclass(frozen=True)
class ImuBias:
    """The constant per-axis biases of one run (truth, for diagnostics): accel [m/s²], gyro [rad/s]."""

    accel_mps2: np.ndarray
    gyro_radps: np.ndarray


def draw_gazebo_bias(mean: float, sigma: float, rng: np.random.Generator, n_axes: int = 3) -> np.ndarray:
    """Gazebo's bias draw per axis: b ~ N(mean, sigma), negated with probability 0.5."""
    b = mean + sigma * rng.standard_normal(n_axes)
    flip = rng.random(n_axes) < 0.5
    return np.where(flip, -b, b)


def true_specific_force(truth: Truth, idx: np.ndarray, lever_arm_m: tuple[float, float]):
    """Body-frame planar specific force (ax, ay) [m/s²] of the IMU point at truth rows ``idx``.

    a_imu = a_c + α (−r_y, r_x) − ω² r with r = R(θ)ᵀ r_b (world), then rotated by R(θ).
    """
    th = truth.yaw_rad[idx]
    w = truth.omega_radps[idx]
    al = truth.alpha_radps2[idx]
    rx, ry = body_to_world(np.full_like(th, lever_arm_m[0]), np.full_like(th, lever_arm_m[1]), th)
    ax = truth.ax_mps2[idx] - al * ry - w * w * rx
    ay = truth.ay_mps2[idx] + al * rx - w * w * ry
    return world_to_body(ax, ay, th)


def simulate_imu(
    truth: Truth,
    params: ImuSensor,
    lever_arm_m: tuple[float, float],
    rng: np.random.Generator,
    *,
    step_hz: float,
) -> tuple[ImuStream, ImuBias]:
    """IMU samples at ``params.rate_hz`` from t = 0 (truth rows 0, s, 2s, …; s = step/rate).

    Returns the stream and the biases drawn for this run (module docstring for the model).
    """
    idx = truth_sample_indices(truth, step_hz, params.rate_hz)
    k = idx.shape[0]
    b_acc = draw_gazebo_bias(params.accel_bias_mean_mps2, params.accel_bias_sigma_mps2, rng)
    b_gyr = draw_gazebo_bias(params.gyro_bias_mean_radps, params.gyro_bias_sigma_radps, rng)
    z_acc = rng.standard_normal((k, 3))
    z_gyr = rng.standard_normal((k, 3))
    z_yaw = rng.standard_normal(k)

    bx, by = true_specific_force(truth, idx, lever_arm_m)
    acc = np.column_stack([bx, by, np.full(k, params.gravity_mps2)])
    acc += b_acc + params.accel_noise_mean_mps2 + params.accel_noise_sigma_mps2 * z_acc
    gyr = np.zeros((k, 3))
    gyr[:, 2] = truth.omega_radps[idx]
    gyr += b_gyr + params.gyro_noise_mean_radps + params.gyro_noise_sigma_radps * z_gyr
    yaw = wrap_angles(truth.yaw_rad[idx] + params.yaw_noise_sigma_rad * z_yaw)

    stream = ImuStream(
        t_s=truth.t_s[idx].astype(float),
        ax_mps2=acc[:, 0].copy(),
        ay_mps2=acc[:, 1].copy(),
        az_mps2=acc[:, 2].copy(),
        wx_radps=gyr[:, 0].copy(),
        wy_radps=gyr[:, 1].copy(),
        wz_radps=gyr[:, 2].copy(),
        yaw_rad=yaw,
    )
    return stream, ImuBias(accel_mps2=b_acc, gyro_radps=b_gyr)
