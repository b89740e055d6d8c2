"""Robust CSV readers (forktrack.io.log_readers) and run directories (forktrack.io.run_dir)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from forktrack.commands import simulate as simulate_cmd
from forktrack.errors import DataError
from forktrack.io import csv_table
from forktrack.io.csv_logs import stream_to_csv_text, write_anchors_csv, write_stream_csv
from forktrack.io.log_readers import (
    LogReport,
    read_anchors_csv,
    read_flow_csv,
    read_imu_csv,
    read_ranges_csv,
    read_truth_csv,
)
from forktrack.io.run_dir import RUN_FORMAT, RUN_FORMAT_VERSION, read_run_dir
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run
from forktrack.streams import RangeStream

FLOW_HEADER = (
    "t_s,integration_time_s,integrated_x_rad,integrated_y_rad,integrated_zgyro_rad,distance_m,quality"
)


def put(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def ranges_file(tmp_path: Path, *rows: str, header: str = "t_s,anchor_id,range_m") -> Path:
    return put(tmp_path, "ranges.csv", "\n".join([header, *rows]) + "\n")


# --- file-level problems: one-line DataError naming file, line, column ---------------------------


def test_missing_file_is_a_data_error(tmp_path):
    with pytest.raises(DataError, match="cannot read file") as e:
        read_ranges_csv(tmp_path / "nope.csv")
    assert "nope.csv" in str(e.value) and "\n" not in str(e.value)


def test_not_utf8_names_the_line(tmp_path):
    p = tmp_path / "ranges.csv"
    p.write_bytes(b"t_s,anchor_id,range_m\n0,1,2.0\n0.1,1,2.5 \xb5m\n")
    with pytest.raises(DataError, match="not UTF-8") as e:
        read_ranges_csv(p)
    assert e.value.field == "line 3"


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n  \n"])
def test_empty_file(tmp_path, text):
    with pytest.raises(DataError, match="empty file"):
        read_ranges_csv(put(tmp_path, "r.csv", text))


def test_missing_header_column_names_the_column(tmp_path):
    with pytest.raises(DataError, match="missing required column") as e:
        read_ranges_csv(ranges_file(tmp_path, "0,1,2", header="t_s,anchor_id,range"))
    assert e.value.field == "column range_m"
    assert "header has: t_s, anchor_id, range" in str(e.value)


def test_numbers_in_first_line_mean_no_header(tmp_path):
    with pytest.raises(DataError, match="no header row"):
        read_ranges_csv(put(tmp_path, "r.csv", "0,1,2.5\n0.1,1,2.6\n"))


def test_duplicate_header_column(tmp_path):
    with pytest.raises(DataError, match="'range_m' appears twice"):
        read_ranges_csv(ranges_file(tmp_path, "0,1,2,3", header="t_s,anchor_id,range_m,range_m"))


def test_non_numeric_cell_names_line_column_and_text(tmp_path):
    p = ranges_file(tmp_path, "# a comment", "0,1,2.0", "", "0.1,1,abc")
    with pytest.raises(DataError) as e:
        read_ranges_csv(p)
    assert e.value.field == "line 5, column range_m"
    assert "not a number: 'abc'" in str(e.value)


def test_empty_required_cell_is_an_error(tmp_path):
    with pytest.raises(DataError, match="empty cell") as e:
        read_ranges_csv(ranges_file(tmp_path, "0,1,2.0", "0.1,,2.0"))
    assert e.value.field == "line 3, column anchor_id"


def test_anchor_ids_are_strings_and_decimal_integers_canonical(tmp_path):
    rows = ("0,1.5,2.0", "0,3.0,2.0", "0,003,2.0", "0, A3 ,2.0", "0,0x1a2b,2", "0,tag0-anc4,2")
    p = ranges_file(tmp_path, *rows)
    ranges, _ = read_ranges_csv(p)
    assert sorted(ranges.anchor_id.tolist()) == sorted(["1.5", "3", "A3", "0x1a2b", "tag0-anc4"])
    assert ranges.anchor_id.dtype.kind == "U"


def test_unknown_link_class_label(tmp_path):
    p = ranges_file(tmp_path, "0,1,2.0,LOS?", header="t_s,anchor_id,range_m,link_class")
    with pytest.raises(DataError, match="unknown link class 'LOS\\?'") as e:
        read_ranges_csv(p)
    assert e.value.field == "line 2, column link_class"


def test_ragged_row(tmp_path):
    with pytest.raises(DataError, match="2 cells, the header has 3") as e:
        read_ranges_csv(ranges_file(tmp_path, "0,1,2.0", "0.1,1"))
    assert e.value.field == "line 3"


def test_unterminated_quote(tmp_path):
    with pytest.raises(DataError, match="malformed CSV") as e:
        read_ranges_csv(ranges_file(tmp_path, "0,1,2.0", '0.1,1,"2.5', "0.2,1,2.0"))
    assert e.value.field == "line 3"


def test_error_lines_are_right_across_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(csv_table, "CHUNK_ROWS", 4)
    rows = [f"{0.1 * i:.1f},1,2.0" for i in range(10)]
    rows[7] = "0.7,1,x"
    with pytest.raises(DataError) as e:
        read_ranges_csv(ranges_file(tmp_path, *rows))
    assert e.value.field == "line 9, column range_m"


def test_bom_crlf_quotes_and_spaces_are_tolerated(tmp_path):
    p = tmp_path / "ranges.csv"
    p.write_bytes('\ufefft_s, anchor_id ,range_m\r\n0, 1, "2.5"\r\n0.1,1 , 2.6 \r\n'.encode())
    ranges, report = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.range_m, [2.5, 2.6])
    assert report.skipped == {}


# --- optional columns and defaults ---------------------------------------------------------------


def test_optional_range_columns_default(tmp_path):
    ranges, _ = read_ranges_csv(ranges_file(tmp_path, "0,1,2.0", "0,2,3.0"))
    assert np.isnan(ranges.rss_dbm).all()
    np.testing.assert_array_equal(ranges.link_class, [-1, -1])
    np.testing.assert_array_equal(ranges.seq, [0, 0])


def test_empty_optional_cells(tmp_path):
    p = ranges_file(
        tmp_path,
        "0,1,2.0,,5,",
        "0,2,3.0,-80.5,5,nlos_hard",
        header="t_s,anchor_id,range_m,rss_dbm,seq,link_class",
    )
    ranges, _ = read_ranges_csv(p)
    assert np.isnan(ranges.rss_dbm[0]) and ranges.rss_dbm[1] == -80.5
    np.testing.assert_array_equal(ranges.link_class, [-1, 2])
    np.testing.assert_array_equal(ranges.seq, [5, 5])


def test_empty_seq_cell_is_an_error(tmp_path):
    with pytest.raises(DataError, match="empty cell"):
        read_ranges_csv(ranges_file(tmp_path, "0,1,2.0,", "0.1,1,2.0,1", header="t_s,anchor_id,range_m,seq"))


def test_extra_columns_are_ignored_and_listed(tmp_path):
    p = ranges_file(tmp_path, "0,0,1,2.0,x", header="tag_id,t_s,anchor_id,range_m,comment")
    ranges, report = read_ranges_csv(p)
    assert len(ranges) == 1
    assert "ranges.csv: ignored columns tag_id, comment" in report.notes


def test_trailing_commas_make_an_unnamed_ignored_column(tmp_path):
    p = ranges_file(tmp_path, "0,1,2,", "0.1,1,2,", header="t_s,anchor_id,range_m,")
    ranges, report = read_ranges_csv(p)
    assert len(ranges) == 2 and "ranges.csv: ignored columns (unnamed)" in report.notes


def test_non_integer_seq_is_rejected(tmp_path):
    with pytest.raises(DataError, match="not an integer: '1e300'"):
        read_ranges_csv(ranges_file(tmp_path, "0,1,2,1e300", header="t_s,anchor_id,range_m,seq"))


def test_seq_is_synthesised_from_equal_stamps(tmp_path):
    p = ranges_file(tmp_path, "0.0,1,2", "0.0,2,3", "0.1,1,2", "0.25,1,2", "0.25,2,3", "0.25,3,4")
    ranges, report = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.seq, [0, 0, 1, 2, 2, 2])
    assert any("seq numbered by the 3 distinct stamps" in n for n in report.notes)


# --- measurement problems: skipped and counted ---------------------------------------------------


def test_bad_ranges_and_stamps_are_skipped_by_reason(tmp_path):
    p = ranges_file(
        tmp_path, "0,1,2.0", "nan,1,2.0", "0.1,1,nan", "0.2,1,inf", "0.3,1,0", "0.4,1,-1", "0.5,1,3"
    )
    ranges, report = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.t_s, [0.0, 0.5])
    assert report.skipped == {
        "ranges: t_s not finite": 1,
        "ranges: range_m not finite": 2,
        "ranges: range_m <= 0": 2,
    }
    assert report.rows_read["ranges"] == 7 and report.rows_kept["ranges"] == 2


def test_exact_and_conflicting_duplicates(tmp_path):
    p = ranges_file(tmp_path, "0,1,2.0", "0,2,3.0", "0,1,2.0", "0,1,2.5", "0.1,1,2.1", "0.1,1,2.1")
    ranges, report = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.anchor_id, ["1", "2", "1"])
    np.testing.assert_array_equal(ranges.range_m, [2.0, 3.0, 2.1])  # the first of each pair kept
    assert report.skipped == {"ranges: exact duplicate": 2, "ranges: conflicting duplicate": 1}


def test_duplicates_by_seq_when_present(tmp_path):
    # a device stamping each range of a cycle separately: same seq + anchor twice is a conflict
    header = "t_s,anchor_id,range_m,seq"
    p = ranges_file(
        tmp_path, "0.001,1,2.0,7", "0.002,2,3.0,7", "0.003,1,2.2,7", "0.101,1,2.0,8", header=header
    )
    ranges, report = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.range_m, [2.0, 3.0, 2.0])
    assert report.skipped == {"ranges: conflicting duplicate": 1}


def test_out_of_order_rows_are_sorted_stably_and_counted(tmp_path):
    p = ranges_file(tmp_path, "0.2,1,2.2", "0.0,1,2.0", "0.0,2,3.0", "0.1,1,2.1", "0.3,1,2.3", "0.1,2,3.1")
    ranges, report = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.t_s, [0.0, 0.0, 0.1, 0.1, 0.2, 0.3])
    np.testing.assert_array_equal(ranges.anchor_id, ["1", "2", "1", "2", "1", "1"])  # file order kept on ties
    np.testing.assert_array_equal(ranges.seq, [0, 0, 1, 1, 2, 3])
    assert report.out_of_order["ranges"] == 4
    assert "ranges.csv: 4 rows out of time order; sorted by time" in report.notes


def test_sort_uses_seq_on_equal_stamps(tmp_path):
    p = ranges_file(
        tmp_path, "1.0,1,2.0,11", "1.0,2,3.0,10", "0.5,1,2.0,9", header="t_s,anchor_id,range_m,seq"
    )
    ranges, _ = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.seq, [9, 10, 11])
    assert (np.diff(ranges.t_s) >= 0).all()


def test_gaps_are_reported_not_rejected(tmp_path):
    rows = [f"{0.1 * i:.1f},1,2" for i in range(10)] + ["5.0,1,2"]
    ranges, report = read_ranges_csv(ranges_file(tmp_path, *rows))
    assert len(ranges) == 11
    assert report.largest_gap_s["ranges"] == pytest.approx(4.1)
    assert "ranges.csv: largest gap 4.100 s (after t = 0.900 s)" in report.notes


def test_unknown_anchor_ids_are_skipped_per_id(tmp_path):
    p = ranges_file(tmp_path, "0,1,2", "0,7,3", "0,9,4", "0.1,7,3", "0.1,2,5")
    ranges, report = read_ranges_csv(p, anchor_ids={1, 2, 3})
    np.testing.assert_array_equal(ranges.anchor_id, ["1", "2"])
    assert report.skipped == {"ranges: unknown anchor id 7": 2, "ranges: unknown anchor id 9": 1}
    assert "ranges.csv: 3 ranges skipped for unknown anchor ids [7, 9]" in report.notes


def test_no_range_left_is_an_error(tmp_path):
    with pytest.raises(DataError, match=r"no usable range rows .*unknown anchor id 7: 1"):
        read_ranges_csv(ranges_file(tmp_path, "0,7,2", "0.1,1,nan"), anchor_ids={1})
    with pytest.raises(DataError, match="no usable range rows"):
        read_ranges_csv(ranges_file(tmp_path))


# --- anchors -------------------------------------------------------------------------------------


def test_anchors(tmp_path):
    a = read_anchors_csv(put(tmp_path, "a.csv", "anchor_id,x_m,y_m,z_m,label\n3,1,2,3,door\n1,4,5,6,\n"))
    np.testing.assert_array_equal(a.anchor_id, ["3", "1"])
    np.testing.assert_array_equal(a.positions(), [[1, 2, 3], [4, 5, 6]])


def test_anchors_need_a_height(tmp_path):
    with pytest.raises(DataError) as e:
        read_anchors_csv(put(tmp_path, "a.csv", "anchor_id,x_m,y_m\n1,0,0\n"))
    assert e.value.field == "column z_m"


def test_duplicate_anchor_id_names_id_and_line(tmp_path):
    p = put(tmp_path, "a.csv", "anchor_id,x_m,y_m,z_m\n1,0,0,3\n2,5,0,3\n# moved\n1,0,5,3\n")
    with pytest.raises(DataError, match="anchor id 1 appears with two positions \\(first on line 2\\)") as e:
        read_anchors_csv(p)
    assert e.value.field == "line 5, column anchor_id"
    p = put(tmp_path, "b.csv", "anchor_id,x_m,y_m,z_m\nA3,0,0,3\n2,5,0,3\nA3,0,0,3\n")
    with pytest.raises(DataError, match="duplicate anchor id A3 \\(first on line 2\\)"):
        read_anchors_csv(p)


def test_anchor_coordinates_must_be_finite(tmp_path):
    with pytest.raises(DataError, match="finite") as e:
        read_anchors_csv(put(tmp_path, "a.csv", "anchor_id,x_m,y_m,z_m\n1,0,nan,3\n"))
    assert e.value.field == "line 2, column y_m"


# --- imu, flow, truth ----------------------------------------------------------------------------


def test_imu_minimal_columns_and_nan_rows(tmp_path):
    text = "t_s,ax_mps2,ay_mps2,wz_radps\n0.02,1,2,0.1\n0.00,1,2,0.1\nnan,1,2,3\n0.01,nan,2,3\n0.03,1,2,inf\n"
    imu, report = read_imu_csv(put(tmp_path, "imu.csv", text))
    np.testing.assert_array_equal(imu.t_s, [0.0, 0.02])
    assert np.isnan(imu.az_mps2).all() and np.isnan(imu.yaw_rad).all() and np.isnan(imu.wx_radps).all()
    assert report.skipped == {"imu: t_s not finite": 1, "imu: non-finite value": 2}
    assert report.out_of_order["imu"] == 1


def test_imu_nan_in_optional_column_is_kept(tmp_path):
    imu, report = read_imu_csv(
        put(tmp_path, "imu.csv", "t_s,ax_mps2,ay_mps2,wz_radps,yaw_rad\n0,1,2,3,nan\n")
    )
    assert len(imu) == 1 and report.skipped == {}


def test_flow_skips_bad_intervals_and_heights(tmp_path):
    rows = ["0.05,0.05,0.1,0.2,0.0,0.5,200", "0.10,0,0.1,0.2,0.0,0.5,200", "0.15,-0.05,0.1,0.2,0,0.5,200"]
    rows += ["0.20,0.05,0.1,0.2,0.0,0,200", "0.25,0.05,nan,0.2,0.0,0.5,200", "0.30,0.05,0.1,0.2,0.0,0.5,0"]
    flow, report = read_flow_csv(put(tmp_path, "flow.csv", "\n".join([FLOW_HEADER, *rows])))
    np.testing.assert_array_equal(flow.t_s, [0.05, 0.30])
    np.testing.assert_array_equal(flow.integrated_xgyro_rad, [0.0, 0.0])
    np.testing.assert_array_equal(flow.quality, [200, 0])  # quality 0 is data, not an error
    assert report.skipped == {
        "flow: integration_time_s <= 0": 2,
        "flow: distance_m <= 0": 1,
        "flow: non-finite value": 1,
    }


def test_flow_header_only_gives_an_empty_stream(tmp_path):
    flow, report = read_flow_csv(put(tmp_path, "flow.csv", FLOW_HEADER + "\n"))
    assert len(flow) == 0 and flow.quality.dtype == np.int64
    assert "flow.csv: no usable flow rows" in report.notes


def test_truth_trajectory_with_and_without_yaw(tmp_path):
    truth = read_truth_csv(put(tmp_path, "t.csv", "t_s,x_m,y_m\n0,1,2\n0.1,1.1,2\n"))
    np.testing.assert_array_equal(truth.x_m, [1, 1.1])
    assert np.isnan(truth.yaw_rad).all() and np.isnan(truth.omega_radps).all()
    report = LogReport()
    truth = read_truth_csv(
        put(tmp_path, "t.csv", "t_s,x_m,y_m,yaw_rad\n0.1,1,2,0.5\n0,1,2,0.4\n"), report=report
    )
    np.testing.assert_array_equal(truth.yaw_rad, [0.4, 0.5])
    assert report.out_of_order["truth"] == 1


# --- the report ----------------------------------------------------------------------------------


def test_report_merge_and_summary(tmp_path):
    _, a = read_ranges_csv(ranges_file(tmp_path, "0,1,2", "0,1,2", "0.1,1,nan"))
    _, b = read_imu_csv(put(tmp_path, "imu.csv", "t_s,ax_mps2,ay_mps2,wz_radps\n0,1,2,nan\n0.1,1,2,3\n"))
    merged = LogReport().merge(a).merge(b)
    assert merged.skipped == {
        "ranges: range_m not finite": 1,
        "ranges: exact duplicate": 1,
        "imu: non-finite value": 1,
    }
    text = merged.summary()
    assert "ranges: 3 rows read, 1 kept" in text and "imu: 2 rows read, 1 kept" in text
    assert "  ranges: exact duplicate: 1" in text
    assert LogReport().merge(merged).merge(merged).skipped["imu: non-finite value"] == 2


# --- writer, run directories, round trip ---------------------------------------------------------


def test_writer_writes_unknown_link_class_as_empty_cell(tmp_path):
    stream = RangeStream(
        t_s=np.array([0.0, 0.0]),
        anchor_id=np.array([1, 2]),
        range_m=np.array([2.0, 3.0]),
        rss_dbm=np.array([np.nan, -80.0]),
        seq=np.array([0, 0]),
        link_class=np.array([-1, 1]),
    )
    text = stream_to_csv_text(stream)
    assert text.splitlines()[1:] == ["0.000000,1,2.000000,nan,0,", "0.000000,2,3.000000,-80.0000,0,nlos_soft"]
    back, _ = read_ranges_csv(put(tmp_path, "r.csv", text))
    np.testing.assert_array_equal(back.link_class, [-1, 1])
    assert np.isnan(back.rss_dbm[0])
    with pytest.raises(ValueError, match="link_class"):
        stream_to_csv_text(RangeStream(**(stream.columns() | {"link_class": np.array([0, 4])})))


@pytest.fixture(scope="module")
def run_b(tmp_path_factory):
    loaded = load_scenario("scenario-b")
    run = simulate_run(loaded, 1)
    d = tmp_path_factory.mktemp("run-b")
    for name in ("truth", "ranges", "imu", "flow"):
        write_stream_csv(getattr(run, name), d / f"{name}.csv")
    write_anchors_csv(run.anchors, d / "anchors.csv")
    (d / "meta.json").write_text(json.dumps(simulate_cmd.run_meta(loaded, run, 1)))
    return run, d


def test_round_trip_of_a_simulated_run(run_b):
    run, d = run_b
    got = read_run_dir(d)
    assert got.report.skipped == {} and got.meta["scenario"] == "scenario-b"
    tol = {"t_s": 5e-7, "range_m": 5e-7, "rss_dbm": 5e-5, "integration_time_s": 5e-7}
    for name in ("ranges", "imu", "flow", "truth"):
        want, have = getattr(run, name), getattr(got, name)
        assert len(have) == len(want), name
        for col, a in want.columns().items():
            b = getattr(have, col)
            if name in ("ranges", "flow") and col in type(want).INT_COLUMNS | type(want).ID_COLUMNS:
                np.testing.assert_array_equal(b, a, err_msg=f"{name}.{col}")
            else:
                np.testing.assert_allclose(b, a, rtol=1e-9, atol=tol.get(col, 1e-12), err_msg=f"{name}.{col}")
    np.testing.assert_array_equal(got.anchors.positions(), run.anchors.positions())
    assert not any("meta.json" in n for n in got.report.notes)


def test_run_dir_optional_streams_and_counts(run_b, tmp_path):
    _, d = run_b
    for name in ("anchors", "ranges"):
        (tmp_path / f"{name}.csv").write_bytes((d / f"{name}.csv").read_bytes())
    meta = json.loads((d / "meta.json").read_text())
    meta["counts"]["ranges"] += 1
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    got = read_run_dir(tmp_path)
    assert got.imu is None and got.flow is None and got.truth is None
    assert any(n.startswith("meta.json: counts.ranges is") for n in got.report.notes)


@pytest.mark.parametrize(
    ("meta", "field", "match"),
    [
        ('{"format": "other", "version": 1}', "format", "expected 'forktrack-run', found 'other'"),
        ('{"format": "forktrack-run", "version": 2}', "version", "unsupported version 2"),
        ('{"format": "forktrack-run", "version": true}', "version", "unsupported version True"),
        ('{"format": "forktrack-run",', "line 1, column 28", "not valid JSON"),
        ("[1]", None, "expected a JSON object"),
    ],
)
def test_run_dir_meta_is_validated(tmp_path, meta, field, match):
    put(tmp_path, "meta.json", meta)
    with pytest.raises(DataError, match=match) as e:
        read_run_dir(tmp_path)
    assert e.value.field == field


def test_run_dir_needs_meta_and_a_directory(tmp_path):
    with pytest.raises(DataError, match=r"no meta\.json"):
        read_run_dir(tmp_path)
    with pytest.raises(DataError, match="no such directory"):
        read_run_dir(tmp_path / "missing")


def test_run_format_matches_the_writer():
    assert (RUN_FORMAT, RUN_FORMAT_VERSION) == (simulate_cmd.RUN_FORMAT, simulate_cmd.RUN_FORMAT_VERSION)


def test_fast_and_careful_parsers_agree(run_b, monkeypatch):
    _, d = run_b
    fast = read_run_dir(d)
    monkeypatch.setattr(csv_table, "_fast_chunk", lambda *args: None)
    careful = read_run_dir(d)
    for name in ("ranges", "imu", "flow", "truth"):
        for col, a in getattr(fast, name).columns().items():
            b = getattr(careful, name).columns()[col]
            assert a.dtype == b.dtype, f"{name}.{col}"
            np.testing.assert_array_equal(b, a, err_msg=f"{name}.{col}")


def test_chunks_mixing_fast_and_careful_parsing(tmp_path, monkeypatch):
    monkeypatch.setattr(csv_table, "CHUNK_ROWS", 2)
    header = "t_s,anchor_id,range_m,rss_dbm,link_class"
    rows = ("0,1,2,-80,los", "0,2,3,-81,out", "0.1,1,2,,", "0.1,2,3,-82,nlos_soft")
    p = ranges_file(tmp_path, *rows, header=header)
    ranges, _ = read_ranges_csv(p)
    np.testing.assert_array_equal(ranges.rss_dbm, [-80, -81, np.nan, -82])
    np.testing.assert_array_equal(ranges.link_class, [0, 3, -1, 1])
    np.testing.assert_array_equal(ranges.seq, [0, 0, 1, 1])
