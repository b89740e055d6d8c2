"""The measurement-model interface (forktrack.estimation.models): every registered model's
Jacobian against finite differences, the odometry model, and a new sensor registered from this
test module (no estimation file edited) running through run_locator's one event step."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from numba import njit

from forktrack.estimation import LocatorConfig, ObsKind, iekf_update, parse_config, predict, run_locator
from forktrack.estimation.models import MODEL_SIG, MeasurementModel, Rows, Sensor, registry
from forktrack.estimation.models.odom import ODOM_SPEED, ODOM_YAW_RATE, odom_rows
from forktrack.streams import Anchors, RangeStream

RNG_X = np.array([3.0, -2.0, 0.7, -0.4, 0.3, -0.2, 2.5, 0.35])
AUX = {
    "range": np.array([[0.0, 0.0, 2.5], [10.0, 1.0, 2.0], [4.0, -6.0, 3.0]]),
    "imu": np.zeros((4, 1)),
    "flow": np.full((3, 1), 0.05),
    "linear": np.arange(16, dtype=float).reshape(2, 8) / 7.0,
    "odom": np.array([[ODOM_SPEED], [ODOM_YAW_RATE]]),
}
CONSTS = {"range": [1.5], "imu": [0.0], "flow": [0.2, 1.0], "linear": [0.0], "odom": [0.0]}


@pytest.mark.parametrize("name", sorted(AUX))
def test_jacobian_matches_finite_differences(name):
    mdl = registry.model(registry.model_code(name))
    aux, consts = AUX[name], np.array(CONSTS[name], float)
    _, H = mdl.h_and_jacobian(RNG_X, aux, consts)
    eps = 1e-6
    for k in range(8):
        d = np.zeros(8)
        d[k] = eps
        hp, _ = mdl.h_and_jacobian(RNG_X + d, aux, consts)
        hm, _ = mdl.h_and_jacobian(RNG_X - d, aux, consts)
        np.testing.assert_allclose(H[:, k], (hp - hm) / (2 * eps), atol=1e-7, err_msg=f"{name} column {k}")
    # columns outside the model's declared ones are zero
    others = [k for k in range(8) if k not in mdl.cols]
    assert np.all(H[:, others] == 0)


def test_odom_model_values():
    x = RNG_X
    mdl = registry.model(ObsKind.ODOM)
    h, _ = mdl.h_and_jacobian(x, AUX["odom"], np.zeros(1))
    c, s = math.cos(x[6]), math.sin(x[6])
    assert h[0] == pytest.approx(x[2] * c + x[3] * s, abs=1e-15)  # speed along the heading
    assert h[1] == x[7]  # yaw rate


def test_odom_rows_use_the_available_component():
    rows, dropped = odom_rows(
        np.array([0.0, 0.1, 0.2, 0.3]),
        np.array([1.0, np.nan, 1.2, np.nan]),
        np.array([0.1, 0.2, np.nan, np.nan]),
        0.05**2,
        0.02**2,
    )
    assert dropped == 1 and len(rows) == 3
    np.testing.assert_array_equal(rows.bounds, [0, 2, 3, 4])
    np.testing.assert_array_equal(rows.y, [1.0, 0.1, 0.2, 1.2])
    np.testing.assert_array_equal(rows.aux[:, 0], [ODOM_SPEED, ODOM_YAW_RATE, ODOM_YAW_RATE, ODOM_SPEED])
    np.testing.assert_array_equal(rows.var, [0.05**2, 0.02**2, 0.02**2, 0.05**2])


# ---------------------------------------------------------------- a sensor registered from here


@njit(MODEL_SIG, cache=True)
def position_fix_evaluate(x, m, aux, consts, h, H):
    """A position fix: component j observes x (aux 0) or y (aux 1)."""
    for j in range(m):
        k = int(aux[j, 0])
        h[j] = x[k]
        H[j, 0] = 1.0 if k == 0 else 0.0
        H[j, 1] = 1.0 if k == 1 else 0.0


@dataclass(frozen=True)
class FixStream:
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def _prepare_fix(stream: FixStream, cfg, counts) -> Rows:
    n = len(stream)
    counts["testfix_rows"] = n
    return Rows(
        stream.t_s,
        np.arange(0, 2 * n + 1, 2, dtype=np.int64),
        np.column_stack([stream.x_m, stream.y_m]).reshape(-1),
        np.full(2 * n, 0.05**2),
        np.tile([[0.0], [1.0]], (n, 1)),
    )


FIX_MODEL = MeasurementModel("testfix", position_fix_evaluate, cols=(0, 1))
FIX_SENSOR = Sensor(
    "testfix", FIX_MODEL, prepare=_prepare_fix, consts=lambda cfg: np.zeros(1), stream="testfix"
)


def _square_run(n_cycles=60):
    a = Anchors(np.arange(4), np.array([0.0, 20, 20, 0]), np.array([0.0, 0, 20, 20]), np.full(4, 2.5))
    rng = np.random.default_rng(7)
    t = np.arange(n_cycles) * 0.1
    p = np.column_stack([5 + 0.5 * t, 5 + 0.2 * t])
    d = np.hypot(np.linalg.norm(p[:, None, :] - a.positions()[None, :, :2], axis=2), 1.5 - 2.5)
    r = d + rng.normal(0, 0.1, d.shape)
    ranges = RangeStream(
        np.repeat(t, 4),
        np.tile(a.anchor_id, n_cycles),
        r.reshape(-1),
        np.zeros(4 * n_cycles),
        np.repeat(np.arange(n_cycles), 4),
        np.zeros(4 * n_cycles, np.int64),
    )
    tf = t[5::10] + 0.05
    fixes = FixStream(tf, 5 + 0.5 * tf + 0.01, 5 + 0.2 * tf - 0.02)
    return a, ranges, fixes


def test_new_sensor_registered_from_a_test_module():
    code = registry.register_sensor(FIX_SENSOR)
    assert code >= 5 and registry.model_code("testfix") == code
    assert parse_config("uwb+imu+testfix+nlos")[0] == frozenset({"uwb", "imu", "testfix"})
    a, ranges, fixes = _square_run()
    cfg = LocatorConfig()
    est = run_locator(
        a, ranges, None, None, "uwb+testfix", cfg, streams={"testfix": fixes}, keep_covariance=True
    )
    at = np.flatnonzero(est.sensor == code)
    assert at.shape[0] == len(fixes) and est.counts["updates_testfix"] == len(fixes)
    # each fix event equals an independent IEKF update of the predicted prior with the linear model
    q_lin, q_ang = est.process_noise
    for r in at:
        dt = est.t_s[r] - est.t_s[r - 1]
        xp, Pp = predict(est.state[r - 1], est.P[r - 1], dt, math.sqrt(q_lin), q_ang)
        k = np.flatnonzero(fixes.t_s == est.t_s[r])[0]
        lin_H = np.zeros((2, 8))
        lin_H[0, 0] = lin_H[1, 1] = 1.0
        ref = iekf_update(
            xp, Pp, np.array([fixes.x_m[k], fixes.y_m[k]]), np.full(2, 0.05**2), ObsKind.LINEAR, lin_H=lin_H
        )
        np.testing.assert_allclose(est.state[r], ref.x, atol=1e-9)
        np.testing.assert_allclose(est.P[r], ref.P, atol=1e-12)
    # and the robust configurations run it through the same step
    robust = run_locator(a, ranges, None, None, "uwb+testfix+nlos", cfg, streams={"testfix": fixes})
    assert robust.counts["updates_testfix"] == len(fixes)
