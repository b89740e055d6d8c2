"""Range calibration: Huber IRLS fit against known offset/scale, file formats, bad files, the
`calibrate` command on a real Hanyang recording and `locate --calibration`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from forktrack.calibration import (
    AnchorCalibration,
    RangeCalibration,
    huber_line,
    read_calibration,
    write_calibration,
)
from forktrack.cli import main
from forktrack.errors import DataError
from forktrack.streams import Anchors, RangeStream

HERE = Path(__file__).resolve().parent
EXCERPT = HERE / "data" / "hanyang-los-traja-case-1-excerpt"


def test_huber_recovers_offset_and_scale_despite_nlos_outliers():
    rng = np.random.default_rng(3)
    d = rng.uniform(2, 40, 3000)
    r = 1.004 * d + 0.12 + rng.normal(0, 0.05, d.size)
    bad = rng.random(d.size) < 0.15
    r[bad] += rng.exponential(2.0, bad.sum())  # NLOS excess: positive, heavy-tailed
    off, scale, resid = huber_line(d, r)
    np.testing.assert_allclose(resid, r - (scale * d + off))
    assert off == pytest.approx(0.12, abs=0.02) and scale == pytest.approx(1.004, abs=0.001)
    ols = np.polyfit(d, r, 1)  # least squares is pulled by the outliers; Huber is not
    assert abs(ols[1] - 0.12) > 3 * abs(off - 0.12)
    off1, scale1, _ = huber_line(np.full(50, 5.0), np.full(50, 5.3), fit_scale=False)
    assert (off1, scale1) == pytest.approx((0.3, 1.0))


def test_apply_inverts_the_model():
    cal = RangeCalibration({"A3": AnchorCalibration(0.2, 1.01)})
    rs = RangeStream(
        t_s=np.array([0.0, 0.0]),
        anchor_id=np.array(["A3", "7"]),
        range_m=np.array([10.3, 4.0]),
        rss_dbm=np.zeros(2),
        seq=np.zeros(2, np.int64),
        link_class=np.full(2, -1),
    )
    out, counts = cal.apply(rs)
    np.testing.assert_allclose(out.range_m, [(10.3 - 0.2) / 1.01, 4.0])
    assert counts == {"A3": 1, "uncalibrated": 1}


@pytest.mark.parametrize("name", ["cal.yaml", "cal.csv"])
def test_file_round_trip(tmp_path, name):
    entries = {"12": AnchorCalibration(-0.05, 1.005, 0.13, 2000), "0x1a2b": AnchorCalibration(0.1)}
    cal = RangeCalibration(entries)
    write_calibration(cal, tmp_path / name)
    got = read_calibration(tmp_path / name)
    assert got.anchors == cal.anchors


@pytest.mark.parametrize(
    ("name", "text", "field"),
    [
        ("c.csv", "anchor_id,offset_m,scale\n3,0.1,1.0\n5,abc,1.0\n", "line 3, column offset_m"),
        ("c.csv", "anchor_id,offset_m,scale\n3,0.1,1.0\n5,0.1\n", "line 3"),
        ("c.csv", "anchor_id,offset_m,scale\n3,0.1,0\n", "line 2, scale"),
        ("c.csv", "anchor_id,offset_m,scale\n3,0.1,1\n3,0.2,1\n", "line 3, anchor_id"),
        ("c.yaml", "format: forktrack-range-calibration\nversion: 1\nanchors:\n  '3': {offset_m: 0.1}\n"
                   "  '5': {offset_m: x}\n", "line 5, anchors.5, offset_m"),
        ("c.yaml", "format: forktrack-range-calibration\nversion: 1\nanchors:\n  '3': {offset: 0.1}\n",
         "line 4, anchors.3"),
    ],
)  # fmt: skip
def test_broken_calibration_files_name_file_line_field(tmp_path, name, text, field):
    (tmp_path / name).write_text(text)
    with pytest.raises(DataError) as e:
        read_calibration(tmp_path / name)
    assert e.value.field == field and e.value.file == str(tmp_path / name)


def test_calibration_for_unknown_anchor_is_refused_and_nothing_written(tmp_path, capsys):
    (tmp_path / "c.csv").write_text("anchor_id,offset_m,scale\n3,0.1,1.0\nA9,0.1,1.0\n")
    out = tmp_path / "o"
    args = ["locate", "--ranges", str(EXCERPT / "ranges.csv"), "--anchors", str(EXCERPT / "anchors.csv")]
    code = main([*args, "--tag-z", "1.1", "--calibration", str(tmp_path / "c.csv"), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "c.csv: anchor_id: calibration for unknown anchor(s) A9" in err
    assert not out.exists()


def test_calibrate_on_the_real_excerpt(tmp_path, capsys):
    out = tmp_path / "cal.yaml"
    args = ["calibrate", "--ranges", str(EXCERPT / "ranges.csv"), "--anchors", str(EXCERPT / "anchors.csv")]
    assert main([*args, "--truth", str(EXCERPT / "truth.csv"), "--tag-z", "1.1", "--out", str(out)]) == 0
    cal = read_calibration(out)
    assert sorted(cal.anchors) == ["12", "3", "5", "9"]
    for c in cal.anchors.values():
        # DW1000 outdoors (hanyang-outdoor-static README): error ≈ 0.0047·d + 0.07 m; σ ~ decimetres
        assert abs(c.offset_m) < 0.5 and 0.99 < c.scale < 1.02 and 0.01 < c.sigma_m < 0.5 and c.rows >= 30
    assert cal.fit["rows_in_overlap"] > 0 and "anchor 3: offset" in capsys.readouterr().out
    code = main([*args, "--truth", str(EXCERPT / "truth.csv"), "--tag-z", "1.1", "--min-rows", "100000",
                 "--out", str(tmp_path / "no.yaml")])  # fmt: skip
    assert code == 2 and "too few ranges inside the truth's span for anchor(s) 3 (" in capsys.readouterr().err
    assert not (tmp_path / "no.yaml").exists()
    assert main([*args, "--truth", str(EXCERPT / "truth.csv"), "--out", str(tmp_path / "z.yaml")]) == 2


def _two_anchor_ids() -> Anchors:
    return Anchors(np.array(["3", "5"]), np.zeros(2), np.zeros(2), np.zeros(2))


def test_check_anchors_passes_known_ids():
    RangeCalibration({"3": AnchorCalibration(0.0)}, source="x").check_anchors(_two_anchor_ids())
