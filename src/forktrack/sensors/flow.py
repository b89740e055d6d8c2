"""Optical flow (PX4Flow, mavros_msgs/OpticalFlowRad): truth → :class:`~forktrack.streams.FlowStream`.

The camera sits at lever arm d (body frame [m]) at height h [m], looking down, its x / y axes the
body's. The sensor point moves with body-frame velocity (docs/conventions.md)

    u(t) = R(θ(t)) v(t) + ω(t) (−d_y, d_x)        [m/s]

(v the world velocity of the centre). Over each interval (t_k − Δt, t_k], Δt = 1 / rate_hz, with
end stamps t_k = Δt, 2Δt, …, the integrals are taken with the trapezoidal rule over the truth rows
of the interval (at the simulation step) and reported as

    integrated_x_rad     = −(1/h) ∫ u_y dt + σ_eff z_x
    integrated_y_rad     = +(1/h) ∫ u_x dt + σ_eff z_y
    integrated_xgyro_rad = σ_g Δt z_gx,   integrated_ygyro_rad = σ_g Δt z_gy   (level floor)
    integrated_zgyro_rad = ∫ ω dt + σ_g Δt z_gz
    distance_m           = h + distance_noise_sigma_m z_d
    integration_time_s   = Δt

with z_* ~ N(0, 1). Inverse (what a locator uses): mean u_x = integrated_y_rad · h / Δt, mean
u_y = −integrated_x_rad · h / Δt (:func:`mean_velocity_from_flow`).

Gyro noise: the FlowSensor parameters have none, so the board gyro reuses Gazebo's IMU gyro σ_g =
2e-4 rad/s (``gyro_noise_sigma_radps``) as the error of the interval's mean rate, i.e. σ = σ_g·Δt
[rad] per integral.

Floor quality and failures (a real PX4Flow on a real floor): the floor quality q_f at the
sensor's world position at the interval's end stamp, p = centre + R(θ)ᵀ d, is the last zone of
``params.zones`` containing p (edges inclusive), else ``params.floor_quality``. The reported
quality jitters per frame, q = clip(round(q_f + σ_q z_q), 0, 255) with σ_q = ``quality_sigma``.

- **failure** (q < ``fail_below_quality`` or q = 0): the camera lost track. ``failed_message``
  "zero" reports it as a PX4Flow does (quality 0, zero integrated flows; gyro and sonar still
  report); "none" publishes no message for that frame;
- **outliers** (``fail_below_quality`` ≤ q < ``outlier_below_quality``): block matching locks on
  reflections or repeated texture; a frame is an outlier with probability
  p_out(q) = ``outlier_probability`` · (q_o − q) / (q_o − q_fail) (linear from 0 at the threshold
  q_o to ``outlier_probability`` at the failure threshold), and its flow then carries an extra
  sensor-velocity error N(0, ``outlier_sigma_mps``²) per axis, i.e. Δt/h · that in rad;
- **noise** grows on poorer floors: σ_eff = noise_sigma_rad · 255 / q [rad] (σ_eff =
  noise_sigma_rad at quality 255);
- **lost messages**: each frame is dropped (no message) with probability
  ``message_loss_probability``, anywhere on the floor (serial / USB losses).

Draws: one (K, 6) block of normals for every interval (failed or not), then the quality jitter
(K,), two uniforms (K, 2) for outlier and loss decisions and the outlier normals (K, 2); the
stream of draws does not depend on the floor or the parameters.
"""

from __future__ import annotations

import numpy as np

from ..geometry import body_to_world, world_to_body
from ..scenario import FlowSensor
from ..streams import FlowStream, Truth
from .sampling import decimation, truth_sample_indices

#: σ of the flow board's gyro as a mean rate over an interval [rad/s] (Gazebo's IMU gyro σ).
FLOW_GYRO_NOISE_RADPS = 2e-4
#: Full-scale PX4Flow quality.
MAX_QUALITY = 255


