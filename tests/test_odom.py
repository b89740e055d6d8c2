"""Wheel odometry in the locator (``odom`` configurations): a truck speed / yaw-rate stream made
from the simulated truth with a 2 % scale error and white noise (seeded) improves on UWB alone and
on UWB + IMU; a speed-only stream (yaw rate NaN) is used alone (with the IMU's heading); online
equals batch."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.campaign import correct_range_bias
from forktrack.channel import get_profile
from forktrack.errors import DataError
from forktrack.estimation import LocatorConfig, run_locator
from forktrack.estimation.online import run_online
from forktrack.io.run_dir import read_run_dir
from forktrack.metrics import position_errors
from forktrack.streams import OdomStream


@pytest.fixture(scope="module")
def run_b(tmp_path_factory):
    from forktrack.cli import main

    out = tmp_path_factory.mktemp("odom") / "run-b"
    assert main(["simulate", "scenario-b", "--seed", "1", "--out", str(out)]) == 0
    inp = read_run_dir(out)
    tr = inp.truth
    rng = np.random.default_rng(np.random.SeedSequence(5))
    t = np.arange(tr.t_s[0], tr.t_s[-1], 0.05)
    speed = np.interp(t, tr.t_s, tr.v_mps) * 1.02 + rng.normal(0, 0.03, t.shape)
    yaw_rate = np.interp(t, tr.t_s, tr.omega_radps) + rng.normal(0, 0.01, t.shape)
    cfg = LocatorConfig(tag_z_m=inp.meta["tag_z_m"], flow_lever_arm_m=tuple(inp.meta["flow_lever_arm_m"]))
    ranges = correct_range_bias(inp.ranges, get_profile(inp.meta["profile"]))
    return inp, ranges, OdomStream(t, speed, yaw_rate), cfg


def _mae(est, truth) -> float:
    at = est.sensor == 0
    e, _ = position_errors(est.t_s[at], est.x_m[at], est.y_m[at], truth.t_s, truth.x_m, truth.y_m)
    return float(np.mean(e))


def test_odometry_beats_uwb_and_imu(run_b):
    inp, ranges, odom, cfg = run_b
    mae = {
        c: _mae(run_locator(inp.anchors, ranges, inp.imu, inp.flow, c, cfg, odom=odom), inp.truth)
        for c in ("uwb", "uwb+imu", "uwb+odom", "uwb+imu+odom")
    }
    assert mae["uwb+odom"] < 0.85 * mae["uwb"]
    assert mae["uwb+odom"] < mae["uwb+imu"]
    assert mae["uwb+imu+odom"] < mae["uwb+imu"]


def test_speed_only_odometry(run_b):
    inp, ranges, odom, cfg = run_b
    speed_only = OdomStream(odom.t_s, odom.speed_mps, np.full(len(odom), np.nan))
    est = run_locator(inp.anchors, ranges, inp.imu, None, "uwb+imu+odom", cfg, odom=speed_only)
    assert est.counts["updates_odom"] == len(odom) - est.counts["odom_before_init"]
    assert est.counts["odom_rows_invalid"] == 0
    # the speed alone needs a heading from elsewhere (here the IMU): it still helps
    ref = run_locator(inp.anchors, ranges, inp.imu, None, "uwb+imu", cfg)
    assert _mae(est, inp.truth) < _mae(ref, inp.truth)
    with pytest.raises(DataError, match="odom"):
        run_locator(inp.anchors, ranges, None, None, "uwb+odom", cfg)


def test_online_odometry_equals_batch(run_b):
    inp, ranges, odom, cfg = run_b
    batch = run_locator(inp.anchors, ranges, inp.imu, None, "uwb+imu+odom+nlos", cfg, odom=odom)
    online = run_online(inp.anchors, ranges, inp.imu, None, "uwb+imu+odom+nlos", cfg, odom=odom)
    np.testing.assert_array_equal(online.sensor, batch.sensor)
    np.testing.assert_allclose(online.state, batch.state, rtol=0, atol=1e-9)
