"""Tests of forktrack.vehicle: kinematics replay, route DSL, command-log I/O, actuation noise.

Expected numbers are derived by hand (closed forms in the comments), not from the code under test.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from forktrack.errors import RouteError
from forktrack.vehicle import (
    Actuation,
    CommandLog,
    Limits,
    compile_route,
    path_inside,
    read_command_log,
    route_duration,
    simulate_truth,
    write_command_log,
)

LIM = Limits()  # v ≤ 2 m/s, a ≤ 1 m/s², ω ≤ 1 rad/s, α ≤ 2 rad/s²
DT = 1.0 / 200.0


def log_of(rows: list[tuple[float, float, float]], duration: float) -> CommandLog:
    t, v, w = (np.array(c, dtype=float) for c in zip(*rows, strict=True))
    return CommandLog(t_s=t, v_mps=v, omega_radps=w, duration_s=duration)


ROUTE = """
# a tour with every verb
move 1.0 0 4          # straight
move 0.8 0.4 3        # left curve, R = 2 m
spin 90
stop 1
moveto 6 5 1.5
spin -45 20
moveto 1 1 1.0 reverse
move -0.5 -0.2 2      # reverse curve
stop 1.5
moveto 3 -1
"""


@pytest.fixture(scope="module")
def tour() -> tuple[CommandLog, object]:
    log = compile_route(ROUTE, (0.0, 0.0, 0.0), LIM, source="tour.route")
    return log, simulate_truth(log, (0.0, 0.0, 0.0), LIM)


# --- kinematics ------------------------------------------------------------------------------


def test_circle_after_ramp_matches_closed_form():
    # spin up ω = 2π/8 s first (v = 0), then add v = 0.8 m/s at t = 1 s with ω held constant.
    w, v, th0, x0, y0 = 2 * math.pi / 8.0, 0.8, 0.3, 1.0, 2.0
    truth = simulate_truth(log_of([(0, 0, w), (1.0, v, w)], 30.0), (x0, y0, th0), LIM)
    R, T_ramp = v / w, v / LIM.max_accel_mps2  # v ramps 0 → 0.8 over 0.8 s at a = 1
    # yaw at 1 s: ω ramps over w/α, lag w²/(2α); position unchanged while v = 0
    th1 = th0 + w * 1.0 - w**2 / (2 * LIM.max_yaw_accel_radps2)
    # p(1+T) = p0 + a e^{iθ1} ∫₀ᵀ τ e^{iωτ} dτ, ∫ = e^{iωT}(1/ω² − iT/ω) − 1/ω²
    integral = np.exp(1j * w * T_ramp) * (1 / w**2 - 1j * T_ramp / w) - 1 / w**2
    p_ramp = complex(x0, y0) + LIM.max_accel_mps2 * np.exp(1j * th1) * integral
    centre = p_ramp + R * 1j * np.exp(1j * (th1 + w * T_ramp))  # left of the heading by R
    after = truth.t_s >= 1.0 + T_ramp - 1e-12
    p = truth.x_m[after] + 1j * truth.y_m[after]
    assert np.max(np.abs(np.abs(p - centre) - R)) < 1e-5
    assert abs(centre - (p[0] + R * 1j * np.exp(1j * truth.yaw_rad[after][0]))) < 1e-5
    # period 2π/ω = 8 s = 1600 steps: one lap closes
    i0 = int(np.flatnonzero(after)[0])
    assert math.hypot(truth.x_m[i0 + 1600] - truth.x_m[i0], truth.y_m[i0 + 1600] - truth.y_m[i0]) < 1e-9
    yaw = np.unwrap(truth.yaw_rad[after])
    np.testing.assert_allclose(yaw - yaw[0], w * (truth.t_s[after] - truth.t_s[i0]), atol=1e-9)
    # centripetal acceleration v²/R = vω, pointing at the centre
    acc = truth.ax_mps2[after] + 1j * truth.ay_mps2[after]
    np.testing.assert_allclose(np.abs(acc), v * w, rtol=1e-9)
    np.testing.assert_allclose(acc / np.abs(acc), (centre - p) / np.abs(centre - p), atol=1e-5)


def test_spin_in_place_keeps_position_and_integrates_yaw():
    w = 0.5  # rad/s for 4 s, then stop: ramp up and down symmetric, ∫ω = 2.0 rad
    truth = simulate_truth(log_of([(0, 0, w), (4.0, 0, 0)], 6.0), (3.0, -1.0, 2.5), LIM)
    assert np.max(np.abs(truth.x_m - 3.0)) < 1e-12 and np.max(np.abs(truth.y_m + 1.0)) < 1e-12
    yaw = np.unwrap(truth.yaw_rad)
    assert abs(yaw[-1] - (2.5 + 2.0)) < 1e-9
    i2 = round(2.0 / DT)  # ∫₀² ω = 0.5·2 − 0.5²/(2·2) = 0.9375
    assert abs(yaw[i2] - (2.5 + 0.9375)) < 1e-9
    assert np.all(np.abs(truth.yaw_rad) <= math.pi)


@pytest.mark.parametrize("v", [1.5, -1.0])
def test_straight_trapezoid_distance_and_reverse(v):
    th = math.radians(30)
    truth = simulate_truth(log_of([(0, v, 0), (5.0, 0, 0)], 10.0), (1.0, 1.0, th), LIM)
    # trapezoid with ramps of |v|/a: area = |v|·5 exactly (ramp-down mirrors ramp-up)
    s = np.hypot(truth.x_m - 1.0, truth.y_m - 1.0) * np.sign(
        (truth.x_m - 1.0) * math.cos(th) + (truth.y_m - 1.0) * math.sin(th)
    )
    assert abs(s[-1] - v * 5.0) < 1e-9
    assert abs(s[round(0.5 / DT)] - math.copysign(0.5**2 / 2, v)) < 1e-12  # a t²/2 at 0.5 s
    assert np.all(np.diff(s) * np.sign(v) >= -1e-15)  # reversing moves backwards
    assert abs(truth.yaw_rad[-1] - th) < 1e-15
    assert truth.v_mps.max() == pytest.approx(max(v, 0)) and truth.v_mps.min() == pytest.approx(min(v, 0))


def test_rate_limits_respected(tour):
    _, truth = tour
    dt = np.diff(truth.t_s)
    assert np.max(np.abs(np.diff(truth.v_mps)) / dt) <= LIM.max_accel_mps2 + 1e-9
    assert np.max(np.abs(np.diff(truth.omega_radps)) / dt) <= LIM.max_yaw_accel_radps2 + 1e-9
    assert np.max(np.abs(truth.v_mps)) <= LIM.max_speed_mps + 1e-12
    assert np.max(np.abs(truth.omega_radps)) <= LIM.max_yaw_rate_radps + 1e-12


def test_finite_differences_agree(tour):
    _, tr = tour
    dt = np.diff(tr.t_s)
    # over a step ω is linear: Δθ/Δt = ω_i + α_i Δt/2 exactly; likewise the path speed
    dyaw = np.diff(np.unwrap(tr.yaw_rad)) / dt
    np.testing.assert_allclose(dyaw, tr.omega_radps[:-1] + tr.alpha_radps2[:-1] * dt / 2, atol=1e-9)
    np.testing.assert_allclose(np.diff(tr.omega_radps) / dt, tr.alpha_radps2[:-1], atol=1e-9)
    # central differences of position vs velocity: O(Δt·a) at ramp corners
    vx_fd = (tr.x_m[2:] - tr.x_m[:-2]) / (tr.t_s[2:] - tr.t_s[:-2])
    vy_fd = (tr.y_m[2:] - tr.y_m[:-2]) / (tr.t_s[2:] - tr.t_s[:-2])
    assert np.max(np.abs(vx_fd - tr.vx_mps[1:-1])) < 3e-3
    assert np.max(np.abs(vy_fd - tr.vy_mps[1:-1])) < 3e-3
    # forward differences of velocity vs (right-limit) acceleration: O(Δt(|v̇ω| + |vα| + |vω²|))
    ax_fd = np.diff(tr.vx_mps) / dt
    ay_fd = np.diff(tr.vy_mps) / dt
    assert np.max(np.abs(ax_fd - tr.ax_mps2[:-1])) < 0.03
    assert np.max(np.abs(ay_fd - tr.ay_mps2[:-1])) < 0.03
    assert np.median(np.abs(ax_fd - tr.ax_mps2[:-1])) < 1e-3


def test_samples_cover_start_and_off_grid_end():
    truth = simulate_truth(log_of([(0, 1, 0)], 1.2345), (0, 0, 0), LIM)
    assert truth.t_s[0] == 0.0 and truth.t_s[-1] == 1.2345
    assert np.all(np.diff(truth.t_s) > 0) and np.max(np.diff(truth.t_s)) <= DT + 1e-15
    # ramp to 1 m/s at a = 1 m/s² (x = t²/2 until 1 s), then cruise: x = 0.5 + (t − 1)
    t = truth.t_s
    np.testing.assert_allclose(truth.x_m, np.where(t < 1, t**2 / 2, t - 0.5), atol=1e-12)


def test_invalid_arguments():
    log = log_of([(0, 1, 0)], 1.0)
    with pytest.raises(ValueError, match="step_hz"):
        simulate_truth(log, (0, 0, 0), LIM, step_hz=50)
    with pytest.raises(ValueError):
        Limits(max_speed_mps=0)
    with pytest.raises(ValueError):
        CommandLog(np.array([0.0, 1.0, 1.0]), np.zeros(3), np.zeros(3), 2.0)
    with pytest.raises(ValueError):
        CommandLog(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2), 0.5)


def test_simulate_speed_120s():
    log = compile_route("move 1.5 0.3 60\nmove -1 -0.5 60", (0, 0, 0), LIM)
    assert route_duration(log) == 120.0
    simulate_truth(log, (0, 0, 0), LIM)  # warm-up (numba)
    best = min(_timed(lambda: simulate_truth(log, (0, 0, 0), LIM)) for _ in range(5))
    assert best < 0.05


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


# --- route DSL -------------------------------------------------------------------------------


def test_compile_tour_is_10hz_and_ends_at_target(tour):
    log, truth = tour
    assert log.t_s[0] == 0.0 and np.all(np.diff(log.t_s) > 0)
    assert np.max(np.diff(log.t_s)) <= 0.1 + 1e-9
    assert truth.t_s[-1] == log.duration_s
    assert math.hypot(truth.x_m[-1] - 3.0, truth.y_m[-1] + 1.0) < 0.05
    assert abs(truth.v_mps[-1]) < 1e-12 and abs(truth.omega_radps[-1]) < 1e-12


@pytest.mark.parametrize(
    ("prefix", "target"),
    [
        ("", (4.0, 3.0)),
        ("move 1.2 0.3 3\n", (-2.0, 1.0)),  # starts while still moving
        ("spin 170\n", (0.3, 0.1)),  # short hop
        ("", (0.0, -7.5)),
    ],
)
@pytest.mark.parametrize("reverse", [False, True])
def test_moveto_reaches_target(prefix, target, reverse):
    start = (0.5, -0.5, 0.7)
    line = f"moveto {target[0]} {target[1]} 1.2" + (" reverse" if reverse else "")
    log = compile_route(prefix + line, start, LIM)
    truth = simulate_truth(log, start, LIM)
    assert math.hypot(truth.x_m[-1] - target[0], truth.y_m[-1] - target[1]) < 0.05
    # the drive phase goes one way only: forwards, or backwards with `reverse`
    t_pre = compile_route(prefix, start, LIM).duration_s if prefix else 0.0
    rest = (truth.t_s >= t_pre) & (truth.v_mps == 0) & (truth.omega_radps == 0)
    v = truth.v_mps[int(np.flatnonzero(rest)[0]) :]  # after the settle that starts a moveto
    assert np.all(v <= 1e-12) if reverse else np.all(v >= -1e-12)
    assert np.max(np.abs(v)) <= 1.2 + 1e-12


def test_spin_turns_exact_angle():
    for deg, rate, tol in [(90, None, 1e-9), (-37, 20, 1e-9), (2, None, 1e-3), (400, 50, 1e-9)]:
        line = f"spin {deg}" + (f" {rate}" if rate else "")
        truth = simulate_truth(compile_route(line + "\nstop 1", (0, 0, 0.1), LIM), (0, 0, 0.1), LIM)
        assert abs(np.unwrap(truth.yaw_rad)[-1] - (0.1 + math.radians(deg))) < tol, line
        assert np.all(truth.x_m == 0.0) and np.all(truth.y_m == 0.0)


def test_route_move_and_stop_distances():
    # 1 m/s for 3 s (trapezoid area 3 m), stop 2 s, reverse 0.5 m/s for 2 s (area 1 m back)
    log = compile_route(["move 1 0 3", "stop 2", "", "# back", "move -0.5 0 2", "stop 1"], (0, 0, 0), LIM)
    assert log.duration_s == pytest.approx(8.0)
    truth = simulate_truth(log, (0, 0, 0), LIM)
    assert truth.x_m[round(5.0 / DT)] == pytest.approx(3.0, abs=1e-9)
    assert truth.x_m[-1] == pytest.approx(2.0, abs=1e-9)
    assert np.max(np.abs(truth.y_m)) < 1e-12


@pytest.mark.parametrize(
    ("text", "line", "reason"),
    [
        ("move 1 0 2\nmvoe 1 0 2", 2, "unknown command"),
        ("move 1 0", 1, "takes 3 arguments"),
        ("# c\n\nmove 1 x 2", 3, "not a number"),
        ("stop nan", 1, "not finite"),
        ("stop -1", 1, "must be > 0"),
        ("spin 90 0", 1, "RATE_DEGPS must be > 0"),
        ("move 2.5 0 1", 1, "above the limit"),
        ("move 1 1.5 1", 1, "above the limit"),
        ("spin 90 100", 1, "above the limit"),
        ("moveto 1 2 3", 1, "SPEED"),
        ("moveto 1 2 1 backwards", 1, "unknown option 'backwards'"),
        ("moveto 1 2 reverse 1", 1, "must be the last"),
        ("moveto 1", 1, "takes 2 to 4 arguments"),
    ],
)
def test_parse_errors_name_the_line(text, line, reason):
    with pytest.raises(RouteError) as exc:
        compile_route(text, (0, 0, 0), LIM, source="r.route")
    assert exc.value.file == "r.route" and exc.value.field == f"route line {line}"
    assert reason in exc.value.reason
    assert str(exc.value).startswith(f"r.route: route line {line}: ")


def test_empty_route_rejected():
    with pytest.raises(RouteError, match="no commands"):
        compile_route("# nothing\n\n", (0, 0, 0), LIM)


def test_path_inside():
    truth = simulate_truth(log_of([(0, 1, 0)], 5.0), (0, 0, 0), LIM)
    assert path_inside(truth, -1, -1, 20, 1, 0.5) is None
    t, x, y = path_inside(truth, -1, -1, 4, 1, 0.5)  # x = t − 0.5 after the ramp: 3.5 at t = 4 s
    assert x > 3.5 and t == pytest.approx(4.0 + DT) and y == 0.0


# --- command logs ----------------------------------------------------------------------------


def test_command_log_round_trip(tour, tmp_path):
    log, _ = tour
    p = tmp_path / "tour.csv"
    write_command_log(log, p)
    back = read_command_log(p)
    for name in ("t_s", "v_mps", "omega_radps"):
        np.testing.assert_array_equal(getattr(back, name), getattr(log, name))
    assert back.duration_s == log.duration_s
    assert [f.name for f in tmp_path.iterdir()] == ["tour.csv"]  # no temp file left


def test_command_log_offset_extra_columns_and_default_duration(tmp_path):
    p = tmp_path / "teleop.csv"
    p.write_text("seq,omega_radps,t_s,v_mps\n1,0,100.5,1.0\n2,0.2,101.0,0.5\n\n3,0,103.5,0\n")
    log = read_command_log(p)
    np.testing.assert_array_equal(log.t_s, [0.0, 0.5, 3.0])
    np.testing.assert_array_equal(log.v_mps, [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(log.omega_radps, [0.0, 0.2, 0.0])
    assert log.duration_s == 3.0  # the last row ends the route


@pytest.mark.parametrize(
    ("body", "field", "reason"),
    [
        ("t_s,v_mps,omega_radps\n0,1,0\n0.1,nan,0\n", "line 3, column v_mps", "not finite"),
        ("t_s,v_mps,omega_radps\n0,1,0\n0.1,1,inf\n", "line 3, column omega_radps", "not finite"),
        ("t_s,v_mps,omega_radps\n0,1,0\n0.2,1,0\n# c\n0.2,0,0\n", "line 5, column t_s", "does not increase"),
        ("t_s,v_mps,omega_radps\n0,1,0\n0.1,fast,0\n", "line 3, column v_mps", "not a number"),
        ("t_s,v_mps\n0,1\n", "line 1", "missing column"),
        ("t_s,v_mps,omega_radps,v_mps\n0,1,0,1\n", "line 1", "duplicated"),
        ("t_s,v_mps,omega_radps\n0,1\n", "line 2", "expected 3 fields"),
        ("# duration_s=abc\nt_s,v_mps,omega_radps\n0,1,0\n", "line 1", "not a number"),
        ("", None, "empty"),
        ("t_s,v_mps,omega_radps\n", None, "no rows"),
        ("# duration_s=1\nt_s,v_mps,omega_radps\n0,1,0\n2,0,0\n", None, "before the last command"),
    ],
)
def test_broken_command_logs(tmp_path, body, field, reason):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    with pytest.raises(RouteError) as exc:
        read_command_log(p)
    assert exc.value.file == str(p) and exc.value.field == field
    assert reason in exc.value.reason


def test_unreadable_command_log(tmp_path):
    with pytest.raises(RouteError, match="cannot read") as exc:
        read_command_log(tmp_path / "missing.csv")
    assert exc.value.file == str(tmp_path / "missing.csv")


# --- actuation noise -------------------------------------------------------------------------


def _cols(truth) -> np.ndarray:
    return np.column_stack(list(truth.columns().values()))


def test_actuation_noise_reproducible_and_distinct(tour):
    log, clean = tour
    act = Actuation(delay_jitter_s=0.02)
    a = simulate_truth(log, (0, 0, 0), LIM, actuation=act, rng=np.random.default_rng(7))
    b = simulate_truth(log, (0, 0, 0), LIM, actuation=act, rng=np.random.default_rng(7))
    c = simulate_truth(log, (0, 0, 0), LIM, actuation=act, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(_cols(a), _cols(b))
    assert np.max(np.hypot(a.x_m - c.x_m, a.y_m - c.y_m)) > 1e-3
    assert np.max(np.hypot(a.x_m - clean.x_m, a.y_m - clean.y_m)) > 1e-3
    dt = np.diff(a.t_s)
    assert np.max(np.abs(np.diff(a.v_mps)) / dt) <= LIM.max_accel_mps2 + 1e-9
    zero = Actuation(0, 0, 0, 0, 0)
    z = simulate_truth(log, (0, 0, 0), LIM, actuation=zero)
    zr = simulate_truth(log, (0, 0, 0), LIM, actuation=zero, rng=np.random.default_rng(1))
    np.testing.assert_array_equal(_cols(z), _cols(clean))
    np.testing.assert_array_equal(_cols(zr), _cols(clean))


def test_actuation_needs_rng_and_keeps_zero_commands_zero():
    log = log_of([(0, 0, 0.5), (2.0, 0, 0)], 4.0)
    with pytest.raises(ValueError, match="rng"):
        simulate_truth(log, (0, 0, 0), LIM, actuation=Actuation())
    truth = simulate_truth(log, (1, 2, 0), LIM, actuation=Actuation(), rng=np.random.default_rng(3))
    assert np.all(truth.x_m == 1.0) and np.all(truth.y_m == 2.0)  # a noisy spin stays in place
    assert abs(np.unwrap(truth.yaw_rad)[-1] - 1.0) < 0.1  # ≈ 0.5·2 rad, gain/noise ~1 %
    with pytest.raises(ValueError):
        Actuation(speed_scale_sigma=-1)
