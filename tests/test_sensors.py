"""Tests of forktrack.sensors: UWB ranging, IMU (Gazebo noise model) and PX4Flow optical flow.

Truth streams are built analytically here (no dependency on the vehicle module), and expected
values are derived by hand in each test's docstring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from forktrack.geometry import wrap_angles
from forktrack.scenario import FloorZone, FlowSensor, ImuSensor
from forktrack.sensors import (
    decimation,
    mean_velocity_from_flow,
    sample_indices,
    simulate_flow,
    simulate_imu,
    simulate_ranges,
)
from forktrack.sensors.sampling import check_truth_step
from forktrack.streams import LinkClass, Truth

STEP_HZ = 200.0
G = 9.8
LOS, SOFT, HARD, OUT = (int(c) for c in LinkClass)

IMU_QUIET = ImuSensor(
    accel_noise_sigma_mps2=0.0,
    accel_bias_mean_mps2=0.0,
    accel_bias_sigma_mps2=0.0,
    gyro_noise_sigma_radps=0.0,
    gyro_bias_mean_radps=0.0,
    gyro_bias_sigma_radps=0.0,
    accel_dynamic_bias_sigma_mps2_rts=0.0,
    gyro_dynamic_bias_sigma_radps_rts=0.0,
    yaw_offset_sigma_rad=0.0,
    yaw_noise_sigma_rad=0.0,
    gravity_mps2=G,
)
#: only the white noise and the constant bias (the pre-dynamic-bias model)
IMU_WHITE = ImuSensor(accel_dynamic_bias_sigma_mps2_rts=0.0, gyro_dynamic_bias_sigma_radps_rts=0.0,
                      yaw_noise_sigma_rad=0.01)  # fmt: skip


def _fs(**kw) -> FlowSensor:
    """A flow sensor without quality jitter and message loss (the deterministic floor model)."""
    return FlowSensor(**{"quality_sigma": 0.0, "message_loss_probability": 0.0, **kw})


FLOW_QUIET = _fs(noise_sigma_rad=0.0, distance_noise_sigma_m=0.0, floor_quality=255)


# ------------------------------------------------------------------------------------------ truth
def _truth(t, **cols) -> Truth:
    z = np.zeros_like(t)
    names = ("x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps", "ax_mps2", "ay_mps2", "v_mps")
    kw = {n: np.asarray(cols.get(n, z), float) * np.ones_like(t) for n in names}
    kw["omega_radps"] = np.asarray(cols.get("omega_radps", z), float) * np.ones_like(t)
    kw["alpha_radps2"] = np.asarray(cols.get("alpha_radps2", z), float) * np.ones_like(t)
    kw["yaw_rad"] = wrap_angles(kw["yaw_rad"])
    return Truth(t_s=t, **kw)


def _times(duration_s: float) -> np.ndarray:
    return np.arange(round(duration_s * STEP_HZ) + 1) / STEP_HZ


def circle_truth(radius: float, w: float, duration_s: float) -> Truth:
    """x = R sin ωt, y = R(1 − cos ωt), θ = ωt: speed v = Rω, centripetal accel Rω² to the left."""
    t = _times(duration_s)
    c, s = np.cos(w * t), np.sin(w * t)
    r = radius
    return _truth(
        t, x_m=r * s, y_m=r * (1 - c), yaw_rad=w * t, vx_mps=r * w * c, vy_mps=r * w * s,
        ax_mps2=-r * w * w * s, ay_mps2=r * w * w * c, v_mps=r * w, omega_radps=w,
    )  # fmt: skip


def line_truth(v: float, heading: float, duration_s: float) -> Truth:
    t = _times(duration_s)
    c, s = math.cos(heading), math.sin(heading)
    return _truth(t, x_m=v * t * c, y_m=v * t * s, yaw_rad=heading, vx_mps=v * c, vy_mps=v * s, v_mps=v)


def spin_truth(w: float, duration_s: float, alpha: float = 0.0, yaw0: float = 0.0) -> Truth:
    """Spin in place: θ = θ0 + ωt + αt²/2, yaw rate ω + αt."""
    t = _times(duration_s)
    return _truth(
        t, yaw_rad=yaw0 + w * t + 0.5 * alpha * t * t, omega_radps=w + alpha * t, alpha_radps2=alpha
    )


def still_truth(duration_s: float, yaw: float = 0.0, x: float = 0.0, y: float = 0.0) -> Truth:
    t = _times(duration_s)
    return _truth(t, x_m=x, y_m=y, yaw_rad=yaw)


def _assert_same(a, b) -> None:
    for name, col in a.columns().items():
        np.testing.assert_array_equal(col, b.columns()[name])


# --------------------------------------------------------------------------------------- sampling
def test_sample_indices_and_decimation():
    assert decimation(200.0, 20.0) == 10
    np.testing.assert_array_equal(sample_indices(25, 200.0, 20.0), [0, 10, 20])
    np.testing.assert_array_equal(sample_indices(25, 200.0, 20.0, first_full_interval=True), [10, 20])
    with pytest.raises(ValueError, match="divide"):
        decimation(200.0, 30.0)


def test_truth_step_is_checked():
    truth = still_truth(1.0)
    check_truth_step(truth, STEP_HZ)
    with pytest.raises(ValueError, match="100"):
        check_truth_step(truth, 100.0)


# -------------------------------------------------------------------------------------------- IMU
def test_imu_noise_free_circle_centre():
    """Circle at v = Rω: body specific force (0, vω, g), gyro (0, 0, ω), yaw = θ; stamps at 100 Hz."""
    r, w = 4.0, 0.5
    truth = circle_truth(r, w, 20.0)
    imu, bias = simulate_imu(truth, IMU_QUIET, (0.0, 0.0), np.random.default_rng(1), step_hz=STEP_HZ)
    n = 20 * 100 + 1
    assert len(imu) == n
    np.testing.assert_allclose(imu.t_s, np.arange(n) / 100.0, atol=1e-12)
    np.testing.assert_allclose(imu.ax_mps2, 0.0, atol=1e-12)
    np.testing.assert_allclose(imu.ay_mps2, r * w * w, atol=1e-12)  # v·ω = 4·0.5·0.5 = 1 m/s²
    np.testing.assert_allclose(imu.az_mps2, G)
    np.testing.assert_allclose(imu.wx_radps, 0.0)
    np.testing.assert_allclose(imu.wy_radps, 0.0)
    np.testing.assert_allclose(imu.wz_radps, w)
    np.testing.assert_allclose(np.exp(1j * imu.yaw_rad), np.exp(1j * w * imu.t_s), atol=1e-12)
    assert np.all(np.abs(imu.yaw_rad) <= math.pi)
    np.testing.assert_array_equal(bias.accel_mps2, 0.0)


def test_imu_lever_arm_centripetal():
    """IMU at r = (rx, 0) on the circle: the point adds ω×(ω×r) = −ω² r, body (−ω² rx, 0):
    (ax, ay) = (−0.25·0.8, 1.0) = (−0.2, 1.0) m/s² for R = 4, ω = 0.5, rx = 0.8."""
    truth = circle_truth(4.0, 0.5, 10.0)
    imu, _ = simulate_imu(truth, IMU_QUIET, (0.8, 0.0), np.random.default_rng(1), step_hz=STEP_HZ)
    np.testing.assert_allclose(imu.ax_mps2, -0.2, atol=1e-12)
    np.testing.assert_allclose(imu.ay_mps2, 1.0, atol=1e-12)


def test_imu_lever_arm_angular_acceleration():
    """Spin-up in place (α = 0.3, ω = αt): at r_b = (rx, 0) body accel = (−ω² rx, α rx);
    at r_b = (0, ry): (−α ry, −ω² ry)."""
    a = 0.3
    truth = spin_truth(0.0, 5.0, alpha=a, yaw0=0.4)
    imu, _ = simulate_imu(truth, IMU_QUIET, (0.5, 0.0), np.random.default_rng(1), step_hz=STEP_HZ)
    w = a * imu.t_s
    np.testing.assert_allclose(imu.ax_mps2, -w * w * 0.5, atol=1e-12)
    np.testing.assert_allclose(imu.ay_mps2, a * 0.5, atol=1e-12)
    imu, _ = simulate_imu(truth, IMU_QUIET, (0.0, 2.0), np.random.default_rng(1), step_hz=STEP_HZ)
    np.testing.assert_allclose(imu.ax_mps2, -a * 2.0, atol=1e-12)
    np.testing.assert_allclose(imu.ay_mps2, -w * w * 2.0, atol=1e-12)


def test_imu_noise_statistics():
    """Stationary, 2000 s at 100 Hz (2e5 samples), no dynamic bias: residual std = configured σ
    (a few %), residual mean = the drawn bias, |bias| ≈ bias_mean within 5 bias σ, yaw error =
    the white yaw noise plus the integrated gyro error (returned in the bias record)."""
    p = IMU_WHITE
    truth = still_truth(2000.0)
    imu, bias = simulate_imu(truth, p, (0.0, 0.0), np.random.default_rng(7), step_hz=STEP_HZ)
    acc = np.column_stack([imu.ax_mps2, imu.ay_mps2, imu.az_mps2 - p.gravity_mps2])
    gyr = np.column_stack([imu.wx_radps, imu.wy_radps, imu.wz_radps])
    n = acc.shape[0]
    for y, b, sig, b_mean, b_sig in (
        (acc, bias.accel_mps2, p.accel_noise_sigma_mps2, p.accel_bias_mean_mps2, p.accel_bias_sigma_mps2),
        (gyr, bias.gyro_radps, p.gyro_noise_sigma_radps, p.gyro_bias_mean_radps, p.gyro_bias_sigma_radps),
    ):
        np.testing.assert_allclose(y.std(axis=0), sig, rtol=0.03)
        np.testing.assert_allclose(y.mean(axis=0), b, atol=5 * sig / n**0.5)
        np.testing.assert_allclose(np.abs(b), b_mean, atol=5 * b_sig)
    drift = np.concatenate([[0.0], np.cumsum(gyr[:-1, 2]) / 100.0])  # Δt Σ_{j<k} (ω_meas − 0)
    white = wrap_angles(imu.yaw_rad - drift)
    assert white.std() == pytest.approx(p.yaw_noise_sigma_rad, rel=0.03)
    np.testing.assert_allclose(wrap_angles(imu.yaw_rad - bias.yaw_error_rad), 0.0, atol=1e-12)


def test_imu_bias_draw_statistics_over_runs():
    """4000 runs: Gazebo's draw b = ±N(µ, σ). The sign is + with probability ½ (binomial 4σ
    band), |b| has mean µ and std σ (µ = 10σ here, so the fold at 0 is negligible): checked to
    4 standard errors (σ/√n for the mean, σ/√(2n) for the std)."""
    from forktrack.sensors.imu import draw_gazebo_bias

    n = 4000
    for mean, sigma in ((0.1, 0.01), (7.5e-6, 8e-7)):
        rng = np.random.default_rng(11)
        b = np.concatenate([draw_gazebo_bias(mean, sigma, rng) for _ in range(n // 3 + 1)])[:n]
        assert abs(np.mean(b > 0) - 0.5) < 4 * 0.5 / n**0.5
        assert abs(np.abs(b).mean() - mean) < 4 * sigma / n**0.5
        assert abs(np.abs(b).std(ddof=1) - sigma) < 4 * sigma / (2 * n) ** 0.5


def test_imu_dynamic_bias_is_the_gauss_markov_process():
    """simulate_imu's accelerometer residual is exactly the dynamic bias it returns (no other
    noise); that bias is :func:`gauss_markov` of the draws in the documented order; and
    gauss_markov is the recursion b_k = φ b_{k−1} + σ_d z_k, b_0 = 0, written out by hand."""
    from forktrack.sensors.imu import gauss_markov

    truth = still_truth(20.0)
    p = IMU_QUIET.model_copy(
        update=dict(accel_dynamic_bias_sigma_mps2_rts=2e-3, accel_dynamic_bias_tau_s=20.0)
    )
    imu, bias = simulate_imu(truth, p, (0.0, 0.0), np.random.default_rng(4), step_hz=STEP_HZ)
    np.testing.assert_allclose(imu.ax_mps2, bias.accel_dynamic_mps2[:, 0], atol=1e-15)
    rng, k = np.random.default_rng(4), len(imu)
    rng.standard_normal(3), rng.random(3), rng.standard_normal(3), rng.random(3)  # biases, flips
    rng.standard_normal((k, 3)), rng.standard_normal((k, 3)), rng.standard_normal(k)  # white
    expect = gauss_markov(rng.standard_normal((k, 3)), 2e-3, 20.0, 0.01)
    np.testing.assert_array_equal(bias.accel_dynamic_mps2, expect)
    z = np.random.default_rng(2).standard_normal((5, 1))
    phi, sd = np.exp(-0.01 / 20.0), 2e-3 * np.sqrt(10.0 * -np.expm1(-0.001))
    by_hand = [0.0]
    for j in range(1, 5):
        by_hand.append(phi * by_hand[-1] + sd * z[j, 0])
    np.testing.assert_allclose(gauss_markov(z, 2e-3, 20.0, 0.01)[:, 0], by_hand, rtol=1e-12)


def test_gauss_markov_variance_and_correlation():
    """2000 independent series × 30 s at 100 Hz: Var b(t) = σ_b² (τ/2)(1 − e^{−2t/τ}) at t = 30 s
    for τ = 5 s (stationary regime) and τ = 1e6 s (≈ random walk σ_b² t); the correlation with
    b(t − 10 s) is e^{−10/τ} √(Var b(t−10) / Var b(t)). 2000 samples: variance SE √(2/2000) ≈ 3.2 %,
    checked to 4 SE."""
    from forktrack.sensors.imu import gauss_markov

    n, dt = 2000, 0.01
    z = np.random.default_rng(9).standard_normal((3001, n))
    t = 3000 * dt
    for tau in (5.0, 1e6):
        b = gauss_markov(z, 2e-3, tau, dt)
        var = 2e-3**2 * tau / 2 * -np.expm1(-2 * t / tau)
        assert np.var(b[-1]) == pytest.approx(var, rel=4 * (2 / n) ** 0.5)
        rho = np.corrcoef(b[-1], b[-1001])[0, 1]
        expect = np.exp(-10.0 / tau) * np.sqrt(-np.expm1(-2 * (t - 10) / tau) / -np.expm1(-2 * t / tau))
        assert rho == pytest.approx(expect, abs=4 * (1 - expect**2) / n**0.5 + 1e-3)


def test_imu_yaw_drifts_by_the_integrated_gyro_bias():
    """A still vehicle: the IMU's yaw error is δψ + b_c t exactly (constant bias only, no noise),
    and in general δψ + Δt Σ_{j<k} e_j of the gyro-z error. Spread over 2000 series at T = 30 s: a
    random-walk gyro bias (τ = 1e6 s) gives σ_b² T³/3 (continuous-time value; the Δt = 0.01 s
    discretisation changes it by < 0.1 %), white gyro noise alone σ_n² Δt T (4 SE of a variance)."""
    from forktrack.sensors.imu import gauss_markov, integrated_yaw_error

    truth = still_truth(60.0)
    p = IMU_QUIET.model_copy(update=dict(gyro_bias_mean_radps=1e-3, gyro_bias_sigma_radps=1e-4,
                                         yaw_offset_sigma_rad=0.02))  # fmt: skip
    imu, bias = simulate_imu(truth, p, (0.0, 0.0), np.random.default_rng(5), step_hz=STEP_HZ)
    np.testing.assert_allclose(imu.yaw_rad, bias.yaw_offset_rad + bias.gyro_radps[2] * imu.t_s, atol=1e-12)
    assert bias.yaw_offset_rad != 0.0
    q = IMU_QUIET.model_copy(update=dict(gyro_dynamic_bias_sigma_radps_rts=1e-4, gyro_noise_sigma_radps=2e-3))
    imu, bias = simulate_imu(truth, q, (0.0, 0.0), np.random.default_rng(6), step_hz=STEP_HZ)
    np.testing.assert_allclose(imu.yaw_rad, integrated_yaw_error(imu.wz_radps, 0.01), atol=1e-12)
    n, T = 2000, 30.0
    z = np.random.default_rng(8).standard_normal((3001, n))
    walk = integrated_yaw_error(gauss_markov(z, 1e-4, 1e6, 0.01), 0.01)[-1]
    assert np.var(walk) == pytest.approx(1e-4**2 * T**3 / 3, rel=4 * (2 / n) ** 0.5)
    white = integrated_yaw_error(2e-3 * z, 0.01)[-1]
    assert np.var(white) == pytest.approx(2e-3**2 * 0.01 * T, rel=4 * (2 / n) ** 0.5)


def test_imu_yaw_wraps_near_pi():
    truth = still_truth(50.0, yaw=math.pi - 0.001)
    imu, bias = simulate_imu(truth, IMU_WHITE, (0.0, 0.0), np.random.default_rng(3), step_hz=STEP_HZ)
    assert np.all((imu.yaw_rad > -math.pi) & (imu.yaw_rad <= math.pi))
    assert np.any(imu.yaw_rad < 0)  # some samples wrapped to just above −π
    err = wrap_angles(imu.yaw_rad - truth.yaw_rad[0] - bias.yaw_error_rad)
    np.testing.assert_allclose(err, 0.0, atol=1e-12)
    assert np.std(bias.yaw_error_rad) > 0.5 * IMU_WHITE.yaw_noise_sigma_rad


# ------------------------------------------------------------------------------------------- flow
def _flow(truth, params=FLOW_QUIET, d=(0.0, 0.0), h=0.5, seed=0, gyro_sigma=None):
    if gyro_sigma is None:
        gyro_sigma = 0.0 if params is FLOW_QUIET else 2e-4
    rng = np.random.default_rng(seed)
    return simulate_flow(truth, params, d, h, rng, step_hz=STEP_HZ, gyro_noise_sigma_radps=gyro_sigma)


def test_flow_straight_line_forward():
    """v = 1.5 m/s along body +x at heading 0.7 rad, Δt = 0.05 s, h = 0.5 m:
    integrated_y = vΔt/h = 0.15 rad, integrated_x = 0; stamps Δt, 2Δt, … (first full interval)."""
    truth = line_truth(1.5, 0.7, 10.0)
    f = _flow(truth, d=(0.0, 1.0))
    assert len(f) == 200
    np.testing.assert_allclose(f.t_s, np.arange(1, 201) * 0.05, atol=1e-12)
    np.testing.assert_allclose(f.integration_time_s, 0.05)
    np.testing.assert_allclose(f.integrated_y_rad, 0.15, atol=1e-12)
    np.testing.assert_allclose(f.integrated_x_rad, 0.0, atol=1e-12)
    np.testing.assert_allclose(f.integrated_zgyro_rad, 0.0, atol=1e-15)
    np.testing.assert_allclose(f.distance_m, 0.5)
    np.testing.assert_array_equal(f.quality, 255)


def test_flow_spin_sign_lever_y():
    """Spin at ω = 0.8 with d = (0, 1): the sensor moves along body −x at ω·1 m/s, so
    integrated_y = −ωΔt/h = −0.08 rad, integrated_x = 0, integrated_zgyro = ωΔt = 0.04 rad."""
    f = _flow(spin_truth(0.8, 5.0), d=(0.0, 1.0))
    np.testing.assert_allclose(f.integrated_y_rad, -0.08, atol=1e-12)
    np.testing.assert_allclose(f.integrated_x_rad, 0.0, atol=1e-12)
    np.testing.assert_allclose(f.integrated_zgyro_rad, 0.04, atol=1e-12)


def test_flow_spin_sign_lever_x():
    """Spin at ω = 0.8 with d = (1, 0): the sensor moves along body +y, so integrated_x =
    −ωΔt/h = −0.08 rad (negative flow about x for motion along +y), integrated_y = 0."""
    f = _flow(spin_truth(0.8, 5.0), d=(1.0, 0.0))
    np.testing.assert_allclose(f.integrated_x_rad, -0.08, atol=1e-12)
    np.testing.assert_allclose(f.integrated_y_rad, 0.0, atol=1e-12)


def test_flow_circle_matches_eq5_to_first_order():
    """Circle at constant (v, ω): R(θ(t))v(t) = (v, 0) and ∫ω(−d_y, d_x)dt = Δt·ω(−d_y, d_x)
    exactly, so the exact mean is u = (v − ω d_y, ω d_x). The paper's eq. 5,
    (v, 0) + (1/Δt)(I − R(ωΔt))d, agrees to O(ωΔt): |difference| ≤ ω·(ωΔt)·|d|."""
    r, w, d, h, dt = 5.0, 0.6, (0.3, 1.0), 0.5, 0.05
    f = _flow(circle_truth(r, w, 10.0), d=d, h=h)
    ux, uy = mean_velocity_from_flow(f, height_m=h)
    v = r * w
    np.testing.assert_allclose(ux, v - w * d[1], atol=1e-9)
    np.testing.assert_allclose(uy, w * d[0], atol=1e-9)
    phi = w * dt
    rot = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    eq5 = np.array([v, 0.0]) + (np.eye(2) - rot) @ np.array(d) / dt
    tol = w * phi * math.hypot(*d)
    assert abs(eq5[0] - ux[0]) < tol and abs(eq5[1] - uy[0]) < tol


def test_flow_round_trip_accelerating():
    """v = a·t, ω = β·t (body velocity (v, 0) at any heading): ∫u over (t0, t1] is
    ((a − β d_y)(t1² − t0²)/2, β d_x (t1² − t0²)/2), exact under the trapezoidal rule (linear
    integrand); the documented inverse returns that divided by Δt."""
    a, b, d, h = 0.4, 0.2, (0.25, -0.9), 0.6
    t = _times(6.0)
    th = 0.3 + 0.5 * b * t * t
    v = a * t
    truth = _truth(t, yaw_rad=th, vx_mps=v * np.cos(th), vy_mps=v * np.sin(th), v_mps=v, omega_radps=b * t)
    f = _flow(truth, d=d, h=h)
    t1 = f.t_s
    t0 = t1 - 0.05
    sq = 0.5 * (t1**2 - t0**2) / 0.05
    ux, uy = mean_velocity_from_flow(f)
    np.testing.assert_allclose(ux, (a - b * d[1]) * sq, atol=1e-12)
    np.testing.assert_allclose(uy, b * d[0] * sq, atol=1e-12)
    np.testing.assert_allclose(f.integrated_zgyro_rad, b * 0.05 * sq, atol=1e-12)


def test_flow_floor_zones():
    """Vehicle still at the origin, θ = π/2, d = (0, 1): the sensor is at world (−1, 0).
    A poor zone there (quality 10 < 50) fails the sensor: quality 0 and zero flow (noise on);
    a later overlapping zone (quality 120) wins; a zone under the centre only does not apply."""
    truth = still_truth(2.0, yaw=math.pi / 2)
    poor = FloorZone(x_min=-1.5, y_min=-0.5, x_max=-0.5, y_max=0.5, quality=10)
    good = FloorZone(x_min=-2.0, y_min=-0.2, x_max=-0.8, y_max=0.2, quality=120)
    centre = FloorZone(x_min=-0.2, y_min=-0.2, x_max=0.2, y_max=0.2, quality=5)
    f = _flow(truth, _fs(zones=[poor]), d=(0.0, 1.0))
    np.testing.assert_array_equal(f.quality, 0)
    np.testing.assert_array_equal(f.integrated_x_rad, 0.0)
    np.testing.assert_array_equal(f.integrated_y_rad, 0.0)
    assert np.all(f.distance_m > 0)
    f = _flow(truth, _fs(zones=[poor, good]), d=(0.0, 1.0))
    np.testing.assert_array_equal(f.quality, 120)
    assert np.all(f.integrated_x_rad != 0.0)
    f = _flow(truth, _fs(zones=[good, poor]), d=(0.0, 1.0))
    np.testing.assert_array_equal(f.quality, 0)
    f = _flow(truth, _fs(zones=[centre], floor_quality=180), d=(0.0, 1.0))
    np.testing.assert_array_equal(f.quality, 180)


def test_flow_noise_std():
    """Still, quality 100: σ_eff = 1e-3·255/100 = 2.55e-3 rad on both flows; distance σ 2 mm;
    board gyro σ = 2e-4 rad/s · 0.05 s = 1e-5 rad (20 000 intervals, within 3 %)."""
    p = _fs(floor_quality=100)
    f = simulate_flow(still_truth(1000.0), p, (0.0, 1.0), 0.5, np.random.default_rng(0), step_hz=STEP_HZ)
    assert f.integrated_x_rad.std() == pytest.approx(2.55e-3, rel=0.03)
    assert f.integrated_y_rad.std() == pytest.approx(2.55e-3, rel=0.03)
    assert abs(f.integrated_x_rad.mean()) < 5 * 2.55e-3 / len(f) ** 0.5
    assert f.distance_m.std() == pytest.approx(0.002, rel=0.03)
    assert f.distance_m.mean() == pytest.approx(0.5, abs=1e-4)
    assert f.integrated_zgyro_rad.std() == pytest.approx(1e-5, rel=0.03)


def test_flow_draws_do_not_depend_on_floor():
    truth = line_truth(1.0, 0.0, 5.0)
    a = _flow(truth, _fs(floor_quality=255), seed=5)
    b = _flow(truth, _fs(floor_quality=51, outlier_probability=0.0), seed=5)
    np.testing.assert_allclose(a.integrated_x_rad * 255 / 51, b.integrated_x_rad, rtol=1e-12)
    np.testing.assert_array_equal(a.distance_m, b.distance_m)
    c = _flow(truth, _fs(floor_quality=255), seed=5)
    _assert_same(a, c)


def test_flow_outliers_on_poor_floor():
    """Still vehicle, no white noise, quality 75 exactly: a frame's flow is nonzero only if it is
    an outlier. p_out = 0.3·(100 − 75)/(100 − 50) = 0.15 (binomial 4σ band over 4000 frames);
    outlier flows have σ = 0.5 m/s · Δt / h = 0.5·0.05/0.5 = 0.05 rad (4 SE of a std). At
    quality 100 (the threshold) there are none."""
    truth = still_truth(200.0)
    f = _flow(truth, _fs(floor_quality=75, noise_sigma_rad=0.0), seed=3)
    n = len(f)
    assert n == 4000
    out = f.integrated_x_rad != 0.0
    np.testing.assert_array_equal(out, f.integrated_y_rad != 0.0)
    assert abs(out.mean() - 0.15) < 4 * (0.15 * 0.85 / n) ** 0.5
    vals = np.concatenate([f.integrated_x_rad[out], f.integrated_y_rad[out]])
    assert vals.std() == pytest.approx(0.05, rel=4 / (2 * vals.size) ** 0.5)
    np.testing.assert_array_equal(f.quality, 75)
    g = _flow(truth, _fs(floor_quality=100, noise_sigma_rad=0.0), seed=3)
    np.testing.assert_array_equal(g.integrated_x_rad, 0.0)


def test_flow_failed_frames_zero_or_missing_and_message_loss():
    """A dark zone (quality 20 < 50) under the camera for x ∈ [1, 2] m of a 1 m/s line along x
    (camera at the centre): "zero" keeps those frames with quality 0 and zero flow, "none" drops
    them (20 of the 100 frames have their end stamp at x ∈ [1, 2]: t ∈ [1, 2] s → 21 stamps
    t = 1.00, 1.05, …, 2.00); random loss p = 0.2 drops 20 % of frames (4σ binomial)."""
    truth = line_truth(1.0, 0.0, 5.0)
    dark = FloorZone(x_min=1.0, y_min=-1.0, x_max=2.0, y_max=1.0, quality=20)
    f = _flow(truth, _fs(zones=[dark]), seed=1)
    failed = (f.t_s >= 1.0 - 1e-9) & (f.t_s <= 2.0 + 1e-9)
    assert len(f) == 100 and failed.sum() == 21
    np.testing.assert_array_equal(f.quality[failed], 0)
    np.testing.assert_array_equal(f.integrated_y_rad[failed], 0.0)
    assert np.all(f.quality[~failed] == 200)
    g = _flow(truth, _fs(zones=[dark], failed_message="none"), seed=1)
    np.testing.assert_allclose(g.t_s, f.t_s[~failed])
    np.testing.assert_array_equal(g.integrated_y_rad, f.integrated_y_rad[~failed])
    long = still_truth(500.0)
    h = _flow(long, _fs(message_loss_probability=0.2), seed=2)
    n = 10000
    assert abs(len(h) / n - 0.8) < 4 * (0.16 / n) ** 0.5


def test_flow_quality_jitter():
    """Per-frame quality = round(q_f + σ_q z): std σ_q (+ rounding, 1/12 in variance) and mean q_f."""
    f = _flow(still_truth(500.0), _fs(floor_quality=150, quality_sigma=12.0), seed=4)
    assert f.quality.mean() == pytest.approx(150, abs=4 * 12 / len(f) ** 0.5)
    assert f.quality.std() == pytest.approx((144 + 1 / 12) ** 0.5, rel=0.03)


# -------------------------------------------------------------------------------------------- UWB
class FakeProfile:
    """Constant curves: offset (0 for NLOS-hard), σ, RSS mean and σ; optional σ = k·d."""

    def __init__(
        self, offset=0.1, sigma=0.05, rss_mean=-80.0, rss_sigma=1.0, min_power=-94.5, sigma_per_m=0.0
    ):
        self.offset, self.sigma, self.sigma_per_m = offset, sigma, sigma_per_m
        self.rss_mean, self.rss_sigma = rss_mean, rss_sigma
        self.min_power_dbm = min_power
        self.max_range_m = 14.0

    def curves(self, link_class, d_m):
        lc, d = np.broadcast_arrays(np.asarray(link_class), np.asarray(d_m, float))
        assert np.all(lc != OUT) and np.all(np.isfinite(d))
        off = np.where(lc == HARD, 0.0, self.offset)
        sig = self.sigma + self.sigma_per_m * d
        return off, sig, np.full(d.shape, self.rss_mean), np.full(d.shape, self.rss_sigma)


def _ranges(lc, path, profile=None, seed=0, ids=(7, 2, 5), first_seq=0):
    lc, path = np.asarray(lc, np.int8), np.asarray(path, float)
    t = np.arange(lc.shape[0]) * 0.1
    prof = profile or FakeProfile()
    return simulate_ranges(t, np.array(ids), lc, path, prof, np.random.default_rng(seed), first_seq=first_seq)


def test_uwb_range_statistics():
    """LOS at L = 5, 7, 9 m: range ~ N(L + 0.1, 0.05), RSS ~ N(−80, 1) over 20 000 cycles."""
    n = 20000
    lc = np.full((n, 3), LOS)
    path = np.tile([5.0, 7.0, 9.0], (n, 1))
    rs = _ranges(lc, path)
    assert len(rs) == 3 * n
    for aid, length in zip((7, 2, 5), (5.0, 7.0, 9.0), strict=True):
        r = rs.range_m[rs.anchor_id == str(aid)]
        assert r.mean() == pytest.approx(length + 0.1, abs=5 * 0.05 / n**0.5)
        assert r.std() == pytest.approx(0.05, rel=0.03)
    assert rs.rss_dbm.mean() == pytest.approx(-80.0, abs=0.02)
    assert rs.rss_dbm.std() == pytest.approx(1.0, rel=0.03)
    np.testing.assert_array_equal(rs.link_class, LOS)


def test_uwb_out_and_beyond_max_range_cut_and_order():
    """Rows ordered by cycle, then by the given anchor order (7, 2, 5), OUT and L > 14 m absent."""
    lc = [[LOS, OUT, SOFT], [HARD, LOS, LOS]]
    path = [[3.0, np.nan, 4.0], [6.0, 14.5, 13.9]]
    rs = _ranges(lc, path)
    np.testing.assert_array_equal(rs.anchor_id, ["7", "5", "7", "5"])
    np.testing.assert_array_equal(rs.seq, [0, 0, 1, 1])
    np.testing.assert_allclose(rs.t_s, [0.0, 0.0, 0.1, 0.1])
    np.testing.assert_array_equal(rs.link_class, [LOS, SOFT, HARD, LOS])


def test_uwb_min_power_cut():
    """RSS mean −120 dBm (σ 1) is far below −94.5: no rows; with no minimum power all rows;
    at a mean equal to the cut about half survive, each with RSS ≥ the cut."""
    lc, path = np.full((200, 3), LOS), np.full((200, 3), 5.0)
    assert len(_ranges(lc, path, FakeProfile(rss_mean=-120.0))) == 0
    assert len(_ranges(lc, path, FakeProfile(rss_mean=-120.0, min_power=None))) == 600
    rs = _ranges(lc, path, FakeProfile(rss_mean=-94.5))
    assert 240 < len(rs) < 360
    assert np.all(rs.rss_dbm >= -94.5)


def test_uwb_seq_shared_and_consumed_by_empty_cycles():
    lc = [[LOS, LOS, LOS], [OUT, OUT, OUT], [LOS, OUT, LOS]]
    path = [[3.0, 4.0, 5.0], [np.nan] * 3, [3.0, np.nan, 5.0]]
    rs = _ranges(lc, path, first_seq=40)
    np.testing.assert_array_equal(rs.seq, [40, 40, 40, 42, 42])
    np.testing.assert_allclose(rs.t_s, [0.0, 0.0, 0.0, 0.2, 0.2])


def test_uwb_nlos_hard_uses_path_length():
    """NLOS-hard: offset 0, so range ~ N(path_m, σ) with the bounce path (8.3 m), not a direct one."""
    n = 5000
    rs = _ranges(np.full((n, 1), HARD), np.full((n, 1), 8.3), ids=(1,))
    assert rs.range_m.mean() == pytest.approx(8.3, abs=5 * 0.05 / n**0.5)


def test_uwb_sigma_evaluated_at_apparent_distance():
    """Offset 1 m, σ(d) = 0.1·d: at L = 4 m, L' = 5 m, so range ~ N(5, 0.5) (not σ(4) = 0.4)."""
    n = 20000
    prof = FakeProfile(offset=1.0, sigma=0.0, sigma_per_m=0.1)
    rs = _ranges(np.full((n, 1), LOS), np.full((n, 1), 4.0), prof, ids=(1,))
    assert rs.range_m.mean() == pytest.approx(5.0, abs=0.02)
    assert rs.range_m.std() == pytest.approx(0.5, rel=0.03)


