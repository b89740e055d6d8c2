"""Readers of the real UWB data sets (../shared/data) and of table CSVs; bad files give one-line errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from forktrack.channel.datasets import (
    HANYANG,
    KOLAKOWSKI,
    read_all,
    read_hanyang,
    read_kolakowski,
    read_measurements,
    read_table,
    write_table,
)
from forktrack.errors import DataError
from forktrack.streams import LinkClass

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
KOLA = DATA / KOLAKOWSKI
HANY = DATA / HANYANG
need_kola = pytest.mark.skipif(not (KOLA / "ranging_records.csv").is_file(), reason="shared data not present")
need_hany = pytest.mark.skipif(not (HANY / "Static_measurements").is_dir(), reason="shared data not present")


@need_kola
def test_kolakowski_first_row_and_counts():
    t = read_kolakowski(KOLA)
    assert len(t) == 5428
    assert t.class_counts() == {"los": 1371, "nlos_soft": 2040, "nlos_hard": 2017}
    # row 2 of ranging_records.csv, checked by hand
    assert t.true_dist_m[0] == 2.4924 and t.range_m[0] == 2.693148
    assert t.rss_dbm[0] == -78.7609 and t.fp_dbm[0] == -81.5417
    assert t.link_class[0] == LinkClass.LOS and t.group[0] == f"{KOLAKOWSKI}:1"
    assert len(np.unique(t.group)) == 36
    raw = read_kolakowski(KOLA, range_column="dist_raw_m")
    assert raw.range_m[0] == 2.603148  # DistRaw: dist_m = dist_raw_m − bias_m (bias −0.09 m)
    assert t.provenance[0]["rows"] == 5428 and len(t.provenance[0]["sha256"]) == 64


@need_hany
def test_hanyang_rows_distances_and_skips():
    t = read_hanyang(HANY)
    assert len(t) == 67105
    assert t.class_counts() == {"los": 34414, "nlos_soft": 32691, "nlos_hard": 0}
    p = t.provenance[0]
    assert p["files"] == 767 and p["skipped_rows"] == 4490 and p["nonfinite_rss"] == 1
    g = t.group == f"{HANYANG}:LOS/height_50.0cm/2m"
    i = int(np.flatnonzero(g)[0])  # first data row of that file, checked by hand
    assert t.range_m[i] == 2.044996 and t.rss_dbm[i] == -78.63 and t.fp_dbm[i] == -80.77
    assert t.true_dist_m[i] == pytest.approx(math.sqrt(2.0**2 + 0.5**2))
    g = t.group == f"{HANYANG}:NLOS/height_200.0cm/60m"
    i = int(np.flatnonzero(g)[0])
    assert t.link_class[i] == LinkClass.NLOS_SOFT and t.range_m[i] == 60.317989
    assert t.true_dist_m[i] == pytest.approx(math.hypot(60.0, 1.0))
    assert np.sum(np.isnan(t.rss_dbm)) == 1  # the one −inf RSSI


@need_kola
def test_dispatch_and_concat():
    t = read_all([KOLA, KOLA / "ranging_records.csv"])
    assert len(t) == 2 * 5428 and len(t.provenance) == 2


def test_table_roundtrip(tmp_path):
    t = read_table(
        _write(tmp_path / "a.csv", ["src,g1,los,2.0,2.1,-80.5,-83.0", "src,g2,nlos_hard,3.0,4.0,-90,"])
    )
    assert t.link_class.tolist() == [0, 2] and np.isnan(t.fp_dbm[1])
    write_table(t, tmp_path / "b.csv")
    u = read_measurements(tmp_path / "b.csv")
    for k in ("true_dist_m", "range_m", "rss_dbm"):
        np.testing.assert_array_equal(getattr(u, k), getattr(t, k))
    assert u.group.tolist() == ["g1", "g2"]


HEADER = "source,group,class,true_dist_m,range_m,rss_dbm,fp_dbm"


def _write(path: Path, lines: list[str], header: str = HEADER) -> Path:
    path.write_text("\n".join([header, *lines]) + "\n")
    return path


@pytest.mark.parametrize(
    ("header", "line", "needle"),
    [
        ("source,group,class,range_m,rss_dbm", "s,g,los,2.0,-80", "missing column(s) true_dist_m"),
        (HEADER, "s,g,los,2.0,abc,-80,-82", "range_m: row 2: not a number: 'abc'"),
        (HEADER, "s,g,,2.0,2.1,-80,-82", "class: row 2: empty class"),
        (HEADER, "s,g,foo,2.0,2.1,-80,-82", "unknown class 'foo'"),
        (HEADER, "s,g,los,2.0,2.1", "row 2: 5 fields, header has 7"),
        (HEADER, "s,g,los,-1.0,2.1,-80,-82", "true distance must be > 0"),
    ],
)
def test_bad_table_files(tmp_path, header, line, needle):
    f = _write(tmp_path / "bad.csv", [line], header)
    with pytest.raises(DataError) as e:
        read_measurements(f)
    msg = str(e.value)
    assert needle in msg and str(f) in msg and "\n" not in msg


def test_bad_kolakowski_and_hanyang(tmp_path):
    k = tmp_path / "ranging_records.csv"
    k.write_text("file_id,label,true_dist_2d_m,dist_m,dist_raw_m,rsl_dbm,fsl_dbm\n1,LOS,2.0,2.1,2.0,-80,x\n")
    with pytest.raises(DataError, match=r"ranging_records.csv: fsl_dbm: row 2: not a number"):
        read_measurements(tmp_path)
    k.write_text(
        "file_id,label,true_dist_2d_m,dist_m,dist_raw_m,rsl_dbm,fsl_dbm\n1,MAYBE,2.0,2.1,2.0,-80,-81\n"
    )
    with pytest.raises(DataError, match=r"label: row 2: unknown label 'MAYBE'"):
        read_kolakowski(k)
    h = tmp_path / "h" / "LOS" / "height_100.0cm"
    h.mkdir(parents=True)
    (h / "4m.csv").write_text("Distance,RSSI(dBm)\n4.1,-80\n")
    with pytest.raises(DataError, match=r"4m.csv: header: missing column\(s\) RSSI_fp\(dBm\)"):
        read_measurements(tmp_path / "h")
    (h / "4m.csv").write_text(
        "t,Distance,RSSI(dBm),RSSI_fp(dBm)\n1,4.1,-80,-81\n2,4.2,bad,-81\nDistance Mean,4.15\n"
    )
    with pytest.raises(DataError, match=r"4m.csv: RSSI\(dBm\): row 3: not a number: 'bad'"):
        read_hanyang(tmp_path / "h")
    (h / "4m.csv").write_text("t,Distance,RSSI(dBm),RSSI_fp(dBm)\n1,4.1,-80,-81\nDistance Mean,4.1\n")
    t = read_hanyang(tmp_path / "h")
    assert len(t) == 1 and t.provenance[0]["skipped_rows"] == 1 and t.true_dist_m[0] == 4.0
    with pytest.raises(DataError, match="no such file"):
        read_measurements(tmp_path / "nope")


@need_kola
def test_kolakowski_replica_plan_and_confusion():
    from forktrack.channel.replica import apartment_plan, class_confusion

    plan = apartment_plan(KOLA)
    assert len(plan["walls"]) == 20 and plan["fit_residual_max_m"] < 1e-3  # markers ↔ CSV positions
    assert plan["m_per_pt"] == pytest.approx(1 / 52.0, rel=0.01)
    xs = [v for w in plan["walls"] for v in (w[0], w[2])]
    ys = [v for w in plan["walls"] for v in (w[1], w[3])]
    assert max(xs) - min(xs) == pytest.approx(9.3, abs=0.05) and max(ys) - min(ys) == pytest.approx(
        9.5, abs=0.05
    )
    c = class_confusion(KOLA)
    m = np.array(c["matrix"])
    assert m.sum() == 57 and m[0, 0] == 12  # 57 placements; LOS ones traced LOS but one
    first = c["links"][0]
    assert (first["file_id"], first["label"], first["tracer"]) == (1, "los", "los")
    assert first["distance_m"] == pytest.approx(2.4924, abs=1e-3) == first["path_m"]
