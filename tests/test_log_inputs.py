"""Real-log inputs: odometry CSV, stale (stuck) ranges, clock jumps, the readers on the real
Hanyang recordings, and bad files through the CLI (one line naming file, line and field; exit 2;
nothing written)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import shared_data
from forktrack.cli import main
from forktrack.errors import DataError
from forktrack.io.log_readers import read_anchors_csv, read_odom_csv, read_ranges_csv, read_truth_csv

HERE = Path(__file__).resolve().parent
EXCERPT = HERE / "data" / "hanyang-los-traja-case-1-excerpt"


HANYANG = shared_data("hanyang-outdoor-dynamic")
RECORDINGS = ["los_traja_case_1", "los_traja_case_2", "nlos_traja_case_1", "nlos_traja_case_2"]


def put(tmp_path: Path, name: str, text: str) -> Path:
    (tmp_path / name).write_text(text)
    return tmp_path / name


def test_odom_csv_with_empty_cells(tmp_path):
    p = put(tmp_path, "odom.csv", "t_s,speed_mps,yaw_rate_radps\n0.0,1.0,0.1\n0.1,,0.2\n0.2,1.2,\n0.3,,\n")
    odom, report = read_odom_csv(p)
    np.testing.assert_array_equal(odom.t_s, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(np.isnan(odom.speed_mps), [False, True, False])
    np.testing.assert_array_equal(np.isnan(odom.yaw_rate_radps), [False, False, True])
    assert report.skipped == {"odom: no value": 1}
    speed_only, _ = read_odom_csv(put(tmp_path, "s.csv", "t_s,speed_mps\n0,1\n"))
    assert np.isnan(speed_only.yaw_rate_radps).all()
    with pytest.raises(DataError, match="needs a speed_mps or a yaw_rate_radps column"):
        read_odom_csv(put(tmp_path, "n.csv", "t_s,v\n0,1\n"))


def test_odom_broken_row_names_line_and_column(tmp_path):
    p = put(tmp_path, "odom.csv", "t_s,speed_mps,yaw_rate_radps\n0.0,1.0,0.1\n0.1,fast,0.2\n")
    with pytest.raises(DataError) as e:
        read_odom_csv(p)
    assert e.value.field == "line 3, column speed_mps" and "not a number: 'fast'" in str(e.value)


def test_stamps_going_back_by_hours_are_refused(tmp_path):
    rows = "\n".join(
        f"{t},1,{2 + 0.01 * k}" for k, t in enumerate([100.0, 100.1, 100.2, 100.3 - 7200, 100.4])
    )
    p = put(tmp_path, "ranges.csv", "t_s,anchor_id,range_m\n" + rows + "\n")
    with pytest.raises(
        DataError, match=r"t_s goes back by 7199\.9 s \(to -7099\.700 s after 100\.200 s\)"
    ) as e:
        read_ranges_csv(p)
    assert e.value.field == "line 5, column t_s"
    small = put(
        tmp_path, "r2.csv", "t_s,anchor_id,range_m\n1.0,1,2\n0.5,1,3\n"
    )  # jitter: sorted, not refused
    assert read_ranges_csv(small)[1].out_of_order == {"ranges": 1}


def test_stale_repeats_are_dropped_per_anchor(tmp_path):
    text = "t_s,anchor_id,range_m\n0,A,2.5\n0,B,2.5\n0.1,A,2.5\n0.1,B,2.6\n0.2,A,2.7\n0.3,A,2.5\n"
    r, report = read_ranges_csv(put(tmp_path, "r.csv", text), drop_stale=True)
    # A: 2.5, 2.5 (stale), 2.7, 2.5 (not a repeat of the previous one); B: 2.5, 2.6
    assert list(zip(r.t_s.tolist(), r.anchor_id.tolist(), strict=True)) == [
        (0.0, "A"), (0.0, "B"), (0.1, "B"), (0.2, "A"), (0.3, "A")
    ]  # fmt: skip
    assert report.skipped == {"ranges: stale: repeats the anchor's previous range exactly": 1}
    assert len(read_ranges_csv(tmp_path / "r.csv")[0]) == 6  # off by default in the plain reader


@pytest.mark.skipif(HANYANG is None, reason="shared data not present")
@pytest.mark.parametrize("name", RECORDINGS)
def test_readers_on_the_real_hanyang_recordings(name):
    d = HANYANG / name
    a = read_anchors_csv(d / "anchors.csv")
    assert a.anchor_id.tolist() == ["3", "5", "9", "12"]
    r, report = read_ranges_csv(d / "ranges.csv", set(a.anchor_id.tolist()), drop_stale=True)
    n_rows = sum(1 for _ in open(d / "ranges.csv")) - 1
    assert report.rows_read["ranges"] == n_rows and len(r) == report.rows_kept["ranges"]
    assert 0.8 * n_rows < len(r) <= n_rows  # stale repeats are a few per cent of a DWM1001 log
    assert np.all(np.diff(r.t_s) >= 0) and np.all(r.range_m > 0)
    # asynchronous: almost every row its own stamp (README: < 0.2 % share one)
    assert np.unique(r.seq).size > 0.99 * len(r)
    truth = read_truth_csv(d / "truth.csv")
    assert truth.t_s[0] == 0.0 and np.all(np.diff(truth.t_s) > 0)
    assert np.isnan(truth.yaw_rad).all()  # its heading column is heading_rad, not yaw_rad: ignored
    for est in ("authors_ls.csv", "authors_eskf.csv"):
        tr = read_truth_csv(d / est)
        assert len(tr) > 1000 and np.isnan(tr.yaw_rad).all()


def _locate_args(tmp_path):
    return ["locate", "--ranges", str(EXCERPT / "ranges.csv"), "--tag-z", "1.1", "--out", str(tmp_path / "o")]


@pytest.mark.parametrize(
    ("file", "text", "expect"),
    [
        ("anchors.csv", "anchor_id,x_m,y_m,z_m\n3,0,0,2\n5,1,0,2\n9,0,1,0.5\n12,1,1,0.5\n3,0,0.5,2\n",
         "anchors.csv: line 6, column anchor_id: anchor id 3 appears with two positions (first on line 2)"),
        ("cal.csv", "anchor_id,offset_m,scale\n3,0.1,1\n5,0.1,x\n",
         "cal.csv: line 3, column scale: not a number: 'x'"),
        ("odom.csv", "t_s,speed_mps,yaw_rate_radps\n0,1,0\n0.1,1,0,7\n",
         "odom.csv: line 3: 4 cells, the header has 3"),
    ],
)  # fmt: skip
def test_bad_inputs_one_line_exit_2_nothing_written(tmp_path, capsys, file, text, expect):
    args = _locate_args(tmp_path)
    anchors = EXCERPT / "anchors.csv"
    p = put(tmp_path, file, text)
    if file == "anchors.csv":
        anchors = p
    elif file == "cal.csv":
        args += ["--calibration", str(p)]
    else:
        args += ["--odom", str(p)]
    assert main([*args, "--anchors", str(anchors)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.strip().endswith(expect), err
    assert not (tmp_path / "o").exists()


def test_clock_jump_through_the_cli(tmp_path, capsys):
    lines = (EXCERPT / "ranges.csv").read_text().splitlines()
    k = 300
    cells = lines[k].split(",")
    cells[0] = f"{float(cells[0]) - 3 * 3600:.4f}"
    lines[k] = ",".join(cells)
    p = put(tmp_path, "ranges.csv", "\n".join(lines) + "\n")
    args = ["locate", "--ranges", str(p), "--anchors", str(EXCERPT / "anchors.csv"), "--tag-z", "1.1"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"ranges.csv: line {k + 1}, column t_s: t_s goes back by 1079" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
