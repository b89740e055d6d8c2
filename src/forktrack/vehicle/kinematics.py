"""Planar unicycle kinematics of the forklift (paper §4.1) and the replay of a command log.

Model (world frame, docs/conventions.md)::

    ẋ = v cos θ,   ẏ = v sin θ,   θ̇ = ω

The actual forward speed v [m/s] and yaw rate ω [rad/s] follow the commanded (v*, ω*) through
rate limiters: per integration step of length Δt

    v⁺ = v + clip(v* − v, −a_max Δt, +a_max Δt),   ω⁺ = ω + clip(ω* − ω, −α_max Δt, +α_max Δt)

so v and ω are continuous and piecewise linear, with |v̇| ≤ a_max and |ω̇| ≤ α_max; the commands
are first clipped to |v*| ≤ v_max and |ω*| ≤ ω_max. The forklift may move forwards and
backwards (v < 0), along a curve (radius v/ω) or a straight line (ω = 0), and spin in place
(v = 0), exactly the motions the paper allows.

Each step is integrated as an exact circular arc with the step means v̄ = (v + v⁺)/2 and
ω̄ = (ω + ω⁺)/2 (Δθ = ω̄ Δt is exact for linear ω; the arc length s = v̄ Δt exact for linear v):

    Δx = s · sinc(Δθ/2) · cos(θ + Δθ/2),   Δy = s · sinc(Δθ/2) · sin(θ + Δθ/2)

which is exact whenever v and ω are constant over the step (a lap of a circle closes to float
round-off) and has a local error ≈ |v̇| |ω| Δt³ / 12 while ramping (≈ 1e-8 m per 5 ms step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from forktrack.geometry import wrap_angles
from forktrack.streams import Truth

#: tolerance [s] when comparing command times with step times (a command stamped within this of
#: a step start takes effect at that step).
TIME_EPS_S = 1e-9


@dataclass(frozen=True)
class Limits:
    """Actuation limits of the forklift: speed [m/s], acceleration [m/s²], yaw rate [rad/s] and
    yaw acceleration [rad/s²] (all bounds on the absolute value, all > 0)."""

    max_speed_mps: float = 2.0
    max_accel_mps2: float = 1.0
    max_yaw_rate_radps: float = 1.0
    max_yaw_accel_radps2: float = 2.0

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if not (isinstance(val, int | float) and math.isfinite(val) and val > 0):
                raise ValueError(f"Limits.{f.name} must be a finite number > 0, got {val!r}")


@dataclass(frozen=True)
class Actuation:
    """Per-replay actuation noise, so Monte Carlo replays of one log differ as Gazebo runs do.

    - ``speed_scale_sigma`` / ``yaw_rate_scale_sigma``: std of a per-run multiplicative gain
      error (gain = 1 + σ·N(0,1), drawn once per replay) on v* and ω* [dimensionless];
    - ``speed_noise_sigma_mps`` / ``yaw_rate_noise_sigma_radps``: std of white noise added to each
      command row (held over its command period) [m/s], [rad/s]. Added only to non-zero command
      components: a zero command (stick at rest) stays exactly zero, so a stopped or spinning
      forklift does not creep;
    - ``delay_jitter_s``: each command row takes effect late by U(0, delay_jitter_s) [s]
      (order kept).

    Draw order from the replay's generator (fixed, whatever sigmas are zero): 2 normals (gains),
    K×2 normals (row noise on v, ω), K uniforms (delays).
    """

    speed_scale_sigma: float = 0.01
    yaw_rate_scale_sigma: float = 0.01
    speed_noise_sigma_mps: float = 0.01
    yaw_rate_noise_sigma_radps: float = 0.01
    delay_jitter_s: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if not (isinstance(val, int | float) and math.isfinite(val) and val >= 0):
                raise ValueError(f"Actuation.{f.name} must be a finite number >= 0, got {val!r}")

    @property
    def is_zero(self) -> bool:
        """True when every noise term is zero (the replay is then noise-free)."""
        return all(getattr(self, f.name) == 0 for f in fields(self))


@dataclass(frozen=True)
class CommandLog:
    """Velocity commands as a joystick teleop (teleop_twist_joy ``cmd_vel``) records them.

    Row k commands forward speed ``v_mps[k]`` [m/s] (negative = reverse) and yaw rate
    ``omega_radps[k]`` [rad/s] (CCW positive) from ``t_s[k]`` [s] until ``t_s[k+1]``; the last
    row holds until ``duration_s`` [s], where the route ends. ``t_s`` is strictly increasing and
    starts at 0; ``duration_s ≥ t_s[-1]``.
    """

    t_s: np.ndarray
    v_mps: np.ndarray
    omega_radps: np.ndarray
    duration_s: float

    def __post_init__(self) -> None:
        names = ("t_s", "v_mps", "omega_radps")
        arrs = [np.ascontiguousarray(getattr(self, n), dtype=float) for n in names]
        for n, a in zip(names, arrs, strict=True):
            if a.ndim != 1 or a.shape[0] != arrs[0].shape[0]:
                raise ValueError(f"CommandLog.{n} must be 1-D with as many rows as t_s")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"CommandLog.{n} has non-finite values")
            object.__setattr__(self, n, a)
        t = arrs[0]
        if t.shape[0] == 0:
            raise ValueError("CommandLog is empty")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError("CommandLog.t_s must start at 0 and be strictly increasing")
        d = float(self.duration_s)
        if not math.isfinite(d) or d < t[-1]:
            raise ValueError(f"CommandLog.duration_s={d!r} must be finite and >= t_s[-1]={t[-1]}")
        object.__setattr__(self, "duration_s", d)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


@njit(cache=True)
def _integrate(t, vc, wc, x0, y0, th0, v0, w0, a_max, alpha_max):  # pragma: no cover - numba
    """Integrate the rate-limited unicycle over the sample times ``t`` (N,) with step commands
    ``vc``/``wc`` (N−1,). Returns (N, 7) columns x, y, θ (unwrapped), v, ω, v̇, ω̇, where v̇, ω̇
    at sample i are the (constant) rates of step i → i+1 (the last sample repeats the last step's).
    """
    n = t.shape[0]
    out = np.zeros((n, 7))
    x, y, th, v, w = x0, y0, th0, v0, w0
    out[0, 0], out[0, 1], out[0, 2], out[0, 3], out[0, 4] = x, y, th, v, w
    for i in range(n - 1):
        dt = t[i + 1] - t[i]
        dv = min(max(vc[i] - v, -a_max * dt), a_max * dt)
        dw = min(max(wc[i] - w, -alpha_max * dt), alpha_max * dt)
        v1 = v + dv
        w1 = w + dw
        s = 0.5 * (v + v1) * dt
        dth = 0.5 * (w + w1) * dt
        half = 0.5 * dth
        if abs(half) < 1e-4:
            k = 1.0 - half * half / 6.0 + half**4 / 120.0
        else:
            k = math.sin(half) / half
        x += s * k * math.cos(th + half)
        y += s * k * math.sin(th + half)
        th += dth
        v, w = v1, w1
        out[i + 1, 0], out[i + 1, 1], out[i + 1, 2], out[i + 1, 3], out[i + 1, 4] = x, y, th, v, w
        if dt > 0.0:
            out[i, 5] = dv / dt
            out[i, 6] = dw / dt
    if n > 1:
        out[n - 1, 5] = out[n - 2, 5]
        out[n - 1, 6] = out[n - 2, 6]
    return out


def step_times(duration_s: float, step_hz: float) -> np.ndarray:
    """Sample times [s] of a replay: ``i / step_hz`` for i = 0 … while ≤ duration, plus
    ``duration_s`` itself when it is not on that grid (the last step is then shorter)."""
    n = math.floor(duration_s * step_hz + 1e-6)
    t = np.arange(n + 1) / step_hz
    if duration_s - t[-1] > TIME_EPS_S:
        t = np.append(t, duration_s)
    else:
        t[-1] = max(duration_s, 0.0) if n > 0 else 0.0
    return t


def _check_step_hz(step_hz: float) -> None:
    if not (math.isfinite(step_hz) and step_hz >= 100.0):
        raise ValueError(f"step_hz must be >= 100 Hz, got {step_hz!r}")


def _noisy_commands(
    log: CommandLog, limits: Limits, actuation: Actuation | None, rng: np.random.Generator | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Effective command times [s], v* [m/s], ω* [rad/s] after actuation noise and clipping."""
    t, v, w = log.t_s, log.v_mps, log.omega_radps
    if actuation is not None and not actuation.is_zero:
        if rng is None:
            raise ValueError("simulate_truth: an rng is required when actuation noise is non-zero")
        k = len(log)
        gains = 1.0 + np.array([actuation.speed_scale_sigma, actuation.yaw_rate_scale_sigma]) * (
            rng.standard_normal(2)
        )
        noise = rng.standard_normal((k, 2))
        delay = rng.random(k) * actuation.delay_jitter_s
        v = gains[0] * v + np.where(v != 0.0, actuation.speed_noise_sigma_mps * noise[:, 0], 0.0)
        w = gains[1] * w + np.where(w != 0.0, actuation.yaw_rate_noise_sigma_radps * noise[:, 1], 0.0)
        t = np.maximum.accumulate(t + delay)
    v = np.clip(v, -limits.max_speed_mps, limits.max_speed_mps)
    w = np.clip(w, -limits.max_yaw_rate_radps, limits.max_yaw_rate_radps)
    return t, v, w


def commands_at(t_cmd: np.ndarray, vals: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Value of the piecewise-constant command (rows at ``t_cmd``) in force at each time ``t``:
    the last row with ``t_cmd ≤ t + TIME_EPS_S``; 0 before the first row."""
    k = np.searchsorted(t_cmd, t + TIME_EPS_S, side="right") - 1
    return np.where(k >= 0, vals[np.maximum(k, 0)], 0.0)


def simulate_truth(
    log: CommandLog,
    start_xy_yaw: tuple[float, float, float],
    limits: Limits,
    *,
    step_hz: float = 200.0,
    actuation: Actuation | None = None,
    rng: np.random.Generator | None = None,
) -> Truth:
    """Replay a command log through the rate-limited unicycle; the ground truth at every step.

    The vehicle starts at rest at ``start_xy_yaw`` = (x [m], y [m], θ [rad], world frame). Each
    step of 1/``step_hz`` s (≥ 100 Hz) uses the command in force at the step start (a command
    stamped between steps acts from the next step). Samples cover t = 0 … ``log.duration_s``.

    World velocity and total acceleration (tangential + centripetal) at each sample::

        vx = v cos θ,   vy = v sin θ
        ax = v̇ cos θ − v ω sin θ,   ay = v̇ sin θ + v ω cos θ

    with v̇ (and α = ω̇) the rate-limited rates of the step starting at the sample (right
    limits; the final sample repeats the last step's). ``yaw_rad`` is wrapped to (−π, π].
    ``actuation`` noise (drawn from ``rng`` only, which is then required) makes replays differ.
    """
    _check_step_hz(step_hz)
    x0, y0, th0 = (float(c) for c in start_xy_yaw)
    if not all(math.isfinite(c) for c in (x0, y0, th0)):
        raise ValueError(f"start_xy_yaw must be finite, got {start_xy_yaw!r}")
    t_cmd, v_cmd, w_cmd = _noisy_commands(log, limits, actuation, rng)
    t = step_times(log.duration_s, step_hz)
    vc = commands_at(t_cmd, v_cmd, t[:-1])
    wc = commands_at(t_cmd, w_cmd, t[:-1])
    out = _integrate(t, vc, wc, x0, y0, th0, 0.0, 0.0, limits.max_accel_mps2, limits.max_yaw_accel_radps2)
    th, v, w, vdot = out[:, 2], out[:, 3], out[:, 4], out[:, 5]
    c, s = np.cos(th), np.sin(th)
    return Truth(
        t_s=t,
        x_m=out[:, 0].copy(),
        y_m=out[:, 1].copy(),
        yaw_rad=wrap_angles(th),
        vx_mps=v * c,
        vy_mps=v * s,
        ax_mps2=vdot * c - v * w * s,
        ay_mps2=vdot * s + v * w * c,
        v_mps=v.copy(),
        omega_radps=w.copy(),
        alpha_radps2=out[:, 6].copy(),
    )


class Stepper:
    """Incremental noise-free replay on the same step grid as :func:`simulate_truth`, for
    closed-loop route compilation: advancing with the commands a log will hold gives bit-identical
    states to replaying that log from t = 0 (same grid, same arithmetic).

    State: x, y [m], θ [rad, unwrapped], v [m/s], ω [rad/s] at grid time ``t_s``.
    """

    def __init__(self, start_xy_yaw: tuple[float, float, float], limits: Limits, step_hz: float = 200.0):
        _check_step_hz(step_hz)
        self.limits = limits
        self.step_hz = float(step_hz)
        self.index = 0
        self.state = (float(start_xy_yaw[0]), float(start_xy_yaw[1]), float(start_xy_yaw[2]), 0.0, 0.0)

    @property
    def t_s(self) -> float:
        return self.index / self.step_hz

    def advance_to(self, t_end_s: float, v_cmd: float, w_cmd: float) -> None:
        """Run every step whose start satisfies ``t_i + TIME_EPS_S < t_end_s`` with (v*, ω*)
        (clipped to the limits), i.e. until a command stamped ``t_end_s`` takes effect."""
        end = max(self.index, math.floor(t_end_s * self.step_hz) - 1)
        while end / self.step_hz + TIME_EPS_S < t_end_s:
            end += 1
        while end > self.index and (end - 1) / self.step_hz + TIME_EPS_S >= t_end_s:
            end -= 1
        if end <= self.index:
            return
        lim = self.limits
        t = np.arange(self.index, end + 1) / self.step_hz
        n = t.shape[0] - 1
        vc = np.full(n, min(max(v_cmd, -lim.max_speed_mps), lim.max_speed_mps))
        wc = np.full(n, min(max(w_cmd, -lim.max_yaw_rate_radps), lim.max_yaw_rate_radps))
        x, y, th, v, w = self.state
        out = _integrate(t, vc, wc, x, y, th, v, w, lim.max_accel_mps2, lim.max_yaw_accel_radps2)
        self.state = tuple(float(c) for c in out[-1, :5])
        self.index = end