def test_uwb_ranges_clamped_at_zero():
    """Offset −1 m at L = 0.5 m: L' = max(−0.5, 0) = 0, so ranges are |N(0, σ)| clamped: ≥ 0,
    and about half exactly 0."""
    rs = _ranges(np.full((1000, 1), LOS), np.full((1000, 1), 0.5), FakeProfile(offset=-1.0), ids=(1,))
    assert np.all(rs.range_m >= 0.0)
    assert 400 < np.count_nonzero(rs.range_m == 0.0) < 600


def test_uwb_reproducible_and_independent_of_cuts():
    """Same seed → identical stream; cutting one link (OUT) leaves every other value unchanged."""
    rng = np.random.default_rng(9)
    lc = np.full((50, 3), LOS)
    path = rng.uniform(2.0, 12.0, (50, 3))
    a, b = _ranges(lc, path, seed=3), _ranges(lc, path, seed=3)
    _assert_same(a, b)
    lc2, path2 = lc.copy(), path.copy()
    lc2[10, 1], path2[10, 1] = OUT, np.nan
    c = _ranges(lc2, path2, seed=3)
    keep = ~((a.seq == 10) & (a.anchor_id == "2"))
    assert len(c) == len(a) - 1
    np.testing.assert_array_equal(c.range_m, a.range_m[keep])
    np.testing.assert_array_equal(c.rss_dbm, a.rss_dbm[keep])


def test_uwb_shape_mismatch():
    with pytest.raises(ValueError, match="path_m"):
        simulate_ranges(np.zeros(2), np.array([1, 2]), np.zeros((2, 2), np.int8), np.zeros((2, 3)),
                        FakeProfile(), np.random.default_rng(0))  # fmt: skip
