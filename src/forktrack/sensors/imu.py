"""IMU: truth → :class:`~forktrack.streams.ImuStream` with Gazebo's Gaussian noise + bias model.

Gazebo's ``GaussianNoiseModel`` (one per axis), with the paper's §6.2.2 values as the defaults of
:class:`~forktrack.scenario.ImuSensor`. Every sample k (interval Δt = 1 / rate_hz) reads

    y_k = y_true,k + b_c + b_d,k + n_k,       n_k ~ N(noise_mean, noise_sigma²)   (white)

- **constant (turn-on) bias** b_c: drawn once per run, b_c ~ N(bias_mean, bias_sigma²), negated
  with probability 0.5 (Gazebo's draw);
- **dynamic bias** b_d: Gazebo's first-order Gauss-Markov process (``dynamic_bias_stddev`` σ_b,
  ``dynamic_bias_correlation_time`` τ), starting at b_d,0 = 0:

      b_d,k = φ b_d,k−1 + σ_d z_k,   φ = exp(−Δt/τ),   σ_d² = σ_b² (τ/2) (1 − exp(−2Δt/τ))

  so Var b_d,k = σ_b² (τ/2) (1 − φ^{2k}) → σ_b² τ/2 (stationary); for t ≪ τ it is a random walk
  with Var b_d(t) ≈ σ_b² t, hence σ_b's unit [unit/√s]. (gz-sensors lets the turn-on bias decay
  with the same φ; here it stays constant — the two agree for routes much shorter than τ.)
  σ_b = 0 disables it (Gazebo's default; the paper lists no dynamic bias).

True values at the IMU, mounted level at lever arm r_b (body frame [m]) on the vehicle:

- specific force [m/s²], body frame: (ax, ay) = R(θ) a_imu, with the world-frame acceleration of
  the IMU point a_imu = a_c + α ẑ × r + ω ẑ × (ω ẑ × r) = a_c + α (−r_y, r_x) − ω² r, where a_c is
  the centre's acceleration and r = R(θ)ᵀ r_b the lever arm in the world frame; az = +g (a level
  IMU at rest reads +g upwards). This is the quantity of the paper's eq. 7, R(θ)a.
- angular rate [rad/s]: (0, 0, ω).
- yaw [rad] (sensor_msgs/Imu.orientation): the IMU's attitude filter integrates its own (biased,
  noisy) gyro z from an initial alignment, so its error drifts:

      ψ_k = wrap(θ_k + δψ + Δt Σ_{j<k} e_j + σ_ψ ζ_k),   e_j = b_c + b_d,j + n_j  (gyro z error)

  with a per-run alignment offset δψ ~ N(0, yaw_offset_sigma_rad²) and optional white output
  noise σ_ψ = ``yaw_noise_sigma_rad`` (0 by default: Gazebo adds none). For a constant bias the
  drift is b_c·t; a random-walk bias adds Var = σ_b² t³/3, white gyro noise Var = σ_n² Δt t.

Noise and bias apply to all three axes of both the accelerometer and the gyro.
Random draws, in this order: accel bias (3) and its sign flips (3), gyro bias (3) and flips (3),
standard normals for all samples (accel (K, 3), gyro (K, 3), yaw (K,)), then the dynamic-bias
normals (accel (K, 3), gyro (K, 3)) and the alignment offset (1), all scaled afterwards, so the
stream of draws does not depend on the noise parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..geometry import body_to_world, world_to_body, wrap_angles
from ..scenario import ImuSensor
from ..streams import ImuStream, Truth
from .sampling import truth_sample_indices


@dataclass(frozen=True)
class ImuBias:
    """The biases of one run (truth, for diagnostics and tests).

    ``accel_mps2`` / ``gyro_radps``: constant per-axis biases (3,) [m/s²], [rad/s];
    ``accel_dynamic_mps2`` / ``gyro_dynamic_radps``: the dynamic bias per sample (K, 3);
    ``yaw_offset_rad``: the yaw alignment offset δψ; ``yaw_error_rad``: ψ − θ per sample (K,)
    before wrapping (offset + integrated gyro error + output noise).
    """

    accel_mps2: np.ndarray
    gyro_radps: np.ndarray
    accel_dynamic_mps2: np.ndarray | None = None
    gyro_dynamic_radps: np.ndarray | None = None
    yaw_offset_rad: float = 0.0
    yaw_error_rad: np.ndarray | None = None

    def filter_states(self, k: int) -> np.ndarray:
        """The values the locator's IMU-bias block estimates, at IMU sample ``k``, in its order
        (estimation.motion.IMU_BIAS_*): b_ax, b_ay [m/s²] (constant + dynamic, body x and y),
        b_ω [rad/s] (gyro z, constant + dynamic), δψ = ψ − θ [rad]."""
        return np.array([
            self.accel_mps2[0] + self.accel_dynamic_mps2[k, 0],
            self.accel_mps2[1] + self.accel_dynamic_mps2[k, 1],
            self.gyro_radps[2] + self.gyro_dynamic_radps[k, 2],
            self.yaw_error_rad[k],
        ])  # fmt: skip


def draw_gazebo_bias(mean: float, sigma: float, rng: np.random.Generator, n_axes: int = 3) -> np.ndarray:
    """Gazebo's bias draw per axis: b ~ N(mean, sigma), negated with probability 0.5."""
    b = mean + sigma * rng.standard_normal(n_axes)
    flip = rng.random(n_axes) < 0.5
    return np.where(flip, -b, b)


