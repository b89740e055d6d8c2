"""`forktrack locate`: run directories and CSV logs, range-bias correction rules, bad-log errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack.cli import main


@pytest.fixture(scope="module")
def run_b(tmp_path_factory):
    d = tmp_path_factory.mktemp("run") / "b"
    assert main(["simulate", "scenario-b", "--seed", "2", "--out", str(d)]) == 0
    return d


def _estimate(out):
    lines = (out / "estimate.csv").read_text().splitlines()
    assert lines[0] == "t_s,x_m,y_m,yaw_rad,cov_xx_m2,cov_xy_m2,cov_yy_m2,sensor"
    return lines[1:], json.loads((out / "locate.json").read_text())


def test_locate_run_dir_all_sensors(run_b, tmp_path, capsys):
    assert main(["locate", str(run_b), "--config", "uwb+imu+flow", "--out", str(tmp_path / "o")]) == 0
    rows, info = _estimate(tmp_path / "o")
    assert info["range_bias_correction"] == "gtec-2020"  # the profile that simulated the run
    assert info["locator"]["tag_z_m"] == 1.5 and info["locator"]["flow_lever_arm_m"] == [0.0, 1.0]
    assert {r.rsplit(",", 1)[1] for r in rows} == {"uwb", "imu", "flow"}
    t = np.array([float(r.split(",")[0]) for r in rows])
    assert np.all(np.diff(t) >= 0)
    m = info["metrics"]["position"]
    assert m["mae_m"] < 0.15  # scenario B is LOS everywhere (paper: < 0.1 m)
    assert info["metrics"]["heading"]["mae_rad"] < 0.05
    assert info["metrics"]["rule"] == "uwb-updates"  # a simulated run: the campaign's rule
    assert "position error (uwb-updates" in capsys.readouterr().out


def test_bias_correction_rules(run_b, tmp_path):
    assert main(["locate", str(run_b), "--no-bias-correction", "--out", str(tmp_path / "raw")]) == 0
    assert _estimate(tmp_path / "raw")[1]["range_bias_correction"] is None
    logs = ["--ranges", str(run_b / "ranges.csv"), "--anchors", str(run_b / "anchors.csv"), "--tag-z", "1.5"]
    assert main(["locate", *logs, "--out", str(tmp_path / "ext")]) == 0
    assert _estimate(tmp_path / "ext")[1]["range_bias_correction"] is None  # external logs: off by default
    assert main(["locate", *logs, "--profile", "gtec-2020", "--out", str(tmp_path / "extp")]) == 0
    assert _estimate(tmp_path / "extp")[1]["range_bias_correction"] == "gtec-2020"
    corrected = _estimate(tmp_path / "extp")[0]
    raw = _estimate(tmp_path / "ext")[0]
    assert corrected != raw


def test_external_logs_need_tag_height(run_b, tmp_path, capsys):
    code = main(["locate", "--ranges", str(run_b / "ranges.csv"), "--anchors", str(run_b / "anchors.csv"),
                 "--out", str(tmp_path / "o")])  # fmt: skip
    assert code == 2
    assert "--tag-z: the logs come without a scenario" in capsys.readouterr().err


def test_config_needing_a_missing_stream(run_b, tmp_path, capsys):
    code = main(["locate", "--ranges", str(run_b / "ranges.csv"), "--anchors", str(run_b / "anchors.csv"),
                 "--tag-z", "1.5", "--config", "uwb+imu", "--out", str(tmp_path / "o")])  # fmt: skip
    assert code == 2
    assert "needs imu data" in capsys.readouterr().err


def test_bad_logs(run_b, tmp_path, capsys):
    ranges = (run_b / "ranges.csv").read_text().splitlines()
    # NaN ranges and an unknown anchor are skipped and reported; estimates are still written
    bad = [*ranges[:1], ranges[1].replace(ranges[1].split(",")[2], "nan", 1), *ranges[2:]]
    bad.append("1.0,99,5.0,-80,10,los")
    (tmp_path / "r.csv").write_text("\n".join(bad) + "\n")
    args = [
        "locate",
        "--ranges",
        str(tmp_path / "r.csv"),
        "--anchors",
        str(run_b / "anchors.csv"),
        "--tag-z",
        "1.5",
    ]
    assert main([*args, "--out", str(tmp_path / "o")]) == 0
    info = _estimate(tmp_path / "o")[1]
    assert info["skipped"]["ranges: unknown anchor id 99"] == 1
    assert sum(v for k, v in info["skipped"].items() if "range_m" in k) == 1
    # a corrupt cell is an error naming file, line and column; nothing is written
    (tmp_path / "c.csv").write_text(ranges[0] + "\n" + ranges[1] + "\n0.1,1,abc,-80,1,los\n")
    args[2] = str(tmp_path / "c.csv")
    assert main([*args, "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "c.csv: line 3, column range_m" in err and "'abc'" in err
    assert not (tmp_path / "o2").exists()
    # not a run directory
    assert main(["locate", str(tmp_path), "--out", str(tmp_path / "o3")]) == 2
    assert "no meta.json" in capsys.readouterr().err


def test_unknown_config(run_b, tmp_path, capsys):
    assert main(["locate", str(run_b), "--config", "uwb+lidar", "--out", str(tmp_path / "o")]) == 2
    assert "--config: unknown robust strategy 'lidar'" in capsys.readouterr().err
    assert main(["locate", str(run_b), "--config", "lidar", "--out", str(tmp_path / "o")]) == 2
    assert "--config: unknown sensor configuration 'lidar'" in capsys.readouterr().err
    assert main(["locate", str(run_b), "--config", "uwb+oracle", "--out", str(tmp_path / "o")]) == 2
    assert "needs per-range NLOS evidence" in capsys.readouterr().err


def test_locate_robust_config(run_b, tmp_path):
    assert main(["locate", str(run_b), "--config", "uwb+nlos", "--out", str(tmp_path / "o")]) == 0
    info = _estimate(tmp_path / "o")[1]
    assert info["metrics"]["position"]["mae_m"] < 0.15
