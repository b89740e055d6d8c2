"""forktrack replay without a browser: sampling, quantisation, the page's data, inputs, bad input.

The browser checks (rendering, pixels, no request) are in tests/test_replay_browser.py."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from forktrack.cli import main
from forktrack.report.replay import CSP, replay_html
from forktrack.report.replay_data import (
    ReplaySource,
    Track,
    cycles_from_ranges,
    horizontal_ranges,
    replay_payload,
)
from forktrack.streams import Anchors, RangeStream

MAX_BYTES = 1_500_000


def page_payload(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', text, re.S)
    assert m is not None
    return json.loads(m.group(1))  # "<\/" is JSON's escaped "/"


def read_csv(path: Path) -> dict[str, list[str]]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return {k: [r[k] for r in rows] for k in rows[0]}


@pytest.fixture(scope="module")
def run_a(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("replay") / "run-a"
    assert main(["simulate", "scenario-a", "--seed", "1", "--out", str(d)]) == 0
    return d


@pytest.fixture(scope="module")
def replay_a(run_a, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay-html") / "a.html"
    assert main(["replay", str(run_a), "--out", str(out)]) == 0
    return out


def three_anchors() -> Anchors:
    return Anchors(np.array([1, 2, 3]), np.array([0.0, 4.0, 0.0]), np.array([0.0, 0.0, 3.0]),
                   np.array([3.0, 3.0, 1.5]))  # fmt: skip


def ranges(t, ids, r, seq, cls) -> RangeStream:
    n = len(t)
    return RangeStream(np.array(t, float), np.array(ids), np.array(r, float), np.full(n, -80.0),
                       np.array(seq), np.array(cls))  # fmt: skip


def test_cycles_group_by_seq_fill_gaps_and_mark_missing_anchors_out():
    rs = ranges([1.0, 1.0, 1.2], [1, 2, 3], [5.0, 6.0, 7.0], [10, 10, 12], [0, 2, 1])
    c = cycles_from_ranges(rs, three_anchors())
    np.testing.assert_allclose(c.t_s, [1.0, 1.1, 1.2])  # seq 11 had no range: stamp in between
    np.testing.assert_array_equal(c.link_class, [[0, 2, 3], [3, 3, 3], [3, 3, 1]])
    assert np.isnan(c.range_m[0, 2]) and np.isnan(c.range_m[1]).all() and c.range_m[2, 2] == 7.0


def test_cycles_without_link_classes_are_unknown():
    rs = ranges([1.0, 1.0], [1, 3], [5.0, 7.0], [0, 0], [-1, -1])
    c = cycles_from_ranges(rs, three_anchors())
    np.testing.assert_array_equal(c.link_class, [[-1, -1, -1]])
    np.testing.assert_array_equal(c.range_m[0, [0, 2]], [5.0, 7.0])


def test_floor_range_is_the_3d_range_minus_the_height_difference():
    rs = ranges([0.0, 0.0], [1, 3], [5.0, 1.0], [0, 0], [0, 0])
    a = three_anchors()
    rh = horizontal_ranges(cycles_from_ranges(rs, a), a, tag_z_m=0.0)
    assert rh[0, 0] == pytest.approx(4.0)  # 3-4-5 triangle: anchor 1 at z = 3 m
    assert rh[0, 2] == 0.0  # a range shorter than the height difference (1.5 m) is clamped to 0
    assert np.isnan(rh[0, 1])  # anchor 2 gave no range


def test_estimates_are_held_truth_interpolated_and_errors_in_mm():
    truth = Track("truth", np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([0.0, 0.0]))
    est = Track("uwb", np.array([0.1, 0.5]), np.array([0.2, 0.6]), np.array([0.0, 0.0]),
                np.array([4e-4, 4e-4]), np.array([1e-4, 1e-4]), np.array([1e-4, 1e-4]))  # fmt: skip
    src = ReplaySource("t", "s", None, None, 1.5, [est], truth=truth)
    p = replay_payload(src, frame_hz=10.0)
    assert p["frames"] == 11 and p["t0"] == 0.0
    c = p["configs"][0]
    # frame k at 0.1 k s: nothing before the first fix, then the last output at or before t_k
    assert c["x"] == [None, 20, 20, 20, 20, 60, 60, 60, 60, 60, 60]
    assert p["truth"]["x"] == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
    assert c["err"] == [None, 100, 0, 100, 200, 100, 0, 100, 200, 300, 400]
    assert c["sx"][1] == 20 and c["sy"][1] == 10 and c["rho"][1] == 500  # σ 2 cm, 1 cm, ρ = 1e-4/2e-4


def test_page_is_self_contained_and_data_cannot_close_its_script(tmp_path):
    est = Track("uwb", np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    title = "</script><script>alert(1)</script> __JS__"
    src = ReplaySource(title, "sub", None, three_anchors(), 1.5, [est])
    page = replay_html(replay_payload(src))
    assert f'content="{CSP}"' in page
    assert page.count("</script>") == 2  # the data block and the code block, nothing else
    assert not re.search(r"(?:src|href)=\"(?!data:)", page)  # no external resource
    assert "http://" not in page and "https://" not in page
    (tmp_path / "p.html").write_text(page)
    assert page_payload(tmp_path / "p.html")["title"] == title


def test_run_replay_is_small_and_carries_the_run(run_a, replay_a):
    assert replay_a.stat().st_size <= MAX_BYTES
    p = page_payload(replay_a)
    meta = json.loads((run_a / "meta.json").read_text())
    assert p["frames"] == math.floor(meta["duration_s"] * 25 + 1e-9) + 1
    assert [c["name"] for c in p["configs"]] == ["uwb", "uwb+imu", "uwb+imu+flow"]
    assert len(p["walls"]) == 7 and len(p["boxes"]) == 2
    truth = read_csv(run_a / "truth.csv")
    t = np.array(truth["t_s"], float)
    frames = p["t0"] + np.arange(p["frames"]) / p["hz"]
    want_x = np.interp(frames, t, np.array(truth["x_m"], float))
    np.testing.assert_allclose(np.array(p["truth"]["x"]) / 100, want_x, atol=0.005)
    # the link class of every range row is the page's class for that anchor and cycle
    rows = read_csv(run_a / "ranges.csv")
    names = p["link_names"]
    ids = [a["id"] for a in p["anchors"]]
    for seq, aid, cls in zip(
        rows["seq"][:400], rows["anchor_id"][:400], rows["link_class"][:400], strict=True
    ):
        assert p["cycles"]["cls"][ids.index(aid)][int(seq)] == str(names.index(cls))
    # anchors without a range in a cycle are out of range
    per_cycle = {}
    for seq, aid in zip(rows["seq"], rows["anchor_id"], strict=True):
        per_cycle.setdefault(int(seq), set()).add(aid)
    k = next(s for s, got in per_cycle.items() if len(got) < len(ids))
    missing = next(a for a in ids if a not in per_cycle[k])
    assert p["cycles"]["cls"][ids.index(missing)][k] == "3"


def test_replay_of_a_locate_output_inside_the_run(run_a, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(run_a, run)
    assert main(["locate", str(run), "--config", "uwb+imu", "--out", str(run)]) == 0
    out = tmp_path / "r.html"
    assert main(["replay", str(run), "--out", str(out)]) == 0
    p = page_payload(out)
    assert [c["name"] for c in p["configs"]] == ["uwb+imu"]
    mae = json.loads((run / "locate.json").read_text())["metrics"]["position"]["mae_m"]
    assert p["configs"][0]["mae_m"] < mae * 1.5  # scored at the UWB updates only, locate at all


def test_replay_of_a_real_log_without_truth_or_link_classes(run_a, tmp_path):
    rows = read_csv(run_a / "ranges.csv")
    log = tmp_path / "ranges.csv"
    log.write_text(
        "t_s,anchor_id,range_m\n"
        + "".join(
            f"{t},{a},{r}\n" for t, a, r in zip(rows["t_s"], rows["anchor_id"], rows["range_m"], strict=True)
        )
    )
    loc = tmp_path / "loc"
    args = ["--ranges", str(log), "--anchors", str(run_a / "anchors.csv")]
    assert main(["locate", *args, "--tag-z", "1.5", "--config", "uwb", "--out", str(loc)]) == 0
    out = tmp_path / "real.html"
    assert main(["replay", str(loc), *args, "--out", str(out)]) == 0
    p = page_payload(out)
    assert p["truth"] is None and p["walls"] == [] and len(p["anchors"]) == 4
    assert set("".join(p["cycles"]["cls"])) == {"-"}
    c = p["configs"][0]
    assert "err" not in c and c["mae_m"] is None and any(v is not None for v in c["sx"])
    est = read_csv(loc / "estimate.csv")
    k = p["frames"] // 2
    t_k = p["t0"] + k / p["hz"]
    i = np.searchsorted(np.array(est["t_s"], float), t_k + 1e-9, side="right") - 1
    assert c["x"][k] == round(float(est["x_m"][i]) * 100)


@pytest.mark.parametrize(
    "args, message",
    [
        (["{missing}"], "no such directory"),
        (["{empty}"], "not a run directory"),
        (["{run}", "--configs", "uwb+warp"], "--configs"),
        (["{run}", "--configs", "uwb+cls"], "needs per-range NLOS evidence"),
        (["{run}", "--run", "1"], "--run"),
        (["{run}", "--anchors", "{run}/anchors.csv"], "--anchors"),
        (["{run}", "--frame-hz", "0"], "--frame-hz"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(run_a, tmp_path, capsys, args, message):
    (tmp_path / "empty").mkdir()
    out = tmp_path / "out.html"
    subs = {"missing": str(tmp_path / "nope"), "empty": str(tmp_path / "empty"), "run": str(run_a)}
    argv = ["replay", *(a.format(**subs) for a in args), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() and list(tmp_path.glob(".out.html*")) == []


@pytest.mark.parametrize(
    "file, text, message",
    [
        ("summary.json", "{not json", "cannot read a campaign summary"),
        ("summary.json", '{"scenarios": {}}', "not a forktrack campaign summary"),
        ("locate.json", '{"updates": 3}', "not a forktrack locate result"),
        ("estimate.csv", "t_s,x_m,y_m\n0,1,2\n", "column cov_xx_m2: missing required column"),
        ("estimate.csv", "t_s,x_m,y_m,cov_xx_m2,cov_xy_m2,cov_yy_m2\n0,1,2,0.1,0,abc\n", "line 2: not a row"),
    ],
)
def test_broken_campaign_or_locate_files_are_named(tmp_path, capsys, file, text, message):
    d = tmp_path / "in"
    d.mkdir()
    if file != "summary.json":  # a locate output: both files, one of them broken
        (d / "locate.json").write_text('{"config": "uwb"}')
        (d / "estimate.csv").write_text("t_s,x_m,y_m,cov_xx_m2,cov_xy_m2,cov_yy_m2\n0,1,2,0.1,0,0.1\n")
    (d / file).write_text(text)
    out = tmp_path / "o.html"
    assert main(["replay", str(d), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert file in err and message in err and len(err.splitlines()) == 1 and not out.exists()


def test_out_that_is_a_directory_is_refused(run_a, tmp_path, capsys):
    assert main(["replay", str(run_a), "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


@pytest.fixture(scope="module")
def campaign_b(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("campaign") / "b"
    argv = ["campaign", "scenario-b", "--runs", "2", "--configs", "uwb,uwb+imu+flow", "--workers", "1"]
    assert main([*argv, "--seed", "7", "--out", str(d)]) == 0
    return d


def test_campaign_replay_is_the_run_the_campaign_scored(campaign_b, tmp_path, capsys):
    out = tmp_path / "c.html"
    assert main(["replay", str(campaign_b), "--run", "1", "--out", str(out)]) == 0
    p = page_payload(out)
    rows = read_csv(campaign_b / "runs.csv")
    for c in p["configs"]:
        k = next(i for i, (r, n) in enumerate(zip(rows["run"], rows["config"], strict=True))
                 if r == "1" and n == c["name"])  # fmt: skip
        assert c["mae_m"] == pytest.approx(float(rows["mae_m"][k]), abs=1e-6)
    assert main(["replay", str(campaign_b), "--run", "2", "--out", str(tmp_path / "x.html")]) == 2
    assert "run 2 out of range" in capsys.readouterr().err
    assert not (tmp_path / "x.html").exists()


def test_campaign_of_scenario_files_needs_the_file_and_a_choice(tmp_path, capsys):
    from tests.conftest import BASE_SCENARIO

    files = []
    for name in ("box-room", "box-room-2"):
        data = json.loads(json.dumps(BASE_SCENARIO)) | {"name": name}
        files.append(tmp_path / f"{name}.yaml")
        files[-1].write_text(json.dumps(data))
    camp = tmp_path / "camp"
    argv = [
        "campaign",
        *map(str, files),
        "--runs",
        "1",
        "--configs",
        "uwb",
        "--workers",
        "1",
        "--out",
        str(camp),
    ]
    assert main(argv) == 0
    capsys.readouterr()
    out = tmp_path / "r.html"
    for extra, message in (([], "choose one"), (["--scenario", "box-room"], "give its file as --scenario")):
        assert main(["replay", str(camp), *extra, "--out", str(out)]) == 2
        assert message in capsys.readouterr().err and not out.exists()
    assert main(["replay", str(camp), "--scenario", str(files[1]), "--out", str(out)]) == 0
    p = page_payload(out)
    rows = read_csv(camp / "runs.csv")
    k = rows["scenario"].index("box-room-2")
    assert p["configs"][0]["mae_m"] == pytest.approx(float(rows["mae_m"][k]), abs=1e-6)
    assert len(p["walls"]) == 5 and len(p["boxes"]) == 1
