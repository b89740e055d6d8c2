"""`forktrack score` and `forktrack compare`: results as data, read back side by side; `locate`
with truth writes the metrics of the one rule and a deterministic trajectory figure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack.cli import main
from forktrack.commands.compare import compare, read_result
from forktrack.errors import DataError


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("cmp")
    run = root / "run"
    assert main(["simulate", "scenario-b", "--seed", "3", "--out", str(run)]) == 0
    # plain UWB (CSV logs default to the robust uwb+nlos): the scoring, not the strategy, is tested
    logs = ["--ranges", str(run / "ranges.csv"), "--anchors", str(run / "anchors.csv"), "--tag-z", "1.5",
            "--config", "uwb"]  # fmt: skip
    assert main(["locate", *logs, "--truth", str(run / "truth.csv"), "--out", str(root / "csv")]) == 0
    assert main(["locate", *logs, "--truth", str(run / "truth.csv"), "--out", str(root / "csv2")]) == 0
    assert main(["locate", str(run), "--config", "uwb+imu", "--out", str(root / "sim")]) == 0
    assert (
        main(
            [
                "campaign",
                "scenario-b",
                "--runs",
                "2",
                "--configs",
                "uwb,uwb+imu",
                "--workers",
                "1",
                "--out",
                str(root / "camp"),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "score",
                str(root / "csv" / "estimate.csv"),
                "--truth",
                str(run / "truth.csv"),
                "--ranges",
                str(run / "ranges.csv"),
                "--out",
                str(root / "score.json"),
                "--label",
                "again",
            ]
        )
        == 0
    )
    return root


def test_locate_on_csv_logs_scores_at_truth_stamps(results):
    info = json.loads((results / "csv" / "locate.json").read_text())
    m = info["metrics"]
    assert info["kind"] == "forktrack-locate" and m["rule"] == "truth-stamps"
    truth = np.loadtxt(results / "run" / "truth.csv", delimiter=",", skiprows=1, usecols=0)
    ranges = np.loadtxt(results / "run" / "ranges.csv", delimiter=",", skiprows=1, usecols=0)
    in_span = (truth >= ranges.min()) & (truth <= ranges.max())
    assert m["coverage"]["truth_in_span"] == int(in_span.sum())
    assert m["position"]["n"] == m["coverage"]["covered"] > 0.95 * in_span.sum()
    assert m["position"]["mae_m"] < 0.15 and m["heading"] is None  # UWB only: no heading
    assert info["figures"] == ["trajectory.png", "trajectory.svg"]
    for name in info["figures"]:  # deterministic bytes: the second run wrote the same files
        assert (results / "csv" / name).read_bytes() == (results / "csv2" / name).read_bytes()


def test_score_of_the_estimate_file_equals_locates_own_metrics(results):
    # estimate.csv rounds to 1e-6 m: the two scorings agree to that
    a = json.loads((results / "csv" / "locate.json").read_text())["metrics"]
    b = json.loads((results / "score.json").read_text())["metrics"]
    assert b["position"]["n"] == a["position"]["n"]
    assert b["position"]["rmse_m"] == pytest.approx(a["position"]["rmse_m"], abs=2e-6)


def test_compare_rows_match_the_files(results, capsys):
    rows = read_result(str(results / "camp"))  # a directory: its summary.json
    summary = json.loads((results / "camp" / "summary.json").read_text())
    assert [(r.config, r.rmse_m) for r in rows] == [
        (c, m["rmse_m"]) for c, m in summary["scenarios"]["scenario-b"]["configs"].items()
    ]
    assert rows[0].rule == "uwb-updates" and rows[1].heading_mae_rad is not None
    text = compare([str(results / "camp"), str(results / "sim" / "locate.json"), str(results / "score.json")])
    lines = text.splitlines()
    assert lines[0].split()[:3] == ["result", "config", "rule"] and len(lines) >= 5
    assert "again" in lines[4] and "truth-stamps" in lines[4]
    assert "scored under different rules" in text
    assert main(["compare", str(results / "sim"), "--markdown"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("| result | config | rule |") and out[1].startswith("|---|")
    assert out[2].split(" | ")[1:3] == ["uwb+imu", "uwb-updates"] and len(out) == 3


def test_compare_refuses_what_is_not_a_result(results, tmp_path, capsys):
    (tmp_path / "x.json").write_text('{"kind": "something"}')
    (tmp_path / "broken.json").write_text("{")
    (tmp_path / "empty").mkdir()
    for arg, msg in [
        (tmp_path / "x.json", "x.json: kind: not a forktrack result (kind 'something')"),
        (tmp_path / "broken.json", "broken.json: line 1: not JSON"),
        (tmp_path / "empty", "empty: no result file in the directory"),
        (tmp_path / "none.json", "none.json: no such file"),
        (results / "run" / "meta.json", "meta.json: kind: not a forktrack result"),
    ]:
        assert main(["compare", str(arg)]) == 2
        assert msg in capsys.readouterr().err
    info = json.loads((results / "csv" / "locate.json").read_text())
    info["metrics"] = None
    (tmp_path / "locate.json").write_text(json.dumps(info))
    with pytest.raises(DataError, match="no metrics: the run was located without a truth"):
        read_result(str(tmp_path / "locate.json"))
