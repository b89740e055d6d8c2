"""Campaigns: seed tree, reproducibility across worker counts, the paper's qualitative results on a
small campaign, range-bias correction, stable summary keys, interrupt safety."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack import campaign as campaign_mod
from forktrack.campaign import correct_range_bias, run_campaign, run_seed_sequence
from forktrack.channel import ChannelProfile
from forktrack.cli import main
from forktrack.errors import ForktrackError
from forktrack.report.campaign_report import summary_dict, write_campaign_outputs
from forktrack.streams import RangeStream

CONFIGS = ["uwb", "uwb+imu", "uwb+imu+flow"]


@pytest.fixture(scope="module")
def small():
    return run_campaign(["scenario-a", "scenario-b"], runs=3, configs=CONFIGS, seed=11, workers=1)


def test_seed_tree_is_independent_of_run_count_and_order():
    a = run_seed_sequence(5, "scenario-a", 2).generate_state(4)
    b = run_seed_sequence(5, "scenario-a", 2).generate_state(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, run_seed_sequence(5, "scenario-b", 2).generate_state(4))
    assert not np.array_equal(a, run_seed_sequence(5, "scenario-a", 3).generate_state(4))
    assert not np.array_equal(a, run_seed_sequence(6, "scenario-a", 2).generate_state(4))


def test_paper_ordering_on_a_small_campaign(small):
    """Scenario B: UWB-only MAE < 0.15 m (paper: < 0.1 m). Scenario A: the three-sensor MAE is
    below the UWB-only MAE (paper: < 0.2 m vs > 1 m)."""
    b = small.scenarios["scenario-b"]
    a = small.scenarios["scenario-a"]
    assert b.config_summary("uwb")["mae_m"] < 0.15
    assert a.config_summary("uwb+imu+flow")["mae_m"] < a.config_summary("uwb")["mae_m"]
    assert b.link_time_fraction()["los"] == 1.0
    assert a.link_time_fraction()["nlos_hard"] > 0.03


def test_summary_keys_are_stable(small):
    s = summary_dict(small)
    assert set(s) >= {"scenarios", "seed", "versions"}
    assert s["seed"] == 11
    for sc in s["scenarios"].values():
        assert sc["runs"] == 3
        assert set(sc["link_time_fraction"]) == {"los", "nlos_soft", "nlos_hard", "out"}
        assert sum(sc["link_time_fraction"].values()) == pytest.approx(1.0)
        for cfg, m in sc["configs"].items():
            assert set(m) >= {"mae_m", "mae_ci95_m", "rmse_m", "p50_m", "p95_m", "max_m", "heading_mae_rad"}
            lo, hi = m["mae_ci95_m"]
            assert lo <= hi and m["rmse_m"] >= m["mae_m"] and m["max_m"] >= m["p95_m"] >= m["p50_m"]
            assert (m["heading_mae_rad"] is None) == (cfg == "uwb")


def test_workers_do_not_change_results():
    one = run_campaign(["scenario-b"], runs=2, configs=["uwb", "uwb+imu"], seed=3, workers=1)
    two = run_campaign(["scenario-b"], runs=2, configs=["uwb", "uwb+imu"], seed=3, workers=2)
    for c in ("uwb", "uwb+imu"):
        for r1, r2 in zip(one.scenarios["scenario-b"].runs, two.scenarios["scenario-b"].runs, strict=True):
            np.testing.assert_array_equal(r1.configs[c].errors_m, r2.configs[c].errors_m)


def test_same_seed_same_summary(tmp_path):
    args = ["campaign", "scenario-b", "--runs", "2", "--configs", "uwb", "--seed", "4", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "x")]) == 0
    assert main([*args, "--out", str(tmp_path / "y")]) == 0
    sx = json.loads((tmp_path / "x" / "summary.json").read_text())
    sy = json.loads((tmp_path / "y" / "summary.json").read_text())
    assert sx == sy
    assert (tmp_path / "x" / "runs.csv").read_text() == (tmp_path / "y" / "runs.csv").read_text()
    for f in ("scenario-b-mae.png", "scenario-b-ecdf.svg", "scenario-b-trajectories.png", "report.md"):
        assert (tmp_path / "x" / f).stat().st_size > 0


def test_range_bias_correction_inverts_a_constant_offset():
    n = 141
    grid = np.arange(n) * 0.1
    ones = np.ones((3, n))
    prof = ChannelProfile(
        name="const", grid_m=grid, offset_m=0.2 * ones, range_sigma_m=0.05 * ones,
        rss_mean_dbm=-80 * ones, rss_sigma_db=ones, min_power_dbm=None, max_range_m=14.0,
        interpolation="linear", source="test", notes=(),
    )  # fmt: skip
    r = RangeStream(
        t_s=np.zeros(3), anchor_id=np.arange(3), range_m=np.array([4.2, 7.7, 10.2]), rss_dbm=np.zeros(3),
        seq=np.zeros(3, dtype=np.int64), link_class=np.zeros(3, dtype=np.int64),
    )  # fmt: skip
    np.testing.assert_allclose(correct_range_bias(r, prof).range_m, [4.0, 7.5, 10.0], atol=1e-9)


def test_unknown_config_and_duplicate_scenario():
    with pytest.raises(ForktrackError, match="unknown configuration"):
        run_campaign(["scenario-b"], runs=1, configs=["uwb+radar"], seed=0)
    with pytest.raises(ForktrackError, match="given twice"):
        run_campaign(["scenario-b", "scenario-b"], runs=1, configs=["uwb"], seed=0)


def test_interrupted_campaign_leaves_no_summary(tmp_path, monkeypatch):
    calls = {"n": 0}
    real = campaign_mod.run_one

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(campaign_mod, "run_one", flaky)
    code = main(["campaign", "scenario-b", "--runs", "3", "--configs", "uwb", "--workers", "1",
                 "--out", str(tmp_path / "c")])  # fmt: skip
    assert code == 130
    assert not (tmp_path / "c" / "summary.json").exists()


def test_outputs_written_last_summary(tmp_path, small):
    written = write_campaign_outputs(small, tmp_path, figures=False)
    assert written[-1].name == "summary.json"
    lines = (tmp_path / "runs.csv").read_text().splitlines()
    assert lines[0].startswith("scenario,run,config,mae_m")
    assert len(lines) == 1 + 2 * 3 * 3
