"""Wheel odometry sensor (sensors/odom.py): exact model without noise, scale error, slip while
spinning, noise statistics, seeding, and odom.csv through simulate → run directory → reader."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.cli import main
from forktrack.io.run_dir import read_run_dir
from forktrack.scenario import OdomSensor, load_scenario
from forktrack.sensors.odom import simulate_odom
from forktrack.simulation import simulate_run


@pytest.fixture(scope="module")
def run_a():
    return simulate_run(load_scenario("scenario-a"), 3)


def _quiet(**kw) -> OdomSensor:
    base = dict(speed_scale_sigma=0.0, speed_noise_sigma_mps=0.0, yaw_rate_noise_sigma_radps=0.0,
                slip_speed_sigma_mps=0.0, slip_yaw_fraction=0.0)  # fmt: skip
    return OdomSensor(**(base | kw))


def test_noise_free_odometry_is_the_truth(run_a):
    truth = run_a.truth
    o = simulate_odom(truth, _quiet(), np.random.default_rng(0), step_hz=200.0)
    rows = np.searchsorted(truth.t_s, o.t_s)
    assert np.allclose(np.diff(o.t_s), 1 / 50) and o.t_s[0] == 0.0
    np.testing.assert_array_equal(o.speed_mps, truth.v_mps[rows])
    np.testing.assert_array_equal(o.yaw_rate_radps, truth.omega_radps[rows])


def test_scale_error_and_slip(run_a):
    truth = run_a.truth
    o = simulate_odom(truth, _quiet(speed_scale_error=0.05, slip_yaw_fraction=0.2), np.random.default_rng(0),
                      step_hz=200.0)  # fmt: skip
    rows = np.searchsorted(truth.t_s, o.t_s)
    v, w = truth.v_mps[rows], truth.omega_radps[rows]
    np.testing.assert_allclose(o.speed_mps, 1.05 * v, rtol=1e-12, atol=1e-15)
    spin = np.abs(w) >= 0.3
    assert spin.any() and (~spin).any()  # scenario A has spins and straight runs
    np.testing.assert_allclose(o.yaw_rate_radps[spin], 0.8 * w[spin], rtol=1e-12)
    np.testing.assert_array_equal(o.yaw_rate_radps[~spin], w[~spin])


def test_noise_statistics_and_seeding(run_a):
    truth = run_a.truth
    cfg = OdomSensor(speed_scale_sigma=0.0, slip_speed_sigma_mps=0.0, slip_yaw_fraction=0.0)
    o = simulate_odom(truth, cfg, np.random.default_rng(4), step_hz=200.0)
    rows = np.searchsorted(truth.t_s, o.t_s)
    e_v, e_w = o.speed_mps - truth.v_mps[rows], o.yaw_rate_radps - truth.omega_radps[rows]
    n = len(o)
    assert np.std(e_v) == pytest.approx(0.02, rel=5 / np.sqrt(2 * n))
    assert np.std(e_w) == pytest.approx(0.005, rel=5 / np.sqrt(2 * n))
    again = simulate_odom(truth, cfg, np.random.default_rng(4), step_hz=200.0)
    np.testing.assert_array_equal(again.speed_mps, o.speed_mps)
    other = simulate_odom(truth, cfg, np.random.default_rng(5), step_hz=200.0)
    assert not np.array_equal(other.speed_mps, o.speed_mps)


def test_odom_csv_in_run_directories(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "scenario-b", "--seed", "2", "--out", str(out)]) == 0
    assert (out / "odom.csv").read_text().splitlines()[0] == "t_s,speed_mps,yaw_rate_radps"
    got = read_run_dir(out)
    run = simulate_run(load_scenario("scenario-b"), 2)
    np.testing.assert_allclose(got.odom.speed_mps, run.odom.speed_mps, atol=5e-7)
    np.testing.assert_allclose(got.odom.t_s, run.odom.t_s, atol=5e-7)
    assert got.report.rows_kept["odom"] == len(run.odom)


def test_locate_uses_odometry_from_run_dirs_and_csv(tmp_path):
    import json

    out = tmp_path / "run"
    assert main(["simulate", "scenario-b", "--seed", "2", "--out", str(out)]) == 0
    assert main(["locate", str(out), "--config", "uwb+odom", "--out", str(tmp_path / "a")]) == 0
    info = json.loads((tmp_path / "a" / "locate.json").read_text())
    sensors = {
        line.rsplit(",", 1)[1] for line in (tmp_path / "a" / "estimate.csv").read_text().splitlines()[1:]
    }
    assert sensors == {"uwb", "odom"}
    logs = ["--ranges", str(out / "ranges.csv"), "--anchors", str(out / "anchors.csv"), "--tag-z", "1.5"]
    assert main(["locate", *logs, "--odom", str(out / "odom.csv"), "--out", str(tmp_path / "b")]) == 0
    info = json.loads((tmp_path / "b" / "locate.json").read_text())
    assert info["config"] == "uwb+odom+nlos"  # the real-log default uses every stream given
    assert main(["locate", *logs, "--config", "uwb+odom", "--out", str(tmp_path / "c")]) == 2  # no --odom
