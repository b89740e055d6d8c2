"""Noise calibration for consistency (forktrack.commands.noise_calibration): stage 1 recovers the
simulated sensors' own levels, stage 2 is a fixed point that does not depend on where it starts,
and forktrack tune --calibrate searches only the fields it did not calibrate."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forktrack.campaign import run_seed_sequence
from forktrack.cli import main
from forktrack.commands.noise_calibration import (
    CALIBRATED_FIELDS,
    MATCHED_FIELDS,
    calibrate_noise,
    match_consistency,
    measured_levels,
)
from forktrack.commands.tune import tune
from forktrack.errors import ForktrackError
from forktrack.estimation import LocatorConfig
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run

SEEDS = [1, 2]


def test_measured_levels_are_the_simulated_sensors():
    """The gyro σ is the IMU's white noise (its bias, 7.5e-6 rad/s, is negligible); the IMU yaw σ
    is the RMS of the yaw error the simulator drew (alignment offset + integrated gyro error,
    read from its truth record, not from the streams); the quality law explains the camera's
    velocity error to within 15 % in variance, leaving a σ_0 below the law's 13 mm/s at q 200."""
    values, fig = measured_levels(["scenario-b"], SEEDS)
    loaded = load_scenario("scenario-b")
    imu = loaded.scenario.sensors.imu
    assert values["imu_gyro_sigma_radps"] == pytest.approx(imu.gyro_noise_sigma_radps, rel=0.1)
    drawn = [simulate_run(loaded, run_seed_sequence(s, loaded.name, 0)).imu_bias.yaw_error_rad for s in SEEDS]
    assert values["imu_yaw_sigma_rad"] == pytest.approx(
        np.sqrt(np.mean(np.concatenate(drawn) ** 2)), rel=0.02
    )
    assert 0.95 < fig["flow_law_mean_z2"] < 1.15
    assert 1e-3 <= values["flow_velocity_sigma_mps"] < 0.01
    assert fig["replays"] == len(SEEDS)


def test_consistency_match_is_a_fixed_point_from_any_start():
    """Started from the old MAE-tuned levels and from a start 3× off in every matched field, the
    match ends at the same values, with range NIS, flow NIS and acceleration NEES per degree of
    freedom within its tolerance of 1."""
    values, _ = measured_levels(["scenario-b"], SEEDS)
    a = dataclasses.replace(LocatorConfig(), **values)
    off = dict(range_sigma_m=3 * a.range_sigma_m, imu_accel_sigma_mps2=a.imu_accel_sigma_mps2 / 3,
               jerk_sigma=3 * a.jerk_sigma)  # fmt: skip
    b = dataclasses.replace(a, **off)
    ra, fa, _ = match_consistency(a, SEEDS)
    rb, _, hist = match_consistency(b, SEEDS)
    for f in MATCHED_FIELDS:
        assert getattr(ra, f) == pytest.approx(getattr(rb, f), rel=0.03), f
    for k in ("range_per_dof", "flow_per_dof", "accel_per_dof"):
        assert abs(fa[k] - 1) < 0.01, (k, fa[k])
    assert len(hist) > 1 and abs(hist[0]["range_per_dof"] - 1) > 0.5  # the start was off


def test_tune_calibrate_searches_only_the_rest():
    kw = dict(configs=["uwb+imu+flow+nlos"], trials=2, seeds=[1], holdout_runs=1, calibrate=True)
    res = tune(["scenario-b"], params=["robust.huber_k"], **kw)
    cal = calibrate_noise(["scenario-b"], [1])
    assert res.calibration is not None and res.calibration.values == cal.values
    assert set(res.params) == set(CALIBRATED_FIELDS) | {"robust.huber_k"}
    assert all(res.params[f] == cal.values[f] for f in CALIBRATED_FIELDS)
    assert all(set(t) - {"number", "objective", "score_m"} == {"robust.huber_k"} for t in res.trials)
    assert res.provenance["calibrated"] == sorted(CALIBRATED_FIELDS)
    with pytest.raises(ForktrackError, match="calibrated"):
        tune(["scenario-b"], params=["jerk_sigma"], **kw)


def test_cli_refuses_a_calibrated_field_in_params(tmp_path, capsys):
    out = tmp_path / "l.yaml"
    args = ["tune", "scenario-b", "--out", str(out), "--trials", "1", "--calibrate", "--params", "jerk_sigma"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "calibrated" in err and "--params" in err
    assert not out.exists()
