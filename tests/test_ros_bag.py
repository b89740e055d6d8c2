"""ROS 1 bag / ROS 2 MCAP writing and reading (rosbags, the mcap library), CLI and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1

from forktrack.cli import main
from forktrack.commands.simulate import bag_content
from forktrack.errors import DataError
from forktrack.io import ros_msgs as rm
from forktrack.io.rosbag_read import read_bag
from forktrack.io.rosbag_write import BagContent, write_bag
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run
from forktrack.streams import Anchors

TOPICS = {
    "/gtec/gazebo/uwb/ranging/0": "gtec_msgs/msg/Ranging",
    "/gtec/gazebo/uwb/anchors/0": "visualization_msgs/msg/MarkerArray",
    "/gtec/gazebo/imu": "sensor_msgs/msg/Imu",
    "/gtec/gazebo/px4flow": "mavros_msgs/msg/OpticalFlowRad",
    "/gtec/odom": "nav_msgs/msg/Odometry",
    "/gtec/gazebo/pos": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/forktrack/meta": "std_msgs/msg/String",
    "/gtec/gazebo/building": "visualization_msgs/msg/MarkerArray",  # tests/test_ros_building.py
}


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """A small simulated run (the shared box-room scenario) and its bag content."""
    import yaml
    from tests.conftest import BASE_SCENARIO

    p = tmp_path_factory.mktemp("scn") / "box.yaml"
    p.write_text(yaml.safe_dump(BASE_SCENARIO, sort_keys=False))
    loaded = load_scenario(str(p))
    run = simulate_run(loaded, 5)
    return str(p), run, bag_content(loaded, run, 5)


@pytest.fixture(scope="module", params=["run.bag", "run.mcap"])
def bag(request, sim, tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / request.param
    counts = write_bag(path, sim[2])
    return path, counts


def test_topics_types_counts_with_rosbags(bag, sim):
    path, counts = bag
    run = sim[1]
    with AnyReader([path]) as r:
        got = {c.topic: (c.msgtype, c.msgcount) for c in r.connections}
        assert {t: v[0] for t, v in got.items()} == TOPICS
        assert got["/gtec/gazebo/uwb/ranging/0"][1] == len(run.ranges)
        assert got["/gtec/gazebo/uwb/anchors/0"][1] == len(run.cycle_t_s)
        assert got["/gtec/gazebo/imu"][1] == len(run.imu)
        assert got["/gtec/gazebo/px4flow"][1] == len(run.flow)
        assert got["/gtec/gazebo/pos"][1] == len(run.truth)
        assert got["/gtec/odom"][1] == len(run.odom)
        assert {t: n for t, (_, n) in got.items()} == counts
        conns = [c for c in r.connections if c.topic in ("/gtec/gazebo/uwb/ranging/0", "/gtec/gazebo/imu")]
        ranging, imu = [], []
        for c, t_ns, raw in r.messages(connections=conns):
            (ranging if "ranging" in c.topic else imu).append((t_ns, r.deserialize(raw, c.msgtype)))
    t0, m0 = ranging[0]
    assert t0 == round(run.ranges.t_s[0] * 1e9)
    anchor = m0.anchorId if path.suffix == ".bag" else m0.anchor_id
    assert str(anchor) == run.ranges.anchor_id[0] and m0.range == round(run.ranges.range_m[0] * 1000)
    assert m0.seq == run.ranges.seq[0] and m0.rss == pytest.approx(run.ranges.rss_dbm[0])
    t1, m1 = imu[3]
    assert m1.header.stamp.sec * 10**9 + m1.header.stamp.nanosec == round(run.imu.t_s[3] * 1e9) == t1
    assert m1.linear_acceleration.x == run.imu.ax_mps2[3] and m1.angular_velocity.z == run.imu.wz_radps[3]
    assert m1.header.frame_id == "imu_link"


def test_marker_colours_follow_link_states(bag, sim):
    path, _ = bag
    run = sim[1]
    with AnyReader([path]) as r:
        conn = [c for c in r.connections if "anchors" in c.topic]
        arrays = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conn)]
    lc = run.links.link_class
    for k in (0, len(arrays) // 2, len(arrays) - 1):
        for j, m in enumerate(arrays[k].markers):
            assert str(m.id) == m.text == run.anchors.anchor_id[j] and m.header.frame_id == "world"
            assert m.pose.position.x == run.anchors.x_m[j] and m.type == 3  # CYLINDER
            rgba = (m.color.r, m.color.g, m.color.b, m.color.a)
            assert rgba == pytest.approx(rm.link_rgba(int(lc[k, j])), abs=1e-6)


def test_mcap_library_reads_forktrack_mcap(tmp_path, sim):
    make_reader = pytest.importorskip("mcap.reader").make_reader
    DecoderFactory = pytest.importorskip("mcap_ros2.decoder").DecoderFactory

    path = tmp_path / "run.mcap"
    write_bag(path, sim[2])
    run = sim[1]
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        s = reader.get_summary()
        channels = {c.topic: c for c in s.channels.values()}
        assert {t: s.schemas[c.schema_id].name for t, c in channels.items()} == TOPICS
        assert s.statistics.channel_message_counts[channels["/gtec/gazebo/px4flow"].id] == len(run.flow)
        flows = [m for *_, m in reader.iter_decoded_messages(topics=["/gtec/gazebo/px4flow"])]
        ranges = [m for *_, m in reader.iter_decoded_messages(topics=["/gtec/gazebo/uwb/ranging/0"])]
    assert flows[2].integrated_x == pytest.approx(run.flow.integrated_x_rad[2], rel=1e-6)
    assert flows[2].integration_time_us == round(run.flow.integration_time_s[2] * 1e6)
    assert flows[2].quality == run.flow.quality[2]
    assert [m.range for m in ranges[:5]] == np.round(run.ranges.range_m[:5] * 1000).astype(int).tolist()
    assert ranges[0].error_estimation == 0.0 and ranges[0].tag_id == 0


def test_read_back_round_trip(bag, sim):
    path, _ = bag
    run = sim[1]
    got = read_bag(path)
    np.testing.assert_array_equal(got.anchors.anchor_id, run.anchors.anchor_id)
    np.testing.assert_allclose(got.anchors.positions(), run.anchors.positions())
    r = got.ranges
    np.testing.assert_allclose(r.t_s, run.ranges.t_s, atol=1e-9)
    np.testing.assert_allclose(r.range_m, run.ranges.range_m, atol=5e-4)
    np.testing.assert_array_equal(r.anchor_id, run.ranges.anchor_id)
    np.testing.assert_array_equal(r.seq, run.ranges.seq)
    np.testing.assert_allclose(got.imu.ax_mps2, run.imu.ax_mps2)
    np.testing.assert_allclose(got.imu.yaw_rad, run.imu.yaw_rad, atol=1e-12)
    np.testing.assert_allclose(got.flow.integrated_y_rad, run.flow.integrated_y_rad, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(got.flow.integration_time_s, run.flow.integration_time_s, atol=1e-6)
    np.testing.assert_allclose(got.truth.x_m, run.truth.x_m)
    np.testing.assert_allclose(got.truth.yaw_rad, run.truth.yaw_rad, atol=1e-12)
    assert got.meta["tag_z_m"] == sim[2].meta["tag_z_m"] and got.meta["time_origin_ns"] == 0


def test_cli_simulate_bag_locate_bag_matches_run_dir(tmp_path, sim, capsys):
    scn = sim[0]
    assert (
        main(
            [
                "simulate",
                scn,
                "--seed",
                "5",
                "--out",
                str(tmp_path / "run"),
                "--bag",
                str(tmp_path / "r.mcap"),
            ]
        )
        == 0
    )
    assert (tmp_path / "r.mcap").is_file()
    out_bag, out_dir = tmp_path / "lb", tmp_path / "ld"
    args = ["--config", "uwb+imu+flow"]
    assert (
        main(
            [
                "locate",
                str(tmp_path / "r.mcap"),
                *args,
                "--out",
                str(out_bag),
                "--bag-out",
                str(tmp_path / "e.bag"),
            ]
        )
        == 0
    )
    assert main(["locate", str(tmp_path / "run"), *args, "--out", str(out_dir)]) == 0
    a = json.loads((out_bag / "locate.json").read_text())
    b = json.loads((out_dir / "locate.json").read_text())
    assert a["range_bias_correction"] == b["range_bias_correction"] is not None
    assert a["metrics"]["position"]["mae_m"] == pytest.approx(b["metrics"]["position"]["mae_m"], abs=0.02)
    with AnyReader([tmp_path / "e.bag"]) as r:
        est = {c.topic: c for c in r.connections}["/gtec/kfpos"]
        assert est.msgtype == rm.POSE and est.msgcount == a["updates"]
        msg = r.deserialize(next(r.messages(connections=[est]))[2], rm.POSE)
        assert msg.pose.covariance[0] > 0 and msg.header.frame_id == "world"


def test_bag_format_option_and_rosbag2_directory(tmp_path, sim):
    write_bag(tmp_path / "d", sim[2], fmt="ros2")
    assert (tmp_path / "d" / "metadata.yaml").is_file()
    assert len(read_bag(tmp_path / "d").ranges) == len(sim[1].ranges)
    write_bag(tmp_path / "x.bag", sim[2], fmt="ros1")
    with pytest.raises(DataError, match="cannot tell the bag format"):
        write_bag(tmp_path / "x.dat", sim[2])


def _ranging_only(path: Path, topic: str, with_markers: bool, content: BagContent) -> None:
    """A bag with the ranges (and markers) on other topic names, as the later original code."""
    a = content.anchors
    anchors = a if with_markers else Anchors(a.anchor_id[:0], a.x_m[:0], a.y_m[:0], a.z_m[:0])
    topics = {"uwb": topic, "anchors": "/gtec/toa/anchors"}
    write_bag(path, BagContent(anchors, ranges=content.ranges), topics=topics)


def test_alternative_topics_overrides_and_anchors_file(tmp_path, sim):
    content = sim[2]
    _ranging_only(tmp_path / "toa.bag", "/gtec/toa/ranging", True, content)
    got = read_bag(tmp_path / "toa.bag")
    assert got.meta["topics"]["uwb"] == "/gtec/toa/ranging" and got.imu is None and got.truth is None
    _ranging_only(tmp_path / "my.bag", "/my/ranging", False, content)
    with pytest.raises(DataError, match="no anchors"):
        read_bag(tmp_path / "my.bag", topics={"uwb": "/my/ranging"})
    got = read_bag(tmp_path / "my.bag", topics={"uwb": "/my/ranging"}, anchors=content.anchors)
    assert len(got.ranges) == len(content.ranges)
    a = content.anchors
    rows = "".join(
        f"{int(i)},{x},{y},{z}\n" for i, x, y, z in zip(a.anchor_id, *a.positions().T, strict=True)
    )
    (tmp_path / "anchors.csv").write_text("anchor_id,x_m,y_m,z_m\n" + rows)
    args = ["--topic", "uwb=/my/ranging", "--anchors", str(tmp_path / "anchors.csv"), "--tag-z", "1.5"]
    rc = main(["locate", str(tmp_path / "my.bag"), *args, "--out", str(tmp_path / "o")])
    assert rc == 0 and json.loads((tmp_path / "o" / "locate.json").read_text())["metrics"] is None


def _err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("forktrack: error: ")
    return err


def test_bad_bags_give_one_line_errors(tmp_path, sim, capsys):
    good = tmp_path / "good.bag"
    write_bag(good, sim[2])
    data = good.read_bytes()
    (tmp_path / "trunc.bag").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00garbage" * 50)
    for name in ("trunc.bag", "junk.mcap", "missing.bag"):
        assert main(["locate", str(tmp_path / name), "--out", str(tmp_path / "o")]) == 2
        assert name in _err(capsys)
    assert main(["locate", str(good), "--topic", "imu=/nope", "--out", str(tmp_path / "o")]) == 2
    assert "/nope: topic not in the bag" in _err(capsys)
    assert main(["locate", str(good), "--topic", "bogus", "--out", str(tmp_path / "o")]) == 2
    assert "KIND=TOPIC" in _err(capsys)
    assert not (tmp_path / "o").exists()


def test_unknown_type_and_anchor_without_marker(tmp_path, sim, capsys):
    ts = rm.typestore(1)
    path = tmp_path / "wrong.bag"
    w = Writer1(path)
    w.open()
    c = w.add_connection("/gtec/gazebo/uwb/ranging/0", rm.STRING, typestore=ts)
    w.write(c, 1, ts.serialize_ros1(ts.types[rm.STRING]("hi"), rm.STRING))
    w.close()
    assert main(["locate", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "/gtec/gazebo/uwb/ranging/0: unknown message type std_msgs/msg/String" in _err(capsys)
    a = sim[2].anchors
    few = a.__class__(a.anchor_id[:2], a.x_m[:2], a.y_m[:2], a.z_m[:2])
    write_bag(tmp_path / "few.bag", BagContent(few, ranges=sim[2].ranges))
    with pytest.raises(DataError, match=r"/gtec/gazebo/uwb/anchors/0: no position for anchor\(s\) 3, 4"):
        read_bag(tmp_path / "few.bag")


def test_failed_write_leaves_nothing(tmp_path, sim, monkeypatch):
    import forktrack.io.rosbag_write as wmod

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(wmod.Writer2, "write", boom)
    with pytest.raises(OSError):
        write_bag(tmp_path / "x.mcap", sim[2])
    assert list(tmp_path.iterdir()) == []


def test_wall_clock_bag_is_rebased(tmp_path, sim):
    import dataclasses

    c = sim[2]
    off = 1.7e9
    ranges = dataclasses.replace(c.ranges, t_s=c.ranges.t_s + off)
    shifted = dataclasses.replace(
        c, ranges=ranges, imu=None, flow=None, truth=None, meta=None, link_t_s=c.link_t_s + off
    )
    write_bag(tmp_path / "wall.bag", shifted)
    got = read_bag(tmp_path / "wall.bag")
    assert got.meta["time_origin_ns"] == round((c.ranges.t_s[0] + off) * 1e9)
    np.testing.assert_allclose(got.ranges.t_s, c.ranges.t_s - c.ranges.t_s[0], atol=1e-6)


def test_odometry_round_trip(bag, sim):
    """nav_msgs/Odometry on /gtec/odom: twist.linear.x = speed, twist.angular.z = yaw rate."""
    path, _ = bag
    run = sim[1]
    with AnyReader([path]) as r:
        conn = [c for c in r.connections if c.topic == "/gtec/odom"]
        first = r.deserialize(next(iter(r.messages(connections=conn)))[2], conn[0].msgtype)
    assert first.twist.twist.linear.x == run.odom.speed_mps[0]
    assert first.twist.twist.angular.z == run.odom.yaw_rate_radps[0]
    assert first.header.frame_id == "odom" and first.child_frame_id == "base_link"
    got = read_bag(path).odom
    np.testing.assert_allclose(got.t_s, run.odom.t_s, atol=1e-9)
    np.testing.assert_array_equal(got.speed_mps, run.odom.speed_mps)
    np.testing.assert_array_equal(got.yaw_rate_radps, run.odom.yaw_rate_radps)
