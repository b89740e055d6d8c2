"""The IMU-bias block on simulated scenario-b runs (issue 11's target): the posterior b_ax, b_ay
and b_ω lie within 2σ of the values the simulator drew for the run (sensors/imu.py: constant +
dynamic bias at the last IMU sample), having shrunk far below their priors; δψ (the IMU yaw's
drift, ψ − θ) and the gyro states over seeds are overconfident (strict xfails, the reason says
why). The online locator and the smoother carry the block too.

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
YAW_DRIFT_REASON = (
    "b_ω and δψ are overconfident with the calibrated defaults: RMS z 1.91 and 3.96 over seeds "
    "14–19 (seed 18: −3.0, −7.2), δψ +2.23σ on seed 11. Cause: the position is "
    "overconfident (NEES 17.7 per degree of freedom on tuning seeds 1–6, docs/tuning.md) because the "
    "range errors are correlated in time (lag-1 autocorrelation 0.3–0.7 per anchor, B seed 1) and "
    "σ_r is white; the "
    "world velocity the flow rows compare θ with inherits it, and δψ = IMU yaw − θ. Evidence on "
    "tuning seeds 1–6 (RMS z b_ω / δψ): σ_r 0.0696 (range NIS matched) 1.93 / 4.27, σ_r 0.15 "
    "0.65 / 1.56, σ_r 0.3 0.45 / 0.36 — but σ_r 0.15 raises B's three-sensor MAE on those seeds "
    "from 0.038 to 0.047 m. "
    "The fix is a model of the correlated range error (e.g. per-anchor offset states), not a noise level. "
    "The correlated error is the bias correction's inversion error (0.058–0.099 m RMS against the "
    "sensor's white 0.021 m): corrected by the offset at the true distance instead, the same runs give "
    "RMS z 0.77 / 0.40 over seeds 14–19 and δψ +0.96σ on seed 11 (benchmarks/range_error_oracle.py, "
    "docs/tuning.md)"
)


@cache
def biased_run(seed: int):
    loaded = load_scenario("scenario-b")
    scn = loaded.scenario
    imu = scn.sensors.imu.model_copy(update={"gyro_bias_mean_radps": GYRO_BIAS_RADPS})
    flow = scn.sensors.flow.model_copy(update={"zones": []})
    scn = scn.model_copy(update={"sensors": scn.sensors.model_copy(update={"imu": imu, "flow": flow})})
    run = simulate_run(loaded.model_copy(update={"scenario": scn}), run_seed_sequence(seed, scn.name, 0))
    cfg = dataclasses.replace(locator_config_for(scn), estimate_imu_bias=True)
    ranges = correct_range_bias(run.ranges, run.profile)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, CONFIG, cfg, keep_covariance=True)
    return run, ranges, cfg, est


def drawn_biases(run, t_s: float) -> np.ndarray:
    """(b_ax, b_ay, b_ω, δψ) the simulator drew, at the last IMU sample at or before ``t_s``."""
    return run.imu_bias.filter_states(int(np.searchsorted(run.imu.t_s, t_s, side="right")) - 1)


def final_z(seed: int) -> np.ndarray:
    run, _, _, est = biased_run(seed)
    values, sigma = imu_bias_track(est)
    return (values[-1] - drawn_biases(run, est.t_s[-1])) / sigma[-1]


def test_biases_converge_to_the_drawn_values_within_2_sigma():
    """b_ax, b_ay and b_ω (the accelerometer- and gyro-bias states of issue 11's target)."""
    run, _, cfg, est = biased_run(11)
    values, sigma = imu_bias_track(est)
    truth = drawn_biases(run, est.t_s[-1])
    assert np.all(np.abs(truth[:2]) > 0.05) and abs(truth[2]) > 0.004  # the draw is not trivial
    z = (values[-1] - truth) / sigma[-1]
    assert np.all(np.abs(z[:3]) < 2.0), (values[-1], truth, sigma[-1])
    prior = [cfg.init_accel_bias_sigma_mps2] * 2
    prior += [cfg.init_gyro_bias_sigma_radps, cfg.init_imu_yaw_error_sigma_rad]
    assert np.all(sigma[-1] < np.array(prior) / np.array([10, 10, 20, 4])), sigma[-1]
    assert np.all(np.abs(values[0]) == 0)  # the prior mean: nothing was known at the start


@pytest.mark.xfail(strict=True, reason=YAW_DRIFT_REASON)
def test_yaw_drift_converges_to_the_drawn_value_within_2_sigma():
    run, _, _, est = biased_run(11)
    values, sigma = imu_bias_track(est)
    z = (values[-1, 3] - drawn_biases(run, est.t_s[-1])[3]) / sigma[-1, 3]
    assert abs(z) < 2.0, z


def test_online_locator_carries_the_block_as_the_batch():
    run, ranges, cfg, est = biased_run(11)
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


@pytest.mark.xfail(strict=True, reason=YAW_DRIFT_REASON)
def test_gyro_bias_and_yaw_drift_consistent_over_seeds():
    z = np.array([final_z(s) for s in SEEDS])
    assert np.all(np.sqrt(np.mean(z[:, 2:] ** 2, axis=0)) < 1.5), z
