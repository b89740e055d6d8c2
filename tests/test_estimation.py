"""Tests of forktrack.estimation: models against finite differences and hand-computed values,
the IEKF against a hand-written EKF, and the locator on synthetic streams built here from closed
form (noise-free circle) or from the CA model (NIS consistency)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from forktrack.errors import DataError, ForktrackError
from forktrack.estimation import (
    LocatorConfig,
    ObsKind,
    StateIndex,
    iekf_update,
    multilaterate,
    predict,
    process_noise,
    run_locator,
    transition_matrix,
)
from forktrack.estimation import observations as obs
from forktrack.streams import Anchors, FlowStream, ImuStream, RangeStream

ANCHORS = Anchors(
    np.array([10, 11, 12, 13]), np.array([0.0, 20, 20, 0]), np.array([0.0, 0, 20, 20]), np.full(4, 2.5)
)
TAG_Z = 1.5


def random_state(rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(0, 1, 8)
    x[:2] = rng.uniform(2, 18, 2)
    x[StateIndex.THETA] = rng.uniform(-math.pi, math.pi)
    return x


def central_fd(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for k in range(x.shape[0]):
        e = np.zeros_like(x)
        e[k] = eps
        cols.append((f(x + e) - f(x - e)) / (2 * eps))
    return np.column_stack(cols)


# ------------------------------------------------------------------------------------------ models


@pytest.mark.parametrize("seed", range(5))
def test_jacobians_match_central_differences(seed):
    rng = np.random.default_rng(seed)
    x = random_state(rng)
    a = ANCHORS.positions()
    lever, fdt = (rng.normal(), rng.normal()), rng.uniform(0.02, 0.5)
    cases = [
        (lambda s: obs.range_h(s, a, TAG_Z), obs.range_jacobian(x, a, TAG_Z)),
        (obs.imu_h, obs.imu_jacobian(x)),
        (lambda s: obs.flow_h(s, lever, fdt), obs.flow_jacobian(x, lever, fdt)),
    ]
    for h, H in cases:
        np.testing.assert_allclose(H, central_fd(h, x), atol=1e-7)


def test_range_model_is_3d_distance():
    x = np.zeros(8)
    x[:2] = (3.0, 4.0)
    h = obs.range_h(x, np.array([[0.0, 0.0, TAG_Z + 12.0]]), TAG_Z)
    assert h[0] == pytest.approx(13.0)


def test_imu_model_rotates_world_to_body():
    x = np.zeros(8)
    x[StateIndex.AX], x[StateIndex.THETA], x[StateIndex.OMEGA] = 1.0, math.pi / 2, 0.3
    # heading +y, world acceleration +x points to the vehicle's right: body (0, −1)
    np.testing.assert_allclose(obs.imu_h(x), [0.0, -1.0, math.pi / 2, 0.3], atol=1e-12)


def test_flow_model_rigid_body_limit_and_signs():
    x = np.zeros(8)
    x[StateIndex.VX], x[StateIndex.THETA], x[StateIndex.OMEGA] = 1.0, 0.0, 0.4
    d = (0.0, 1.0)
    # u = R(θ)v + ω × d = (1, 0) + 0.4·(−1, 0)
    np.testing.assert_allclose(obs.flow_h(x, d, 1e-6), [0.6, 0.0, 0.4], atol=1e-6)
    # a forward-mounted camera (d = (1, 0)) sees a left-turn as a +y velocity
    np.testing.assert_allclose(obs.flow_h(x, (1.0, 0.0), 1e-6), [1.0, 0.4, 0.4], atol=1e-6)
    # PX4 mapping: motion along +x gives +integrated_y, along +y gives −integrated_x
    y = obs.flow_from_px4(
        np.array([-0.02]), np.array([0.05]), np.array([0.01]), np.array([0.5]), np.array([0.1])
    )
    np.testing.assert_allclose(y, [[0.25, 0.1, 0.1]])


def test_transition_and_process_noise_hand_values():
    dt, j, qa = 0.5, 0.2, 0.3
    F = transition_matrix(dt)
    expect = np.eye(8)
    expect[0, 2] = expect[1, 3] = expect[2, 4] = expect[3, 5] = expect[6, 7] = 0.5
    expect[0, 4] = expect[1, 5] = 0.125
    np.testing.assert_array_equal(F, expect)
    Q = process_noise(dt, j, qa)
    q = 0.04  # j²
    blk = q * np.array(
        [[0.5**5 / 20, 0.5**4 / 8, 0.5**3 / 6], [0.5**4 / 8, 0.5**3 / 3, 0.125], [0.5**3 / 6, 0.125, 0.5]]
    )
    np.testing.assert_allclose(Q[np.ix_([0, 2, 4], [0, 2, 4])], blk)
    np.testing.assert_allclose(Q[np.ix_([1, 3, 5], [1, 3, 5])], blk)
    np.testing.assert_allclose(Q[6:, 6:], [[0.3 * 0.125 / 3, 0.3 * 0.125], [0.3 * 0.125, 0.15]])
    assert Q[0, 1] == Q[0, 6] == Q[4, 7] == 0.0


def test_predict_equals_dense_formula_and_wraps_theta():
    rng = np.random.default_rng(3)
    x = random_state(rng)
    x[StateIndex.THETA], x[StateIndex.OMEGA] = 3.0, 2.0
    A = rng.normal(size=(8, 8))
    P = A @ A.T
    x0, P0 = x.copy(), P.copy()
    xn, Pn = predict(x, P, 0.25, 0.1, 0.5)
    F = transition_matrix(0.25)
    expect = F @ x0
    expect[6] = expect[6] - 2 * math.pi
    np.testing.assert_allclose(xn, expect)
    np.testing.assert_allclose(Pn, F @ P0 @ F.T + process_noise(0.25, 0.1, 0.5), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(x, x0)  # pure
    xs, Ps = predict(x, P, 0.0, 0.1, 0.5)
    np.testing.assert_allclose(xs, x0)
    np.testing.assert_allclose(Ps, P0)


# -------------------------------------------------------------------------------------------- IEKF


def hand_range(x, a):
    d = np.array([x[0], x[1], TAG_Z]) - a
    rho = np.linalg.norm(d, axis=1)
    H = np.zeros((a.shape[0], 8))
    H[:, 0], H[:, 1] = d[:, 0] / rho, d[:, 1] / rho
    return rho, H


def hand_ekf(x, P, y, R, a):
    h, H = hand_range(x, a)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    I_KH = np.eye(8) - K @ H
    nu = y - h
    return x + K @ nu, I_KH @ P @ I_KH.T + K @ R @ K.T, nu @ np.linalg.inv(S) @ nu


def gamma(x, xp, P, y, R, a):
    e = y - hand_range(x, a)[0]
    return e @ np.linalg.inv(R) @ e + (xp - x) @ np.linalg.inv(P) @ (xp - x)


def prior(rng):
    x = random_state(rng)
    A = rng.normal(size=(8, 8)) * 0.3
    return x, A @ A.T + 0.05 * np.eye(8)


def test_iekf_one_iteration_equals_hand_written_ekf():
    rng = np.random.default_rng(7)
    x, P = prior(rng)
    a = ANCHORS.positions()
    R = np.diag([0.01, 0.02, 0.015, 0.01])
    y = hand_range(x, a)[0] + rng.normal(0, 0.1, 4)
    res = iekf_update(x, P, y, R, ObsKind.RANGE, anchors_xyz=a, tag_z_m=TAG_Z, max_iter=1)
    xe, Pe, nis = hand_ekf(x, P, y, R, a)
    assert res.iterations == 1
    np.testing.assert_allclose(res.x, xe, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res.P, Pe, rtol=1e-9, atol=1e-12)
    assert res.nis == pytest.approx(nis, rel=1e-10)
    np.testing.assert_allclose(res.innovation, y - hand_range(x, a)[0])


def test_iekf_linear_measurement_converges_in_one_step():
    rng = np.random.default_rng(8)
    x, P = prior(rng)
    Hl = np.zeros((3, 8))
    Hl[0, 0] = Hl[1, 1] = 1.0
    Hl[2, 2], Hl[2, 7] = 0.5, -1.0
    R = np.array([0.04, 0.09, 0.01])
    y = Hl @ x + np.array([0.3, -0.2, 0.5])
    S = Hl @ P @ Hl.T + np.diag(R)
    K = P @ Hl.T @ np.linalg.inv(S)
    x_kf = x + K @ (y - Hl @ x)
    one = iekf_update(x, P, y, R, ObsKind.LINEAR, lin_H=Hl, max_iter=1)
    full = iekf_update(x, P, y, R, ObsKind.LINEAR, lin_H=Hl)
    np.testing.assert_allclose(one.x, x_kf, atol=1e-12)
    np.testing.assert_allclose(full.x, x_kf, atol=1e-12)
    # the second linearisation only confirms that Γ no longer decreases
    assert full.converged and full.iterations == 2
    np.testing.assert_allclose(full.P, (np.eye(8) - K @ Hl) @ P, atol=1e-12)


def test_iekf_lowers_cost_on_strongly_nonlinear_geometry():
    # an anchor 0.3 m from a prior that is uncertain by ~1 m: range is far from linear
    a = np.array([[5.0, 5.0, TAG_Z], [5.3, 4.0, TAG_Z], [4.0, 5.2, TAG_Z]])
    x = np.zeros(8)
    x[:2] = (5.3, 5.0)
    P = np.diag([1.0, 1.0, 1, 1, 1, 1, 1, 1])
    truth = np.array([4.4, 4.6])
    y = np.linalg.norm(np.column_stack([np.tile(truth, (3, 1)), np.full(3, TAG_Z)]) - a, axis=1)
    R = np.eye(3) * 1e-4
    ekf = iekf_update(x, P, y, R, ObsKind.RANGE, anchors_xyz=a, tag_z_m=TAG_Z, max_iter=1)
    iekf = iekf_update(x, P, y, R, ObsKind.RANGE, anchors_xyz=a, tag_z_m=TAG_Z)
    g_ekf, g_iekf = gamma(ekf.x, x, P, y, R, a), gamma(iekf.x, x, P, y, R, a)
    assert iekf.iterations > 2 and iekf.converged
    assert g_iekf < 0.1 * g_ekf
    assert np.linalg.norm(iekf.x[:2] - truth) < 0.05 < np.linalg.norm(ekf.x[:2] - truth)


def test_iekf_wraps_heading_residual():
    x = np.zeros(8)
    x[StateIndex.THETA] = -3.1
    P = np.eye(8) * 0.1
    y = np.array([0.0, 0.0, 3.1, 0.0])
    res = iekf_update(x, P, y, np.array([1e-2, 1e-2, 1e-4, 1e-4]), ObsKind.IMU)
    assert res.innovation[2] == pytest.approx(6.2 - 2 * math.pi)
    assert abs(res.innovation[2]) < 0.1
    # posterior heading between the two, across ±π, wrapped
    assert -math.pi < res.x[StateIndex.THETA] <= math.pi
    assert abs(abs(res.x[StateIndex.THETA]) - math.pi) < 0.05
    assert res.nis < 100


def test_iekf_rejects_bad_noise():
    with pytest.raises(ValueError):
        iekf_update(np.zeros(8), np.eye(8), np.zeros(4), np.zeros(4), ObsKind.IMU)


# ---------------------------------------------------------------------------------- stream makers


def range_stream(t: np.ndarray, pos: np.ndarray, anchors: Anchors, noise=None) -> RangeStream:
    a = anchors.positions()
    p3 = np.column_stack([pos, np.full(pos.shape[0], TAG_Z)])
    d = np.linalg.norm(p3[:, None, :] - a[None], axis=2)
    if noise is not None:
        d = d + noise(d.shape)
    n, m = d.shape
    return RangeStream(
        np.repeat(t, m), np.tile(anchors.anchor_id, n), d.reshape(-1), np.zeros(n * m),
        np.repeat(np.arange(n), m), np.zeros(n * m, dtype=np.int64),
    )  # fmt: skip


CIRCLE = dict(c=(10.0, 10.0), r=5.0, v=1.0)


def circle_truth(t):
    w = CIRCLE["v"] / CIRCLE["r"]
    th = w * t
    pos = np.column_stack(
        [CIRCLE["c"][0] + CIRCLE["r"] * np.sin(th), CIRCLE["c"][1] - CIRCLE["r"] * np.cos(th)]
    )
    return pos, th, w


def circle_streams(duration=60.0):
    t_u = np.arange(0, duration, 0.1)
    ranges = range_stream(t_u, circle_truth(t_u)[0], ANCHORS)
    t_i = np.arange(0.005, duration, 0.01)
    _, th, w = circle_truth(t_i)
    n = t_i.shape[0]
    z = np.zeros(n)
    wrap = (th + math.pi) % (2 * math.pi) - math.pi
    imu = ImuStream(t_i, z, np.full(n, CIRCLE["v"] * w), np.full(n, 9.81), z, z, np.full(n, w), wrap)
    t_f = np.arange(0.15, duration, 0.1)
    nf, dt, hgt, d_y = t_f.shape[0], 0.1, 0.3, 1.0
    u_x = CIRCLE["v"] - w * d_y  # exact mean body velocity of the camera at d = (0, 1)
    flow = FlowStream(
        t_f, np.full(nf, dt), np.zeros(nf), np.full(nf, u_x * dt / hgt), np.zeros(nf), np.zeros(nf),
        np.full(nf, w * dt), np.full(nf, hgt), np.full(nf, 255, dtype=np.int64),
    )  # fmt: skip
    return ranges, imu, flow


# --------------------------------------------------------------------------------------- locator


@pytest.mark.parametrize("config", ["uwb", "uwb+imu", "uwb+imu+flow"])
def test_locator_noise_free_circle_recovers_truth(config):
    ranges, imu, flow = circle_streams()
    cfg = LocatorConfig(range_sigma_m=0.01, tag_z_m=TAG_Z)
    est = run_locator(ANCHORS, ranges, imu, flow, config, cfg)
    late = est.t_s > 20.0
    pos, th, _ = circle_truth(est.t_s[late])
    err = np.hypot(est.x_m[late] - pos[:, 0], est.y_m[late] - pos[:, 1])
    assert err.max() < 5e-3, err.max()
    assert np.all(est.converged[1:])
    if config != "uwb":
        yaw_err = (est.yaw_rad[late] - th + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(yaw_err).max() < 2e-3
    assert est.counts["updates_imu"] == (0 if config == "uwb" else len(imu))
    assert est.counts["updates_flow"] == (len(flow) if config == "uwb+imu+flow" else 0)


def test_locator_nis_consistent_on_ca_truth():
    """Truth from the filter's own CA model, ranges with the assumed σ: the mean NIS of the range
    updates must lie in the 99 % band of the mean of χ²₄ samples."""
    rng = np.random.default_rng(2024)
    big = Anchors(
        np.arange(4), np.array([-20.0, 40, 40, -20]), np.array([-20.0, -20, 40, 40]), np.full(4, 2.5)
    )
    dt, steps, sigma, jerk = 0.1, 100, 0.1, 0.1
    F, Q = transition_matrix(dt)[:6, :6], process_noise(dt, jerk, 0.5)[:6, :6]
    cfg = LocatorConfig(jerk_sigma=jerk, range_sigma_m=sigma, tag_z_m=TAG_Z, init_velocity_sigma_mps=0.3,
                        init_accel_sigma_mps2=0.05)  # fmt: skip
    nis = []
    for _ in range(40):
        s = np.concatenate([[10.0, 10.0], rng.normal(0, 0.3, 2), rng.normal(0, 0.05, 2)])
        path = []
        for _ in range(steps):
            path.append(s[:2].copy())
            s = F @ s + rng.multivariate_normal(np.zeros(6), Q)
        t = np.arange(steps) * dt
        r = range_stream(t, np.array(path), big, noise=lambda shape: rng.normal(0, sigma, shape))
        est = run_locator(big, r, None, None, "uwb", cfg)
        nis.append(est.nis[1:])
    nis = np.concatenate(nis)
    n = nis.shape[0]
    lo, hi = stats.chi2.ppf([0.005, 0.995], 4 * n) / n
    assert lo < nis.mean() < hi, (lo, nis.mean(), hi)


def test_initialisation_multilateration_exact():
    truth = np.array([[3.3, 16.2]])
    r = range_stream(np.array([0.0]), truth, ANCHORS)
    fix = multilaterate(ANCHORS.positions(), r.range_m, np.full(4, 0.1), TAG_Z)
    np.testing.assert_allclose(fix[0], truth[0], atol=1e-9)
    J = (np.array([*truth[0], TAG_Z]) - ANCHORS.positions())[:, :2]
    J /= np.linalg.norm(np.array([*truth[0], TAG_Z]) - ANCHORS.positions(), axis=1)[:, None]
    np.testing.assert_allclose(fix[1], np.linalg.inv(J.T @ J / 0.01), rtol=1e-6)
    est = run_locator(ANCHORS, r, None, None, "uwb")
    assert len(est) == 1 and est.iterations[0] == 0 and np.isnan(est.nis[0])
    np.testing.assert_allclose([est.x_m[0], est.y_m[0]], truth[0], atol=1e-9)


def test_no_output_before_three_ranges_then_two_range_cycles_update():
    t = np.arange(0, 10, 0.1)
    pos = np.column_stack([5 + 0.3 * t, 8 + 0 * t])
    r = range_stream(t, pos, ANCHORS)
    cyc = r.seq
    # cycles 0-2: two ranges only; from cycle 10 on: two ranges per cycle again
    keep = ~(((cyc < 3) | (cyc >= 10)) & np.isin(r.anchor_id, ["12", "13"]))
    est = run_locator(ANCHORS, r.select(keep), None, None, "uwb")
    assert est.t_s[0] == pytest.approx(0.3)
    assert est.counts["uwb_cycles_before_init"] == 3
    assert len(est) == 100 - 3
    assert (
        np.all(np.isfinite(est.x_m)) and np.all(np.isfinite(est.cov_xx)) and np.all(np.isfinite(est.nis[1:]))
    )
    assert np.hypot(est.x_m[-1] - pos[-1, 0], est.y_m[-1] - pos[-1, 1]) < 0.05


def test_unknown_anchor_error_and_skip():
    r = range_stream(np.arange(0, 1, 0.1), np.tile([[5.0, 5.0]], (10, 1)), ANCHORS)
    ids = r.anchor_id.copy()
    ids[5] = 99
    bad = RangeStream(r.t_s, ids, r.range_m, r.rss_dbm, r.seq, r.link_class)
    with pytest.raises(DataError, match="99"):
        run_locator(ANCHORS, bad, None, None, "uwb")
    est = run_locator(ANCHORS, bad, None, None, "uwb", LocatorConfig(unknown_anchor="skip"))
    assert est.counts["ranges_unknown_anchor"] == 1 and len(est) == 10


def test_nan_and_nonpositive_ranges_skipped_and_counted():
    r = range_stream(np.arange(0, 2, 0.1), np.tile([[5.0, 5.0]], (20, 1)), ANCHORS)
    v = r.range_m.copy()
    v[[0, 1, 2, 3, 17]] = [np.nan, np.nan, -1.0, 0.0, np.inf]  # cycle 0 is entirely invalid
    est = run_locator(
        ANCHORS, RangeStream(r.t_s, r.anchor_id, v, r.rss_dbm, r.seq, r.link_class), None, None, "uwb"
    )
    assert est.counts["ranges_invalid"] == 5
    assert est.counts["uwb_cycles_empty"] == 1
    assert len(est) == 19 and np.all(np.isfinite(est.x_m))


def test_low_quality_flow_skipped_and_config_errors():
    ranges, imu, flow = circle_streams(5.0)
    q = flow.quality.copy()
    q[::2] = 0
    flow_q = FlowStream(*(getattr(flow, f) for f in FlowStream.column_names()[:-1]), q)
    est = run_locator(ANCHORS, ranges, imu, flow_q, "uwb+imu+flow")
    assert est.counts["flow_low_quality"] == int(np.count_nonzero(q == 0))
    assert est.counts["updates_flow"] == int(np.count_nonzero(q > 0))
    with pytest.raises(ForktrackError, match="unknown sensor configuration"):
        run_locator(ANCHORS, ranges, imu, flow, "lidar")
    with pytest.raises(DataError, match="imu"):
        run_locator(ANCHORS, ranges, None, None, "uwb+imu")
