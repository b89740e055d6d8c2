"""The optional states' layout (motion.StateLayout) and the models that read it: finite-difference
Jacobians of the range model (tag lever arm) and the IMU model (lever arm, bias block) at general
states in every layout, the explicit indices (an IMU bias at index 8 is never the range offset),
and the prediction of the IMU-bias block against a dense F P Fᵀ + Q built by hand."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.estimation import LocatorConfig
from forktrack.estimation.locator import consts_table, filter_settings
from forktrack.estimation.models import registry
from forktrack.estimation.models.builtin import ObsKind, builtin_aux
from forktrack.estimation.motion import (
    IMU_BIAS_W,
    IMU_YAW_ERROR,
    AugmentedNoise,
    StateLayout,
    predict_inplace,
    transition_matrix,
    transition_rows,
)

LAYOUTS = [StateLayout(rb, ib) for rb in (False, True) for ib in (False, True)]
ANCHORS = np.array([[0.0, 0.0, 2.5], [20.0, 0.0, 3.0], [20.0, 15.0, 2.0], [0.0, 15.0, 2.8]])
TAG_ARM = (0.6, -0.35)
IMU_ARM = (-0.8, 0.45)


def general_state(layout: StateLayout, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = np.concatenate([[6.0, 4.0], rng.normal(0, 1, 4), [2.1, -0.4]])
    extra = rng.normal(0, 0.1, layout.n - 8)
    return np.concatenate([x, extra])


def fd_jacobian(mdl, x, aux, consts, eps=1e-6):
    cols = []
    for k in range(x.shape[0]):
        e = np.zeros_like(x)
        e[k] = eps
        hp = mdl.h_and_jacobian(x + e, aux, consts)[0]
        hm = mdl.h_and_jacobian(x - e, aux, consts)[0]
        cols.append((hp - hm) / (2 * eps))
    return np.column_stack(cols)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("arm", [(0.0, 0.0), TAG_ARM])
def test_range_jacobian_matches_finite_differences(layout, arm):
    mdl = registry.model(ObsKind.RANGE)
    aux, consts = builtin_aux(ObsKind.RANGE, 4, ANCHORS, 1.5, layout=layout, tag_lever_arm_m=arm)
    x = general_state(layout)
    h, H = mdl.h_and_jacobian(x, aux, consts)
    np.testing.assert_allclose(H, fd_jacobian(mdl, x, aux, consts), atol=1e-8)
    # h by hand: tag at p + R(θ)ᵀ l
    c, s = np.cos(x[6]), np.sin(x[6])
    tag = np.array([x[0] + c * arm[0] - s * arm[1], x[1] + s * arm[0] + c * arm[1], 1.5])
    want = np.linalg.norm(tag - ANCHORS, axis=1) + (x[8] if layout.range_bias else 0.0)
    np.testing.assert_allclose(h, want, rtol=1e-13)
    assert (np.abs(H[:, 6]) > 1e-3).all() == (arm != (0.0, 0.0))


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("arm", [(0.0, 0.0), IMU_ARM])
def test_imu_jacobian_matches_finite_differences(layout, arm):
    mdl = registry.model(ObsKind.IMU)
    aux, consts = builtin_aux(ObsKind.IMU, 4, layout=layout, imu_lever_arm_m=arm)
    x = general_state(layout)
    h, H = mdl.h_and_jacobian(x, aux, consts)
    np.testing.assert_allclose(H, fd_jacobian(mdl, x, aux, consts), atol=1e-8)
    c, s, w = np.cos(x[6]), np.sin(x[6]), x[7]
    want = np.array([c * x[4] + s * x[5] - w * w * arm[0], -s * x[4] + c * x[5] - w * w * arm[1], x[6], w])
    if layout.imu_bias:
        b = layout.imu_base
        want += [x[b], x[b + 1], x[b + IMU_YAW_ERROR], x[b + IMU_BIAS_W]]
    np.testing.assert_allclose(h, want, rtol=1e-13)


def test_range_offset_and_imu_bias_are_never_confused():
    """State 8 is b_ax without the range offset: the range model ignores it; with both, the range
    model reads 8 and the IMU model 9…12 only."""
    rng_m, imu_m = registry.model(ObsKind.RANGE), registry.model(ObsKind.IMU)
    imu_only, both = StateLayout(False, True), StateLayout(True, True)
    x = general_state(imu_only)
    aux, consts = builtin_aux(ObsKind.RANGE, 4, ANCHORS, 1.5, layout=imu_only)
    h, H = rng_m.h_and_jacobian(x, aux, consts)
    x2 = x.copy()
    x2[8] += 0.7
    np.testing.assert_array_equal(rng_m.h_and_jacobian(x2, aux, consts)[0], h)
    assert np.all(H[:, 8:] == 0)
    xb = general_state(both)
    aux, consts = builtin_aux(ObsKind.RANGE, 4, ANCHORS, 1.5, layout=both)
    _, Hb = rng_m.h_and_jacobian(xb, aux, consts)
    assert np.all(Hb[:, 8] == 1) and np.all(Hb[:, 9:] == 0)
    aux, consts = builtin_aux(ObsKind.IMU, 4, layout=both)
    _, Hi = imu_m.h_and_jacobian(xb, aux, consts)
    assert np.all(Hi[:, 8] == 0)
    np.testing.assert_array_equal(Hi[:, 9:], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]])


def test_consts_table_carries_lever_arms_and_layout():
    cfg = LocatorConfig(tag_lever_arm_m=TAG_ARM, imu_lever_arm_m=IMU_ARM, tag_z_m=1.2)
    tab = consts_table(cfg, ["uwb", "imu"], StateLayout(False, True))
    np.testing.assert_array_equal(tab[ObsKind.RANGE, :4], [1.2, *TAG_ARM, -1])
    np.testing.assert_array_equal(tab[ObsKind.IMU, :3], [*IMU_ARM, 8])
    tab = consts_table(cfg, ["uwb", "imu"], StateLayout(True, True))
    assert tab[ObsKind.RANGE, 3] == 8 and tab[ObsKind.IMU, 2] == 9


def dense_F_Q(layout: StateLayout, dt, cfg):
    """F and Q of the full layout by hand (motion.py's docstring)."""
    n = layout.n
    F = np.eye(n)
    F[:8, :8] = transition_matrix(dt)
    Q = np.zeros((n, n))
    q = cfg.jerk_sigma**2
    qa = np.array(
        [[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2], [dt**3 / 6, dt**2 / 2, dt]]
    )
    for p in range(2):
        idx = [p, p + 2, p + 4]
        Q[np.ix_(idx, idx)] = q * qa
    Q[6:8, 6:8] = cfg.yaw_accel_density * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    if layout.range_bias:
        Q[8, 8] = cfg.range_bias_rw_density * dt
    if layout.imu_bias:
        b = layout.imu_base
        w, e = b + IMU_BIAS_W, b + IMU_YAW_ERROR
        F[e, w] = dt
        Q[b, b] = Q[b + 1, b + 1] = cfg.accel_bias_rw_density * dt
        qg = cfg.gyro_bias_rw_density
        Q[w, w] = qg * dt
        Q[w, e] = Q[e, w] = qg * dt**2 / 2
        Q[e, e] = qg * dt**3 / 3 + cfg.imu_yaw_error_rw_density * dt
    return F, Q


@pytest.mark.parametrize("layout", LAYOUTS)
def test_prediction_equals_dense_F_P_Ft_plus_Q(layout):
    cfg = LocatorConfig(accel_bias_rw_density=2e-4, gyro_bias_rw_density=3e-5, imu_yaw_error_rw_density=1e-4)
    rng = np.random.default_rng(5)
    n, dt = layout.n, 0.37
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    x = general_state(layout)
    F, Q = dense_F_Q(layout, dt, cfg)
    fs = filter_settings(cfg, layout)
    assert isinstance(fs.q_bias, AugmentedNoise) == layout.imu_bias
    xn, Pn = x.copy(), P.copy()
    predict_inplace(xn, Pn, dt, fs.q_lin, fs.q_ang, fs.q_bias)
    want = F @ x
    want[6] = (want[6] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(xn, want, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(Pn, F @ P @ F.T + Q, rtol=1e-12, atol=1e-12)
    M = P.copy()
    transition_rows(M, dt, fs.q_bias)
    np.testing.assert_allclose(M, F @ P, rtol=1e-12, atol=1e-12)


def test_imu_bias_keys_validate():
    with pytest.raises(Exception, match="must be >= 0"):
        LocatorConfig(gyro_bias_rw_density=-1.0)
    with pytest.raises(Exception, match="must be > 0"):
        LocatorConfig(init_gyro_bias_sigma_radps=0.0)
