"""Locator configurations as data: which sensors, which robust strategy, which noise levels.

A configuration name is ``<sensors>[+<strategy>…]``: ``uwb`` followed by any registered sensor
tokens (``imu``, ``flow``, ``odom``, or one registered from outside, :mod:`.models.registry`),
each at most once, then robust-strategy tokens (:data:`~forktrack.estimation.robust.ROBUST_STRATEGIES`,
combinable: ``uwb+gate+cauchy``). :func:`parse_config` is the one parser; :data:`SENSOR_CONFIGS`
lists the documented sensor sets (campaign defaults, CLI help). :class:`LocatorConfig` holds
every numeric parameter (defaults and their reasons in docs/fidelity.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from forktrack.errors import ForktrackError
from forktrack.estimation.models import registry
from forktrack.estimation.robust import ROBUST_STRATEGIES, RobustConfig, RobustStrategy, combine_strategies

#: documented sensor sets: name → sensors. Sensors: "uwb" (ranges, eq. 4), "imu" (eq. 7),
#: "flow" (eq. 5), "odom" (wheel speed and yaw rate).
SENSOR_CONFIGS: dict[str, frozenset[str]] = {
    name: frozenset(name.split("+"))
    for name in (
        "uwb",
        "uwb+imu",
        "uwb+imu+flow",
        "uwb+flow",
        "uwb+odom",
        "uwb+imu+odom",
        "uwb+odom+flow",
        "uwb+imu+odom+flow",
    )
}


def parse_config(name: str) -> tuple[frozenset[str], RobustStrategy | None]:
    """``uwb[+<sensor>…][+<strategy>…]`` → (sensors, robust strategy or None)."""
    tokens = str(name).split("+")
    known = registry.sensor_names()
    n = 0
    while n < len(tokens) and tokens[n] in known:
        n += 1
    sensors = tokens[:n]
    if not sensors or sensors[0] != "uwb" or len(set(sensors)) != len(sensors):
        raise ForktrackError(
            f"unknown sensor configuration {name!r}; known: {', '.join(SENSOR_CONFIGS)} "
            f"(uwb first, then any of {', '.join(s for s in known if s != 'uwb')} once each), "
            f"each optionally followed by +<strategy> ({', '.join(ROBUST_STRATEGIES)})",
            field="config",
        )
    rest = tokens[n:]
    return frozenset(sensors), (combine_strategies(rest) if rest else None)


def config_names(strategies: tuple[str, ...] = tuple(ROBUST_STRATEGIES)) -> list[str]:
    """Every documented sensor configuration, alone and with each named robust strategy."""
    return [s if not r else f"{s}+{r}" for s in SENSOR_CONFIGS for r in ("", *strategies)]


_POSITIVE = (
    "range_sigma_m",
    "imu_accel_sigma_mps2",
    "imu_yaw_sigma_rad",
    "imu_gyro_sigma_radps",
    "flow_velocity_sigma_mps",
    "flow_yaw_rate_sigma_radps",
    "odom_speed_sigma_mps",
    "odom_yaw_rate_sigma_radps",
    "init_velocity_sigma_mps",
    "init_accel_sigma_mps2",
    "init_yaw_rate_sigma_radps",
    "range_bias_sigma_m",
    "init_accel_bias_sigma_mps2",
    "init_gyro_bias_sigma_radps",
    "init_imu_yaw_error_sigma_rad",
    "anchor_offset_white_sigma_m",
    "anchor_offset_sigma_m",
    "anchor_offset_length_m",
)
_NON_NEGATIVE = (
    "range_bias_rw_density",
    "accel_bias_rw_density",
    "gyro_bias_rw_density",
    "imu_yaw_error_rw_density",
    "flow_angular_sigma_rad",
    "flow_quality_exponent",
    "flow_distance_sigma_m",
    "flow_outlier_sigmas",
    "flow_outlier_max_accel_mps2",
)

#: RobustConfig fields of the locator's defaults chosen by ``forktrack tune`` (docs/tuning.md)
TUNED_ROBUST = dict(gate_probability=0.99989, huber_k=2.38, loo_probability=0.99667, reopen_cycles=3)


@dataclass(frozen=True)
class LocatorConfig:
    """Noise levels and options of the locator (defaults and their reasons in docs/fidelity.md).

    Shipped defaults: ``forktrack tune --calibrate`` on seeds disjoint from the reporting ones
    (docs/locator-tuned.yaml, docs/tuning.md; tests/test_tune.py checks they agree). *Calibrated
    for consistency* on the tuning seeds (forktrack.commands.noise_calibration): measured at the
    truth — flow_velocity_sigma_mps, flow_yaw_rate_sigma_radps, imu_gyro_sigma_radps,
    imu_yaw_sigma_rad, yaw_accel_density; matched so that NIS / NEES per degree of freedom are 1 —
    range_sigma_m, imu_accel_sigma_mps2, jerk_sigma. *Tuned for MAE* — flow_min_quality,
    flow_outlier_sigmas and :data:`TUNED_ROBUST`. Sensor specifications — flow_angular_sigma_rad
    and flow_quality_exponent (the camera's quality law), flow_distance_sigma_m."""

    jerk_sigma: float = 1.03  #: √ of the white-jerk spectral density [m/s^2.5] (acceleration NEES
    #: matched; the paper's "max jolt" reading 0.1 left the velocity prior 10× over-confident)
    #: white angular-acceleration spectral density [rad²/s³] (the route's yaw-rate quadratic variation)
    yaw_accel_density: float = 0.0025
    range_sigma_m: float = 0.0696  #: σ of a range [m] (range NIS matched; per-row σ: run_locator)
    tag_z_m: float = 1.5  #: UWB tag height z̄ [m]
    imu_accel_sigma_mps2: float = 0.328  #: σ of body specific force x/y [m/s²]: white 0.017 + an
    #: unestimated bias of ~0.1 (Gazebo default) correlated in time, hence the level the flow NIS
    #: and the acceleration NEES match, not the RMS
    imu_yaw_sigma_rad: float = 0.0181  #: σ of the IMU yaw output [rad] (RMS at the truth)
    imu_gyro_sigma_radps: float = 2.1e-4  #: σ of gyro z [rad/s] (RMS at the truth: the white noise)
    flow_lever_arm_m: tuple[float, float] = (0.0, 1.0)  #: flow camera position, body frame [m]
    #: σ_0 [m/s]: the quality-independent part of the flow velocity's σ (models/flow_quality.py)
    flow_velocity_sigma_mps: float = 0.00333
    #: σ of integrated_zgyro / Δt [rad/s] (RMS at the true state on the tuning seeds)
    flow_yaw_rate_sigma_radps: float = 0.00232
    flow_min_quality: int = 59  #: flow rows with quality below this are skipped (0 = failed)
    #: σ_255 [rad] of the integrated flow angle at full quality: Var u = σ_0² + (σ_255 (255/q)^p
    #: h/Δt)² with σ_0 = flow_velocity_sigma_mps (models/flow_quality.py); 0: σ_0 alone
    flow_angular_sigma_rad: float = 1e-3
    flow_quality_exponent: float = 1.0  #: p of the quality law (1: the simulated camera's 1/q)
    flow_distance_sigma_m: float = 0.002  #: σ_h of the flow sensor's height (sonar) [m]: Var u_c
    #: gains (u_c σ_h / h)²
    #: flow outlier screen: reject a row beyond this many σ of its prediction from the last
    #: accepted rows (plus the motion allowance below); 0: no screen (models/flow_quality.py)
    flow_outlier_sigmas: float = 2.27
    flow_outlier_max_accel_mps2: float = 1.5  #: largest acceleration change [m/s²] it allows
    odom_speed_sigma_mps: float = 0.05  #: σ of the odometry forward speed [m/s] (encoder noise
    #: plus a few % scale error at forklift speeds ≤ 2 m/s)
    odom_yaw_rate_sigma_radps: float = 0.02  #: σ of the odometry yaw rate [rad/s]
    init_velocity_sigma_mps: float = 2.0  #: initial σ of vx, vy [m/s]
    init_accel_sigma_mps2: float = 1.0  #: initial σ of ax, ay [m/s²]
    init_yaw_rate_sigma_radps: float = 0.5  #: initial σ of ω [rad/s]
    max_iter: int = 50  #: IEKF iteration limit (paper §5)
    tol: float = 1e-4  #: IEKF stop: relative decrease of Γ (paper §5 "minimum cost goal")
    unknown_anchor: str = "error"  #: "error" (DataError) or "skip" (drop and count)
    #: prior σ of the common range offset b [m] (run_locator(..., estimate_range_bias=True))
    range_bias_sigma_m: float = 0.3
    #: random-walk spectral density of b [m²/s] (0: a constant offset)
    range_bias_rw_density: float = 1e-4
    #: body-frame positions [m] (x forward, y left) of the UWB tag and of the IMU relative to the
    #: state's point (the rotation centre); range and IMU models (models/range.py, imu.py)
    tag_lever_arm_m: tuple[float, float] = (0.0, 0.0)
    imu_lever_arm_m: tuple[float, float] = (0.0, 0.0)
    #: estimate the IMU-bias block (b_ax, b_ay, b_ω, the IMU yaw error δψ; motion.StateLayout) in
    #: configurations with the IMU; off: the paper's model (biases absorbed by imu_accel_sigma_mps2)
    estimate_imu_bias: bool = False
    init_accel_bias_sigma_mps2: float = 0.15  #: prior σ of b_ax, b_ay [m/s²] (Gazebo: |0.1| ± 0.01)
    init_gyro_bias_sigma_radps: float = 0.005  #: prior σ of b_ω [rad/s] (an uncalibrated MEMS gyro)
    #: prior σ of the IMU yaw output's error δψ [rad] (its initial alignment; θ is seeded by the
    #: IMU yaw, so θ's prior σ grows to √(σ_yaw² + this²), correlated with δψ)
    init_imu_yaw_error_sigma_rad: float = 0.02
    accel_bias_rw_density: float = 1e-6  #: random-walk density of b_ax, b_ay [m²/s⁵] ((1e-3)²)
    gyro_bias_rw_density: float = 1e-10  #: random-walk density of b_ω [rad²/s³] ((1e-5)²)
    #: white drift density of δψ beyond b_ω [rad²/s]: the attitude filter integrating white gyro
    #: noise, σ_n² Δt = (2e-4 rad/s)² · 0.01 s = 4e-10, with margin
    imu_yaw_error_rw_density: float = 1e-9
    #: estimate a range offset o_k per anchor, a Gauss–Markov process in the tag–anchor distance
    #: (estimation/anchor_offsets.py); a range's σ is then anchor_offset_white_sigma_m, the white
    #: part of its error, instead of range_sigma_m (the whole error's). Off: every range error is
    #: taken as white
    estimate_anchor_offsets: bool = False
    #: the three levels of that model: the white σ_r [m], each o_k's stationary σ_o [m] and its
    #: correlation length ℓ [m] in the distance. Defaults: the gtec-2020 LOS curve's bias-corrected
    #: range error over the span of its measurements, 4–12 m (``uv run python -m
    #: forktrack.channel.correction_error``: white 0.0399, field 0.0559 over 0.0532 m)
    anchor_offset_white_sigma_m: float = 0.040
    anchor_offset_sigma_m: float = 0.056
    anchor_offset_length_m: float = 0.053
    #: parameters of the robust strategies (docs/nlos.md); the locator's defaults are the tuned
    #: ones (:data:`TUNED_ROBUST`), RobustConfig() keeps the strategies' own
    robust: RobustConfig = field(default_factory=lambda: RobustConfig(**TUNED_ROBUST))

    def __post_init__(self) -> None:
        if self.unknown_anchor not in ("error", "skip"):
            reason = f"must be 'error' or 'skip', got {self.unknown_anchor!r}"
            raise ForktrackError(reason, field="unknown_anchor")
        for name in _POSITIVE:
            if not getattr(self, name) > 0:
                raise ForktrackError(f"must be > 0, got {getattr(self, name)}", field=name)
        for name in _NON_NEGATIVE:
            if not getattr(self, name) >= 0:
                raise ForktrackError(f"must be >= 0, got {getattr(self, name)}", field=name)
        if self.max_iter < 1:
            raise ForktrackError(f"must be >= 1, got {self.max_iter}", field="max_iter")


def generic_device_config() -> LocatorConfig:
    """The locator's levels for a log of a device it knows nothing about: ``forktrack locate`` on a
    log that is not a forktrack simulation, without ``--locator-config`` (docs/locator-config.md).

    The shipped defaults (:class:`LocatorConfig`) are the *simulated* devices' levels, calibrated
    and tuned on simulated runs (docs/tuning.md): a 7 cm range σ, 3 mm/s flow, a 0.2 mrad/s gyro.
    A real DWM1001 ranges with decimetres of error, so those levels make its filter overconfident
    (on the Hanyang recordings the track diverges by kilometres). These are the generic hand-set
    levels of the paper's reading (range σ 0.1 m, jerk 0.1 m/s^2.5, IMU 0.5 m/s² / 0.01 rad /
    2 mrad/s, flow 0.02 m/s without the quality law or the outlier screen) and the untuned robust
    parameters; no parameter here was chosen on a recording."""
    return LocatorConfig(
        jerk_sigma=0.1,
        yaw_accel_density=0.5,
        range_sigma_m=0.1,
        imu_accel_sigma_mps2=0.5,
        imu_yaw_sigma_rad=0.01,
        imu_gyro_sigma_radps=2e-3,
        flow_velocity_sigma_mps=0.02,
        flow_yaw_rate_sigma_radps=0.01,
        flow_min_quality=1,
        flow_angular_sigma_rad=0.0,
        flow_distance_sigma_m=0.0,
        flow_outlier_sigmas=0.0,
        robust=RobustConfig(),
    )