def _cumtrapz(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Cumulative trapezoidal integral C with C[0] = 0, so ∫_{t_i}^{t_j} y dt = C[j] − C[i]."""
    out = np.zeros_like(y, dtype=float)
    np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t), out=out[1:])
    return out


def sensor_velocity_body(truth: Truth, lever_arm_m: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """u = R(θ) v + ω (−d_y, d_x) [m/s], body frame, at every truth row."""
    bvx, bvy = world_to_body(truth.vx_mps, truth.vy_mps, truth.yaw_rad)
    dx, dy = lever_arm_m
    return bvx - truth.omega_radps * dy, bvy + truth.omega_radps * dx


def floor_quality(x_m: np.ndarray, y_m: np.ndarray, params: FlowSensor) -> np.ndarray:
    """Floor quality (int64, 0–255) at world points: the last zone containing the point wins."""
    q = np.full(np.shape(x_m), params.floor_quality, dtype=np.int64)
    for z in params.zones:  # loop over zones (few), vectorised over points
        inside = (x_m >= z.x_min) & (x_m <= z.x_max) & (y_m >= z.y_min) & (y_m <= z.y_max)
        q[inside] = z.quality
    return q


def mean_velocity_from_flow(flow: FlowStream, height_m: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Inverse mapping: mean body velocity (u_x, u_y) [m/s] of the sensor point per interval.

    u_x = integrated_y_rad · h / Δt,  u_y = −integrated_x_rad · h / Δt, with h the reported
    ``distance_m`` unless a known mounting height ``height_m`` is given.
    """
    h = flow.distance_m if height_m is None else height_m
    scale = h / flow.integration_time_s
    return flow.integrated_y_rad * scale, -flow.integrated_x_rad * scale


def _integrals(truth: Truth, lever_arm_m, ends: np.ndarray, s: int):
    """Trapezoidal ∫u_x, ∫u_y, ∫ω over the rows (end − s, end] of each interval."""
    ux, uy = sensor_velocity_body(truth, lever_arm_m)
    t = truth.t_s
    out = []
    for y in (ux, uy, truth.omega_radps):
        c = _cumtrapz(t, y)
        out.append(c[ends] - c[ends - s])
    return out


def simulate_flow(
    truth: Truth,
    params: FlowSensor,
    lever_arm_m: tuple[float, float],
    height_m: float,
    rng: np.random.Generator,
    *,
    step_hz: float,
    gyro_noise_sigma_radps: float = FLOW_GYRO_NOISE_RADPS,
) -> FlowStream:
    """Integrated optical flow at ``params.rate_hz``, stamped at the interval ends (module docstring).

    ``gyro_noise_sigma_radps`` is σ_g of the board gyro (FlowSensor has no such parameter).
    """
    s = decimation(step_hz, params.rate_hz)
    ends = truth_sample_indices(truth, step_hz, params.rate_hz, first_full_interval=True)
    k = ends.shape[0]
    dt = s / step_hz
    z = rng.standard_normal((k, 6))
    z_q = rng.standard_normal(k)
    u = rng.random((k, 2))
    z_out = rng.standard_normal((k, 2))
    int_ux, int_uy, int_w = _integrals(truth, lever_arm_m, ends, s)

    th = truth.yaw_rad[ends]
    ox, oy = body_to_world(np.full(k, lever_arm_m[0]), np.full(k, lever_arm_m[1]), th)
    floor_q = floor_quality(truth.x_m[ends] + ox, truth.y_m[ends] + oy, params)
    quality = np.clip(np.rint(floor_q + params.quality_sigma * z_q), 0, MAX_QUALITY).astype(np.int64)
    failed = (quality < params.fail_below_quality) | (quality <= 0)
    outlier = ~failed & (u[:, 0] < outlier_probability(quality, params))
    sigma_eff = params.noise_sigma_rad * MAX_QUALITY / np.maximum(quality, 1)
    out_rad = np.where(outlier[:, None], params.outlier_sigma_mps * dt / height_m * z_out, 0.0)
    flow_x = np.where(failed, 0.0, -int_uy / height_m + sigma_eff * z[:, 0] + out_rad[:, 0])
    flow_y = np.where(failed, 0.0, int_ux / height_m + sigma_eff * z[:, 1] + out_rad[:, 1])
    sigma_gyro = gyro_noise_sigma_radps * dt

    stream = FlowStream(
        t_s=truth.t_s[ends].astype(float),
        integration_time_s=np.full(k, dt),
        integrated_x_rad=flow_x,
        integrated_y_rad=flow_y,
        integrated_xgyro_rad=sigma_gyro * z[:, 2],
        integrated_ygyro_rad=sigma_gyro * z[:, 3],
        integrated_zgyro_rad=int_w + sigma_gyro * z[:, 4],
        distance_m=height_m + params.distance_noise_sigma_m * z[:, 5],
        quality=np.where(failed, 0, quality).astype(np.int64),
    )
    lost = u[:, 1] < params.message_loss_probability
    if params.failed_message == "none":
        lost |= failed
    return stream.select(np.flatnonzero(~lost)) if lost.any() else stream


def outlier_probability(quality: np.ndarray, params: FlowSensor) -> np.ndarray:
    """p_out(q) = outlier_probability · (q_o − q) / (q_o − q_fail) for q_fail ≤ q < q_o, else 0."""
    q_o, q_f = params.outlier_below_quality, params.fail_below_quality
    if q_o <= q_f:
        return np.zeros(np.shape(quality))
    ramp = np.clip((q_o - np.asarray(quality, float)) / (q_o - q_f), 0.0, 1.0)
    return np.where(np.asarray(quality) < q_o, params.outlier_probability * ramp, 0.0)
