"""The tag's and the IMU's horizontal lever arms on a simulated scenario-b run: the scenario →
locator adapter carries them, and modelling them (models/range.py, models/imu.py) removes the
error the simulator's geometry would otherwise leave. The paper's scenarios have zero lever arms
(their numbers are unchanged: docs/imu-bias.md)."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from forktrack.campaign import correct_range_bias, run_seed_sequence
from forktrack.estimation.locator import run_locator
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run

TAG_ARM = (0.8, 0.4)
IMU_ARM = (-1.0, 0.5)
ZERO = (0.0, 0.0)


@cache
def lever_arm_run(tag_arm, imu_arm):
    loaded = load_scenario("scenario-b")
    scn = loaded.scenario
    veh = scn.vehicle.model_copy(update={"tag_lever_arm_m": tag_arm, "imu_lever_arm_m": imu_arm})
    scn = scn.model_copy(update={"vehicle": veh})
    run = simulate_run(loaded.model_copy(update={"scenario": scn}), run_seed_sequence(11, scn.name, 0))
    return scn, run, correct_range_bias(run.ranges, run.profile)


def mean_error(run, ranges, config, cfg) -> float:
    """Mean horizontal distance [m] of the estimate from the true rotation centre at its stamps."""
    est = run_locator(run.anchors, ranges, run.imu, run.flow, config, cfg)
    tr = run.truth
    i = np.clip(np.searchsorted(tr.t_s, est.t_s - 1e-9), 0, len(tr) - 1)
    assert np.max(np.abs(tr.t_s[i] - est.t_s)) < 1e-6
    return float(np.mean(np.hypot(est.x_m - tr.x_m[i], est.y_m - tr.y_m[i])))


def test_adapter_carries_the_lever_arms():
    scn, _, _ = lever_arm_run(TAG_ARM, IMU_ARM)
    cfg = locator_config_for(scn)
    assert cfg.tag_lever_arm_m == TAG_ARM and cfg.imu_lever_arm_m == IMU_ARM


@pytest.mark.parametrize("config", ["uwb+imu", "uwb+imu+flow"])
def test_modelling_the_tag_lever_arm_removes_its_offset(config):
    """Ignored, the filter tracks the tag, |l| = 0.89 m from the centre; modelled, the error is
    the configuration's usual one."""
    scn, run, ranges = lever_arm_run(TAG_ARM, ZERO)
    cfg = locator_config_for(scn)
    modelled = mean_error(run, ranges, config, cfg)
    ignored = mean_error(run, ranges, config, dataclasses.replace(cfg, tag_lever_arm_m=ZERO))
    assert ignored > 0.5 * np.hypot(*TAG_ARM)
    assert modelled < 0.15 and modelled < 0.25 * ignored, (modelled, ignored)


def test_imu_lever_arm_centripetal_term_reduces_error():
    """An IMU 1.1 m off the centre reads −ω² r on every turn; the model's centripetal term removes
    it (the tangential α term is not modelled: constant-turn model)."""
    scn, run, ranges = lever_arm_run(ZERO, IMU_ARM)
    cfg = dataclasses.replace(locator_config_for(scn), imu_accel_sigma_mps2=0.1)
    modelled = mean_error(run, ranges, "uwb+imu", cfg)
    ignored = mean_error(run, ranges, "uwb+imu", dataclasses.replace(cfg, imu_lever_arm_m=ZERO))
    assert modelled < 0.9 * ignored, (modelled, ignored)


def test_without_a_heading_sensor_the_tag_is_tracked():
    """``uwb`` alone has no heading: the tag's lever arm is not applied (the same run as with a
    zero lever arm, bit for bit)."""
    scn, run, ranges = lever_arm_run(TAG_ARM, ZERO)
    cfg = locator_config_for(scn)
    a = run_locator(run.anchors, ranges, None, None, "uwb", cfg)
    b = run_locator(run.anchors, ranges, None, None, "uwb", dataclasses.replace(cfg, tag_lever_arm_m=ZERO))
    np.testing.assert_array_equal(a.state, b.state)
