"""The incremental locator (forktrack.estimation.online) against the batch run_locator."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.campaign import correct_range_bias
from forktrack.channel import get_profile
from forktrack.estimation import LocatorConfig, run_locator
from forktrack.estimation.online import OnlineLocator, Step, run_online
from forktrack.io.run_dir import read_run_dir


@pytest.fixture(scope="module")
def run_b(tmp_path_factory):
    from forktrack.cli import main

    out = tmp_path_factory.mktemp("online") / "run-b"
    assert main(["simulate", "scenario-b", "--seed", "1", "--out", str(out)]) == 0
    return read_run_dir(out)


def _cfg(inputs) -> LocatorConfig:
    return LocatorConfig(
        tag_z_m=inputs.meta["tag_z_m"], flow_lever_arm_m=tuple(inputs.meta["flow_lever_arm_m"])
    )


@pytest.mark.parametrize(
    "config", ["uwb", "uwb+imu", "uwb+imu+flow", "uwb+nlos", "uwb+imu+flow+nlos", "uwb+gate"]
)
def test_online_matches_run_locator(run_b, config):
    inp, cfg = run_b, _cfg(run_b)
    prof = get_profile(inp.meta["profile"])
    batch = run_locator(inp.anchors, correct_range_bias(inp.ranges, prof), inp.imu, inp.flow, config, cfg)
    online = run_online(inp.anchors, inp.ranges, inp.imu, inp.flow, config, cfg, profile=prof)
    assert len(online) == len(batch) > 700
    np.testing.assert_array_equal(online.t_s, batch.t_s)
    np.testing.assert_array_equal(online.sensor, batch.sensor)
    np.testing.assert_allclose(online.state, batch.state, rtol=0, atol=1e-9)
    for a, b in ((online.cov_xx, batch.cov_xx), (online.cov_xy, batch.cov_xy), (online.cov_yy, batch.cov_yy)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(online.iterations, batch.iterations)
    for key in ("updates_uwb", "updates_imu", "updates_flow", "not_converged", "update_failed"):
        assert online.counts[key] == batch.counts[key], key
    if "flow" in config:  # the same flow rows screened out as outliers (scenario-b's glossy strip)
        assert online.counts["flow_outliers"] == batch.counts["flow_outliers"] > 0


def test_online_init_late_and_unknown_anchor(run_b):
    inp = run_b
    loc = OnlineLocator(inp.anchors, "uwb+imu", LocatorConfig(unknown_anchor="skip"))
    assert loc.add_imu(0.0, 0.0, 0.0, 0.3, 0.0) == Step.SKIPPED  # before init: seeds θ only
    assert loc.add_cycle(0.0, np.array(["1", "2"]), np.array([4.0, 9.0])) == Step.SKIPPED  # < 3 ranges
    r = inp.ranges
    s = r.seq == r.seq[0]
    assert loc.add_cycle(0.1, r.anchor_id[s], r.range_m[s]) == Step.INIT
    assert loc.x[6] == 0.3 and loc.t == 0.1
    assert loc.add_imu(0.1, 0.0, 0.0, 0.25, 0.0) == Step.REVISED and loc.x[6] == 0.25
    assert loc.add_cycle(0.2, np.append(r.anchor_id[s], 99), np.append(r.range_m[s], 5.0)) == Step.UPDATE
    assert loc.counts["ranges_unknown_anchor"] == 1
    assert loc.add_imu(0.15, 0.0, 0.0, 0.25, 0.0) == Step.LATE and loc.counts["late"] == 1
    assert loc.add_imu(0.3, np.nan, 0.0, 0.25, 0.0) == Step.SKIPPED and loc.counts["imu_rows_invalid"] == 1
    assert loc.add_flow(0.3, 0.0, 0.0, 0.0, 0.5, 0.05, 200) == Step.SKIPPED  # flow not in "uwb+imu"
    loc.reset()
    assert not loc.initialised and loc.add_imu(0.0, 0.0, 0.0, 0.0, 0.0) == Step.SKIPPED


def test_ros_settings_accept_robust_configs():
    from forktrack.errors import ForktrackError
    from forktrack.ros.pipeline import Settings

    s = Settings(config="uwb+imu+flow+nlos")
    s.validate()
    assert set(s.topic_candidates()) >= {"uwb", "imu", "flow"}
    for bad in ("uwb+cls", "uwb+bogus", "imu"):
        with pytest.raises(ForktrackError):
            Settings(config=bad).validate()
