"""The range model's specialised IEKF update (estimation/column_update.py) against the generic
kernel (estimation/iekf.py, the reference) on random problems, and against hand-checkable cases:
the same iterations, posterior state, covariance and NIS to rounding, for every column set the
locator uses (x, y; with the lever arm's θ; with the range offset b; both), batches of 1 to 9
ranges, priors near and far from the ranges' solution."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.estimation.column_update import make_range_scratch, range_columns, range_iekf
from forktrack.estimation.iekf import IekfSettings, Measurement, make_work, update_coded
from forktrack.estimation.models import registry
from forktrack.estimation.models.builtin import ObsKind

RANGE = int(ObsKind.RANGE)


def random_problem(rng, m, n, lever, offset):
    """Prior (x, P), anchors, ranges (noisy, from a true state near the prior) and constants."""
    xt = np.zeros(n)
    xt[:2] = rng.uniform(2.0, 18.0, 2)
    xt[2:4] = rng.normal(0.0, 1.0, 2)
    xt[6] = rng.uniform(-np.pi, np.pi)
    xt[7] = rng.normal(0.0, 0.3)
    rb = 8 if offset else -1
    if offset:
        xt[8] = rng.normal(0.0, 0.2)
    A = rng.normal(size=(n, n))
    P = A @ A.T * rng.uniform(0.001, 0.5) + np.eye(n) * 1e-3
    xp = xt + rng.multivariate_normal(np.zeros(n), P)
    anchors = np.column_stack([rng.uniform(0.0, 20.0, (m, 2)), rng.uniform(2.0, 4.0, m)])
    lx, ly = (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0)) if lever else (0.0, 0.0)
    c, s = np.cos(xt[6]), np.sin(xt[6])
    tag = np.array([xt[0] + lx * c - ly * s, xt[1] + lx * s + ly * c, 1.5])
    y = np.linalg.norm(anchors - tag, axis=1) + (xt[8] if offset else 0.0) + rng.normal(0.0, 0.05, m)
    var = rng.uniform(0.02, 0.1, m) ** 2
    consts = np.array([1.5, lx, ly, float(rb)])
    return xp, P, y, var, anchors, consts


def generic(xp, P, y, var, anchors, consts, max_iter=50, tol=1e-4):
    n, m = xp.shape[0], y.shape[0]
    x_out, P_out, nu = np.zeros(n), np.zeros((n, n)), np.zeros(m)
    it, conv, nis = update_coded(
        registry.model_table(), RANGE, consts, xp, P, Measurement(y, var, anchors, m),
        IekfSettings(max_iter, tol), x_out, P_out, nu, make_work(m, n),
    )  # fmt: skip
    return it, conv, nis, x_out, P_out, nu


def specialised(xp, P, y, var, anchors, consts, max_iter=50, tol=1e-4, start=0):
    """range_iekf on rows start … start+m−1 of padded tables (the locator's indexing)."""
    n, m = xp.shape[0], y.shape[0]
    pad = lambda a, v: np.concatenate([np.full((start, *a.shape[1:]), v), a])  # noqa: E731
    x_out, P_out, nu = np.zeros(n), np.zeros((n, n)), np.zeros(m)
    it, conv, nis = range_iekf(
        xp, P, pad(y, 99.0), pad(var, 1.0), np.ascontiguousarray(pad(anchors, 7.0)), start, m, consts,
        range_columns(consts, n), max_iter, tol, x_out, P_out, nu, make_range_scratch(m, n),
    )  # fmt: skip
    return it, conv, nis, x_out, P_out, nu


@pytest.mark.parametrize("lever", [False, True])
@pytest.mark.parametrize("offset", [False, True])
def test_specialised_equals_generic_on_random_problems(lever, offset):
    rng = np.random.default_rng(11 + 2 * lever + offset)
    n = 9 if offset else 8
    for trial in range(60):
        m = int(rng.integers(1, 10))
        prob = random_problem(rng, m, n, lever, offset)
        g = generic(*prob)
        s = specialised(*prob, start=int(rng.integers(0, 5)))
        assert s[0] == g[0] and s[1] == g[1], (trial, s[:2], g[:2])
        np.testing.assert_allclose(s[3], g[3], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(s[4], g[4], rtol=1e-7, atol=1e-12 * np.max(np.abs(prob[1])))
        np.testing.assert_allclose(s[2], g[2], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(s[5], g[5], rtol=0, atol=0)
        assert np.allclose(s[4], s[4].T, rtol=0, atol=0)


def test_single_linearisation_is_the_ekf():
    """max_iter = 1: one Gauss-Newton step from the prior, i.e. the EKF; checked against the
    textbook gain K = P Hᵀ (H P Hᵀ + R)⁻¹ computed here with dense numpy."""
    rng = np.random.default_rng(5)
    xp, P, y, var, anchors, consts = random_problem(rng, 4, 8, lever=False, offset=False)
    d = np.column_stack([xp[0] - anchors[:, 0], xp[1] - anchors[:, 1], 1.5 - anchors[:, 2]])
    h = np.linalg.norm(d, axis=1)
    H = np.zeros((4, 8))
    H[:, 0], H[:, 1] = d[:, 0] / h, d[:, 1] / h
    S = H @ P @ H.T + np.diag(var)
    K = P @ H.T @ np.linalg.inv(S)
    it, _, nis, x, Pp, _ = specialised(xp, P, y, var, anchors, consts, max_iter=1)
    assert it == 1
    # the one step is the EKF's Gauss-Newton target (the line search accepts the full step here)
    np.testing.assert_allclose(x, xp + K @ (y - h), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(Pp, (np.eye(8) - K @ H) @ P, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(nis, (y - h) @ np.linalg.solve(S, y - h), rtol=1e-10)


def test_columns_follow_lever_arm_and_offset():
    assert range_columns(np.array([1.5, 0.0, 0.0, -1.0]), 8) == (0, 1)
    assert range_columns(np.array([1.5, 0.3, 0.0, -1.0]), 8) == (0, 1, 6)
    assert range_columns(np.array([1.5, 0.0, 0.0, 8.0]), 9) == (0, 1, 8)
    assert range_columns(np.array([1.5, 0.0, -0.2, 8.0]), 13) == (0, 1, 6, 8)
    assert range_columns(np.array([1.5]), 9) == (0, 1, 8)  # legacy constants: b at 8 if present


def test_corrupt_prior_is_returned_unchanged():
    rng = np.random.default_rng(3)
    xp, P, y, var, anchors, consts = random_problem(rng, 4, 8, lever=True, offset=False)
    P = P.copy()
    P[0, 0] = np.nan
    it, conv, _, x, Pp, _ = specialised(xp, P, y, var, anchors, consts)
    assert it == 0 and not conv
    np.testing.assert_array_equal(x, xp)
    np.testing.assert_array_equal(Pp, P)