def gauss_markov(z: np.ndarray, sigma_b: float, tau_s: float, dt_s: float) -> np.ndarray:
    """Gazebo's dynamic bias from standard normals ``z`` (K, ...) along axis 0, b_0 = 0.

    b_k = φ b_{k−1} + σ_d z_k (k ≥ 1) with φ = exp(−Δt/τ), σ_d = σ_b √((τ/2)(1 − exp(−2Δt/τ)));
    a random walk with per-step σ_b √Δt when τ is infinite."""
    out = np.zeros_like(z, dtype=float)
    if sigma_b == 0 or z.shape[0] < 2:
        return out
    if np.isinf(tau_s):
        phi, sigma_d = 1.0, sigma_b * np.sqrt(dt_s)
    else:
        phi = float(np.exp(-dt_s / tau_s))
        sigma_d = sigma_b * float(np.sqrt(-0.5 * tau_s * np.expm1(-2.0 * dt_s / tau_s)))
    drive = np.ascontiguousarray(np.moveaxis(sigma_d * z[1:], 0, -1))  # filter along a contiguous axis
    rows = drive.reshape(-1, drive.shape[-1])
    out[1:] = np.moveaxis(ar1_filter(rows, phi).reshape(drive.shape), -1, 0)
    return out


@njit(cache=True)
def ar1_filter(drive, phi):
    """y_k = drive_k + φ y_{k−1}, y_{−1} = 0, along each row of ``drive`` (R, K): the same
    floating-point operations as scipy.signal.lfilter([1], [1, −φ]), so the same bits, without
    importing scipy.signal (~1 s at start-up)."""
    out = np.empty_like(drive)
    for r in range(drive.shape[0]):
        y = 0.0
        for k in range(drive.shape[1]):
            y = drive[r, k] + phi * y
            out[r, k] = y
    return out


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


def integrated_yaw_error(gyro_z_error_radps: np.ndarray, dt_s: float) -> np.ndarray:
    """Δt Σ_{j<k} e_j along axis 0: the attitude filter's yaw error from integrating the gyro-z
    error (K,) (or (K, n) for n independent series)."""
    out = np.zeros_like(gyro_z_error_radps, dtype=float)
    np.cumsum(gyro_z_error_radps[:-1] * dt_s, axis=0, out=out[1:])
    return out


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
    dt = 1.0 / params.rate_hz
    b_acc = draw_gazebo_bias(params.accel_bias_mean_mps2, params.accel_bias_sigma_mps2, rng)
    b_gyr = draw_gazebo_bias(params.gyro_bias_mean_radps, params.gyro_bias_sigma_radps, rng)
    z_acc = rng.standard_normal((k, 3))
    z_gyr = rng.standard_normal((k, 3))
    z_yaw = rng.standard_normal(k)
    d_acc = gauss_markov(rng.standard_normal((k, 3)), params.accel_dynamic_bias_sigma_mps2_rts,
                         params.accel_dynamic_bias_tau_s, dt)  # fmt: skip
    d_gyr = gauss_markov(rng.standard_normal((k, 3)), params.gyro_dynamic_bias_sigma_radps_rts,
                         params.gyro_dynamic_bias_tau_s, dt)  # fmt: skip
    yaw_offset = params.yaw_offset_sigma_rad * float(rng.standard_normal())

    bx, by = true_specific_force(truth, idx, lever_arm_m)
    acc = np.column_stack([bx, by, np.full(k, params.gravity_mps2)])
    acc += b_acc + d_acc + params.accel_noise_mean_mps2 + params.accel_noise_sigma_mps2 * z_acc
    gyr_err = b_gyr + d_gyr + params.gyro_noise_mean_radps + params.gyro_noise_sigma_radps * z_gyr
    gyr = gyr_err.copy()
    gyr[:, 2] += truth.omega_radps[idx]
    yaw_err = yaw_offset + integrated_yaw_error(gyr_err[:, 2], dt) + params.yaw_noise_sigma_rad * z_yaw
    yaw = wrap_angles(truth.yaw_rad[idx] + yaw_err)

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
    bias = ImuBias(accel_mps2=b_acc, gyro_radps=b_gyr, accel_dynamic_mps2=d_acc, gyro_dynamic_radps=d_gyr,
                   yaw_offset_rad=yaw_offset, yaw_error_rad=yaw_err)  # fmt: skip
    return stream, bias
