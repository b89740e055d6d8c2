"""The IMU-bias block on simulated scenario-b runs (issue 11's target): the posterior b_ax, b_ay
and b_ω lie within 2σ of the values the simulator drew for the run (sensors/imu.py: constant +
dynamic bias at the last IMU sample), having shrunk far below their priors; δψ (the IMU yaw's
drift, ψ − θ) and the gyro states are consistent over seeds with the anchor offsets
(estimation/anchor_offsets.py) and over-confident without them. The online locator and the
smoother carry the block too.

The run: scenario-b's uniform floor (as tests/test_flow_consistency.py: the floor zones' outlier
frames are a flow-weighting question), the paper's accelerometer bias |0.1| ± 0.01 m/s², and a
gyro bias of |0.005| rad/s (an uncalibrated MEMS gyro; the paper's 7.5e-6 rad/s is below what the
filter can resolve, σ ≈ 9e-5 rad/s, and would make the gyro check empty)."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from forktrack.campaign import correct_range_bias, run_seed_sequence
from forktrack.estimation.augmented import imu_bias_track
from forktrack.estimation.locator import run_locator
from forktrack.estimation.online import run_online
from forktrack.estimation.smoother import smooth
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run

GYRO_BIAS_RADPS = 0.005
CONFIG = "uwb+imu+flow"


@cache
def biased_run(seed: int, offsets: bool = False):
    """Replay 0 of the uniform-floor, gyro-biased scenario-b and its estimate with the IMU-bias
    block, and with the anchor offsets when ``offsets`` (estimation/anchor_offsets.py)."""
    loaded = load_scenario("scenario-b")
    scn = loaded.scenario
    imu = scn.sensors.imu.model_copy(update={"gyro_bias_mean_radps": GYRO_BIAS_RADPS})
    flow = scn.sensors.flow.model_copy(update={"zones": []})
    scn = scn.model_copy(update={"sensors": scn.sensors.model_copy(update={"imu": imu, "flow": flow})})
    run = simulate_run(loaded.model_copy(update={"scenario": scn}), run_seed_sequence(seed, scn.name, 0))
    cfg = dataclasses.replace(
        locator_config_for(scn), estimate_imu_bias=True, estimate_anchor_offsets=offsets
    )
    ranges = correct_range_bias(run.ranges, run.profile)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, CONFIG, cfg, keep_covariance=True)
    return run, ranges, cfg, est


def drawn_biases(run, t_s: float) -> np.ndarray:
    """(b_ax, b_ay, b_ω, δψ) the simulator drew, at the last IMU sample at or before ``t_s``."""
    return run.imu_bias.filter_states(int(np.searchsorted(run.imu.t_s, t_s, side="right")) - 1)


def final_z(seed: int, offsets: bool = False) -> np.ndarray:
    run, _, _, est = biased_run(seed, offsets)
    values, sigma = imu_bias_track(est)
    return (values[-1] - drawn_biases(run, est.t_s[-1])) / sigma[-1]


@pytest.mark.parametrize("offsets", [False, True])
def test_biases_converge_to_the_drawn_values_within_2_sigma(offsets):
    """b_ax, b_ay and b_ω (the accelerometer- and gyro-bias states of issue 11's target), with
    and without the anchor offsets."""
    run, _, cfg, est = biased_run(11, offsets)
    values, sigma = imu_bias_track(est)
    truth = drawn_biases(run, est.t_s[-1])
    assert np.all(np.abs(truth[:2]) > 0.05) and abs(truth[2]) > 0.004  # the draw is not trivial
    z = (values[-1] - truth) / sigma[-1]
    assert np.all(np.abs(z[:3]) < 2.0), (values[-1], truth, sigma[-1])
    prior = [cfg.init_accel_bias_sigma_mps2] * 2
    prior += [cfg.init_gyro_bias_sigma_radps, cfg.init_imu_yaw_error_sigma_rad]
    assert np.all(sigma[-1] < np.array(prior) / np.array([10, 10, 20, 4])), sigma[-1]
    assert np.all(np.abs(values[0]) == 0)  # the prior mean: nothing was known at the start


def test_yaw_drift_converges_to_the_drawn_value_within_2_sigma():
    """δψ with the anchor offsets: the range errors' correlated part in states, the filter no
    longer takes it for information (docs/tuning.md; without them δψ is at +2.23σ here)."""
    run, _, _, est = biased_run(11, offsets=True)
    values, sigma = imu_bias_track(est)
    z = (values[-1, 3] - drawn_biases(run, est.t_s[-1])[3]) / sigma[-1, 3]
    assert abs(z) < 2.0, z


@pytest.mark.parametrize("offsets", [False, True])
def test_online_locator_carries_the_block_as_the_batch(offsets):
    run, ranges, cfg, est = biased_run(11, offsets)
    on = run_online(run.anchors, ranges, run.imu, run.flow, CONFIG, cfg)
    assert on.layout == est.layout and on.state.shape == est.state.shape
    np.testing.assert_allclose(on.state[-1], est.state[-1], rtol=1e-9, atol=1e-12)


def test_smoother_propagates_the_biases_back():
    """The biases are near-constant: smoothed, the first row knows (nearly) what the last does."""
    run, _, _, est = biased_run(11)
    sm = smooth(est)
    values, sigma = imu_bias_track(sm)
    _, sigma_f = imu_bias_track(est)
    assert sm.counts["smoother_not_pd"] == 0
    assert np.all(sigma[0, :3] < 0.1 * sigma_f[0, :3])
    truth0 = drawn_biases(run, sm.t_s[0])
    assert np.all(np.abs(values[0, :2] - truth0[:2]) < 3 * sigma[0, :2])


SEEDS = range(14, 20)


def test_accelerometer_biases_consistent_over_seeds():
    """Over six more runs the accelerometer biases' normalised errors have RMS ≤ 1.5."""
    z = np.array([final_z(s) for s in SEEDS])
    assert np.all(np.sqrt(np.mean(z[:, :2] ** 2, axis=0)) < 1.5), z


def test_gyro_bias_and_yaw_drift_consistent_over_seeds():
    """With the anchor offsets, b_ω and δψ over six more runs: RMS z ≤ 1.5 (0.47 / 0.51 when
    written)."""
    z = np.array([final_z(s, offsets=True) for s in SEEDS])
    assert np.all(np.sqrt(np.mean(z[:, 2:] ** 2, axis=0)) < 1.5), z


def test_white_range_errors_leave_the_yaw_drift_over_confident():
    """Why the anchor offsets exist: taking the corrected ranges' errors as white (σ_r the whole
    error's, the calibrated default) leaves δψ over-confident on the same runs — RMS z 3.96 when
    written (seed 18: −7.2σ). The correlated error is the bias correction's inversion error
    (channel/correction_error.py; benchmarks/range_error_oracle.py)."""
    z = np.array([final_z(s) for s in SEEDS])
    assert np.sqrt(np.mean(z[:, 3] ** 2)) > 2.0, z
