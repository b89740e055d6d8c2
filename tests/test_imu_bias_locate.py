"""`forktrack locate --locator-config` with ``estimate_imu_bias: true`` on a simulated run: the
last IMU-bias estimate lands in locate.json, near the biases the run's simulator drew (the run's
seed, re-simulated here), and a run without the key has no such entry."""

from __future__ import annotations

import json

import numpy as np

from forktrack.cli import main
from forktrack.estimation.augmented import IMU_BIAS_NAMES
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def test_locate_reports_the_imu_bias(tmp_path):
    run = tmp_path / "run"
    assert main(["simulate", "scenario-b", "--seed", "2", "--out", str(run)]) == 0
    cfg = tmp_path / "loc.yaml"
    cfg.write_text("locator:\n  estimate_imu_bias: true\n")
    out = tmp_path / "o"
    args = ["locate", str(run), "--config", "uwb+imu+flow", "--out", str(out)]
    assert main([*args, "--locator-config", str(cfg)]) == 0
    info = json.loads((out / "locate.json").read_text())
    assert info["locator"]["estimate_imu_bias"] is True
    assert set(info["imu_bias"]) == set(IMU_BIAS_NAMES)
    meta = json.loads((run / "meta.json").read_text())
    loaded = load_scenario("scenario-b")
    drawn = simulate_run(loaded, meta["seed"]).imu_bias  # as `forktrack simulate` drew it
    b = info["imu_bias"]
    est = [b["accel_bias_x_mps2"], b["accel_bias_y_mps2"]]
    np.testing.assert_allclose(est, drawn.accel_mps2[:2], atol=0.02)  # the dynamic bias moves it ~0.01
    assert np.sign(b["accel_bias_x_mps2"]) == np.sign(drawn.accel_mps2[0])
    assert main([*args[:-1], str(tmp_path / "plain")]) == 0
    assert "imu_bias" not in json.loads((tmp_path / "plain" / "locate.json").read_text())
