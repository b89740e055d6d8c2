"""The IMU's and the flow's column kernels (estimation/step.model_event → column_update.column_iekf
with the model's own evaluate function) against the generic kernel (estimation/iekf.py, the
reference) on random problems: the same iterations and stop, posterior state, covariance and NIS
to rounding, the innovation (angle residual wrapped) exactly — for every state layout the locator
builds (the paper's 8 states; with the range offset; with the IMU-bias block; with both)."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.estimation.iekf import IekfSettings, Measurement, make_work, update_coded
from forktrack.estimation.models import registry
from forktrack.estimation.models.builtin import ObsKind
from forktrack.estimation.step import FilterSettings, kernel_columns, make_step_buffers, model_event

IMU, FLOW = int(ObsKind.IMU), int(ObsKind.FLOW)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def random_prior(rng, n):
    xt = np.zeros(n)
    xt[:2] = rng.uniform(2.0, 18.0, 2)
    xt[2:6] = rng.normal(0.0, 1.0, 4)
    xt[6] = rng.uniform(-np.pi, np.pi)  # near ±π too: the yaw residual must wrap
    xt[7] = rng.normal(0.0, 0.5)
    xt[8:] = rng.normal(0.0, 0.05, n - 8)
    A = rng.normal(size=(n, n))
    P = A @ A.T * rng.uniform(0.0005, 0.3) + np.eye(n) * 1e-4
    return xt, xt + rng.multivariate_normal(np.zeros(n), P), P


def imu_problem(rng, n):
    """An IMU row from a true state (bias block at 8 or 9 when the state has it)."""
    xt, xp, P = random_prior(rng, n)
    base = {8: -1, 9: -1, 12: 8, 13: 9}[n]
    rx, ry = rng.uniform(-1.0, 1.0, 2)
    c, s = np.cos(xt[6]), np.sin(xt[6])
    w = xt[7]
    h = np.array([c * xt[4] + s * xt[5] - w * w * rx, -s * xt[4] + c * xt[5] - w * w * ry, xt[6], w])
    if base >= 0:  # the block's order (motion.py): b_ax, b_ay, b_ω, δψ
        h += xt[base + np.array([0, 1, 3, 2])]
    y = h + rng.normal(0.0, [0.1, 0.1, 0.02, 0.01])
    y[2] = _wrap(y[2])
    var = np.array([0.3, 0.3, 0.02, 0.01]) ** 2
    return xp, P, y, var, np.zeros((4, 3)), np.array([rx, ry, float(base)])


def flow_problem(rng, n):
    xt, xp, P = random_prior(rng, n)
    dx, dy = rng.uniform(-1.0, 1.0, 2)
    c, s = np.cos(xt[6]), np.sin(xt[6])
    w = xt[7]
    h = np.array([c * xt[2] + s * xt[3] - w * dy, -s * xt[2] + c * xt[3] + w * dx, w])
    y = h + rng.normal(0.0, [0.02, 0.02, 0.01])
    aux = np.zeros((3, 3))
    aux[0, 0] = 0.1
    return xp, P, y, np.array([0.02, 0.02, 0.01]) ** 2, aux, np.array([dx, dy])


def generic(code, xp, P, y, var, aux, consts):
    n, m = xp.shape[0], y.shape[0]
    x_out, P_out, nu = np.zeros(n), np.zeros((n, n)), np.zeros(m)
    it, conv, nis = update_coded(
        registry.model_table(), code, consts, xp, P, Measurement(y, var, aux, m), IekfSettings(50, 1e-4),
        x_out, P_out, nu, make_work(m, n),
    )  # fmt: skip
    return it, conv, nis, x_out, P_out, nu


def column(code, xp, P, y, var, aux, consts):
    """model_event at its own stamp (no prediction): the column kernel alone."""
    n, m = xp.shape[0], y.shape[0]
    table = np.zeros((len(registry.model_table().ncols), 4))
    table[code, : consts.shape[0]] = consts
    cols = kernel_columns(table, n)
    kc, angle = (cols.imu, cols.imu_angle) if code == IMU else (cols.flow, cols.flow_angle)
    buf = make_step_buffers(m, aux.shape[1], n)
    x, Pc, t = xp.copy(), P.copy(), np.array([1.0])
    meas = (y, var, np.ascontiguousarray(aux))
    fs = FilterSettings(0.0, 0.0, 0.0, IekfSettings(50, 1e-4))
    out = (buf.xo, buf.Po, buf.nu, buf.rw)
    it, conv, nis = model_event(
        registry.model_table(), table, code, x, Pc, t, 1.0, 0, m, meas, kc, angle, fs, out, buf.mh, buf.mH
    )
    return it, conv, nis, x, Pc, buf.nu[:m].copy()


@pytest.mark.parametrize("n", [8, 9, 12, 13])
@pytest.mark.parametrize("code", [IMU, FLOW])
def test_column_kernel_equals_generic_on_random_problems(code, n):
    if code == FLOW and n == 13:
        pytest.skip("flow observes no optional state: n = 12 covers the bias block")
    rng = np.random.default_rng(100 * code + n)
    make = imu_problem if code == IMU else flow_problem
    wrapped = 0
    for trial in range(50):
        prob = make(rng, n)
        g = generic(code, *prob)
        c = column(code, *prob)
        assert c[0] == g[0] and c[1] == g[1], (trial, c[:2], g[:2])
        np.testing.assert_allclose(c[3], g[3], rtol=1e-9, atol=1e-9)
        # the Cholesky of C and the generic LU round differently; P⁻ − P_xo N P_xoᵀ cancels
        np.testing.assert_allclose(c[4], g[4], rtol=1e-7, atol=1e-10 * np.max(np.abs(prob[1])))
        np.testing.assert_allclose(c[2], g[2], rtol=1e-7, atol=1e-9)
        np.testing.assert_array_equal(c[5], g[5])
        assert np.array_equal(c[4], c[4].T)
        if code == IMU:
            xp, base = prob[0], int(prob[5][2])
            wrapped += abs(prob[2][2] - xp[6] - (xp[base + 3] if base >= 0 else 0.0)) > np.pi
    if code == IMU:
        assert wrapped > 0  # some innovations crossed ±π, so the wrapping was exercised


def test_columns_of_each_layout():
    table = np.zeros((len(registry.model_table().ncols), 4))
    assert kernel_columns(table, 8).imu == (4, 5, 6, 7)
    assert kernel_columns(table, 12).imu == (4, 5, 6, 7, 8, 9, 10, 11)
    assert kernel_columns(table, 13).imu == tuple(range(4, 13))
    # a run without the IMU passes the state length an IMU run of its configuration has
    assert kernel_columns(table, 8, 12).imu == (4, 5, 6, 7, 8, 9, 10, 11)
    assert kernel_columns(table, 9).flow == (2, 3, 6, 7)
    assert kernel_columns(table, 8).imu_angle == 2
    assert kernel_columns(table, 8).flow_angle == -1 and kernel_columns(table, 8).range_angle == -1


def test_runs_with_and_without_the_imu_share_one_loop():
    """A run without the IMU gets the IMU columns its configuration gives a run with one (the
    loop's compiled specialisation is chosen by the tuples' lengths)."""
    from forktrack.estimation import LocatorConfig
    from forktrack.estimation.locator import prepare_run
    from forktrack.precompile import synthetic_streams

    anchors, ranges, imu, flow = synthetic_streams()
    for bias in (False, True):
        cfg = LocatorConfig(estimate_imu_bias=bias)
        cols = {c: prepare_run(anchors, ranges, imu, flow, c, cfg).kernel.cols for c in ("uwb", "uwb+imu")}
        assert cols["uwb"].imu == cols["uwb+imu"].imu
        assert len(cols["uwb"].imu) == (8 if bias else 4)
