"""Any anchor id: canonical strings, natural order, CSV / bag / scenario round trips, and the locator
giving the same track whatever the anchors are called."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.anchor_ids import (
    as_id_array,
    canonical_id,
    natural_sorted,
    ros_anchor_numbers,
)
from forktrack.cli import main
from forktrack.io.csv_logs import write_anchors_csv, write_stream_csv
from forktrack.io.log_readers import read_anchors_csv, read_ranges_csv
from forktrack.streams import Anchors, RangeStream

STRING_IDS = ["A3", "0x1a2b", "tag0-anc4", "12"]


def test_canonical_forms():
    assert [canonical_id(v) for v in (3, np.int16(3), "3", " 3 ", "+3", "003", "3.0", 3.0)] == ["3"] * 8
    names = ["A3", "0x1a2b", "tag0-anc4", "-2"]
    assert [canonical_id(v) for v in names] == names
    for bad in ("", "  ", 1.5, True):
        with pytest.raises(ValueError):
            canonical_id(bad)
    assert as_id_array(np.array([10, 2])).tolist() == ["10", "2"]


def test_natural_order_keeps_integers_numeric():
    assert natural_sorted(["10", "A10", "2", "b1", "A3", "1"]) == ["1", "2", "10", "A3", "A10", "b1"]
    assert natural_sorted(["anc12", "anc9", "anc10"]) == ["anc9", "anc10", "anc12"]


def test_ros_numbers_are_the_ids_or_natural_ranks():
    numbers, direct = ros_anchor_numbers(["3", "12", "-5"])
    assert direct and numbers.tolist() == [3, 12, -5]
    numbers, direct = ros_anchor_numbers(["tag0-anc4", "A3", "12", "0x1a2b"])
    # natural order: 0x1a2b (digit run 0 first), 12, A3, tag0-anc4
    assert not direct and numbers.tolist() == [3, 2, 1, 0]
    numbers, direct = ros_anchor_numbers(["40000", "1"])  # beyond int16: ranked too
    assert not direct and numbers.tolist() == [1, 0]


def _square_log(ids):
    """A tag moving on a line inside four anchors, all four ranged at each (shared) stamp."""
    xyz = np.array([[0.0, 0.0, 2.0], [10.0, 0.0, 2.0], [10.0, 8.0, 2.0], [0.0, 8.0, 2.0]])
    anchors = Anchors(as_id_array(ids), xyz[:, 0], xyz[:, 1], xyz[:, 2])
    t = np.arange(0.0, 20.0, 0.2)
    tag = np.column_stack([2 + 0.3 * t, 3 + 0.1 * t, np.full(t.size, 1.5)])
    rng = np.random.default_rng(5)
    d = np.linalg.norm(tag[:, None, :] - xyz[None], axis=2) + rng.normal(0, 0.05, (t.size, 4))
    ranges = RangeStream(
        t_s=np.repeat(t, 4),
        anchor_id=np.tile(as_id_array(ids), t.size),
        range_m=d.ravel(),
        rss_dbm=np.full(d.size, -80.0),
        seq=np.repeat(np.arange(t.size), 4),
        link_class=np.full(d.size, -1),
    )
    return anchors, ranges


def _locate(tmp_path, name, ids):
    anchors, ranges = _square_log(ids)
    d = tmp_path / name
    d.mkdir()
    write_anchors_csv(anchors, d / "anchors.csv")
    write_stream_csv(ranges, d / "ranges.csv")
    args = ["locate", "--ranges", str(d / "ranges.csv"), "--anchors", str(d / "anchors.csv")]
    assert main([*args, "--tag-z", "1.5", "--config", "uwb", "--out", str(d / "out")]) == 0
    return d


def test_string_ids_give_the_same_track_as_integer_ids(tmp_path):
    ints = _locate(tmp_path, "ints", ["1", "2", "3", "4"])
    strs = _locate(tmp_path, "strs", STRING_IDS)
    a = read_anchors_csv(strs / "anchors.csv")
    assert a.anchor_id.tolist() == STRING_IDS
    r, _ = read_ranges_csv(strs / "ranges.csv", set(STRING_IDS))
    assert set(r.anchor_id.tolist()) == set(STRING_IDS)
    assert (ints / "out" / "estimate.csv").read_text() == (strs / "out" / "estimate.csv").read_text()


def test_an_id_with_a_comma_is_quoted_and_read_back(tmp_path):
    anchors, _ = _square_log(["a,1", 'b"2', "c", "d"])
    write_anchors_csv(anchors, tmp_path / "a.csv")
    assert read_anchors_csv(tmp_path / "a.csv").anchor_id.tolist() == ["a,1", 'b"2', "c", "d"]


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_bag_round_trip_keeps_string_ids(tmp_path, suffix):
    from forktrack.io.rosbag_read import read_bag
    from forktrack.io.rosbag_write import BagContent, write_bag

    anchors, ranges = _square_log(STRING_IDS)
    path = tmp_path / f"ids{suffix}"
    write_bag(path, BagContent(anchors, ranges=ranges))
    got = read_bag(path)
    assert sorted(got.anchors.anchor_id.tolist()) == sorted(STRING_IDS)
    by_id = dict(zip(got.anchors.anchor_id.tolist(), got.anchors.positions().tolist(), strict=True))
    for j, aid in enumerate(STRING_IDS):
        assert by_id[aid] == anchors.positions()[j].tolist()
    np.testing.assert_array_equal(got.ranges.anchor_id, ranges.anchor_id)
    # with the anchors given as a CSV instead of the markers, the documented numbering maps them back
    got2 = read_bag(path, anchors=anchors)
    np.testing.assert_array_equal(got2.ranges.anchor_id, ranges.anchor_id)


def test_scenario_with_string_ids_simulates(tmp_path):
    import yaml

    from forktrack.scenario import load_scenario

    scn = yaml.safe_load(load_scenario("scenario-b").path.read_text())
    for a, name in zip(scn["anchors"], ["A3", "0x1a2b", "tag0-anc4", 7], strict=False):
        a["id"] = name
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(scn))
    out = tmp_path / "run"
    assert main(["simulate", str(tmp_path / "s.yaml"), "--seed", "1", "--out", str(out)]) == 0
    a = read_anchors_csv(out / "anchors.csv")
    assert a.anchor_id.tolist()[:4] == ["A3", "0x1a2b", "tag0-anc4", "7"]
    r, _ = read_ranges_csv(out / "ranges.csv")
    assert set(r.anchor_id.tolist()) <= set(a.anchor_id.tolist())
    assert main(["locate", str(out), "--out", str(tmp_path / "o")]) == 0


def test_live_pipeline_maps_ranging_numbers_to_string_ids():
    """The ROS node's pipeline takes anchors from the MarkerArray (string ids in the marker text)
    and gives the same track as the batch locator on the same ranges."""
    import dataclasses

    from forktrack.estimation import run_locator
    from forktrack.estimation.config import generic_device_config
    from forktrack.io.rosbag_write import BagContent, encode_markers, encode_ranges
    from forktrack.ros.pipeline import Pipeline, Settings

    anchors, ranges = _square_log(STRING_IDS)
    _, markers = encode_markers(BagContent(anchors, ranges=ranges), 1)
    ns, raws = encode_ranges(ranges, 0, 1, anchors)
    p = Pipeline(Settings(config="uwb", tag_z_m=1.5, bias_correction=False, every_update=True))
    got = []
    p.on_estimate = lambda t, x, P: got.append((t, x[0], x[1]))
    p.add_markers(bytes(markers[0]))
    assert p.anchors.anchor_id.tolist() == natural_sorted(STRING_IDS)  # by int16 number
    p.add_ranging((ns * 1e-9).tolist(), [bytes(r) for r in raws])
    p.process(float(ranges.t_s[-1]) + 10.0, flush=True)
    mm = RangeStream(**{**ranges.columns(), "range_m": np.round(ranges.range_m * 1000) / 1000})  # int32 mm
    # a live device without forktrack meta: the generic device levels (docs/locator-config.md)
    cfg = dataclasses.replace(generic_device_config(), tag_z_m=1.5)
    est = run_locator(anchors, mm, None, None, "uwb", cfg)
    assert len(got) == len(est)
    np.testing.assert_allclose([g[1] for g in got], est.x_m, atol=1e-9)
    np.testing.assert_allclose([g[2] for g in got], est.y_m, atol=1e-9)


def test_short_ids_and_long_ids_map_alike_with_unknown_rows():
    """Ids of one or two characters take the locator's code-point path, longer ones the string
    path: the same log under both namings gives the same track, the same count of rows with an
    unknown id, and in ``unknown_anchor: error`` mode the same first unknown row."""
    from forktrack.errors import DataError
    from forktrack.estimation import LocatorConfig, run_locator

    def run(ids, unknown, mode="skip"):
        anchors, ranges = _square_log(ids)
        aid = ranges.anchor_id.copy().astype(object)
        aid[[7, 50, 51]] = unknown  # three rows of an id no anchor has
        ranges = RangeStream(ranges.t_s, as_id_array(aid), ranges.range_m, ranges.rss_dbm,
                             ranges.seq, ranges.link_class)  # fmt: skip
        return run_locator(
            anchors, ranges, None, None, "uwb", LocatorConfig(tag_z_m=1.5, unknown_anchor=mode)
        )

    short = run(["1", "2", "10", "4"], "9")
    long = run(["anc-1", "anc-2", "anc-10", "anc-4"], "anc-9")
    assert short.counts["ranges_unknown_anchor"] == long.counts["ranges_unknown_anchor"] == 3
    np.testing.assert_array_equal(short.x_m, long.x_m)
    np.testing.assert_array_equal(short.range_status, long.range_status)
    for ids, bad in ((["1", "2", "10", "4"], "9"), (["anc-1", "anc-2", "anc-10", "anc-4"], "anc-9")):
        with pytest.raises(DataError, match=f"unknown anchor id {bad}"):
            run(ids, bad, mode="error")
