"""Real ROS 1 (Debian's python3-rosbag, python3-genpy) against forktrack's bags, both ways.

The Debian packages live in the system Python (/usr/bin/python3), so each check runs a small
script there and talks JSON. Skipped when the packages are not installed (.ci/run installs them).
"""

from __future__ import annotations

import json
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from forktrack.io import ros_msgs as rm
from forktrack.io.rosbag_read import read_bag
from forktrack.io.rosbag_write import BagContent, write_bag
from forktrack.streams import Anchors, RangeStream

SYSTEM_PYTHON = "/usr/bin/python3"


def _has_rosbag() -> bool:
    if not Path(SYSTEM_PYTHON).exists():
        return False
    r = subprocess.run([SYSTEM_PYTHON, "-c", "import rosbag, genpy, genpy.dynamic"], capture_output=True)
    return r.returncode == 0


pytestmark = pytest.mark.skipif(
    not _has_rosbag(), reason="Debian ROS 1 (python3-rosbag, python3-genpy) not installed"
)


def run_system(script: str, *args: str) -> dict:
    r = subprocess.run(
        [SYSTEM_PYTHON, "-c", textwrap.dedent(script), *args], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


READ_SCRIPT = """
import json, sys, rosbag
bag = rosbag.Bag(sys.argv[1])
info = bag.get_type_and_topic_info()
out = {"topics": {t: [v.msg_type, v.message_count] for t, v in info.topics.items()},
       "md5": {t: c for t, c in info.msg_types.items()}, "ranging": [], "imu": [], "markers": []}
for topic, msg, t in bag.read_messages():
    if "ranging" in topic and len(out["ranging"]) < 20:
        out["ranging"].append([t.to_nsec(), msg.anchorId, msg.tagId, msg.range, msg.seq, msg.rss,
                               msg.errorEstimation])
    elif topic == "/gtec/gazebo/imu" and len(out["imu"]) < 5:
        out["imu"].append([msg.header.stamp.to_nsec(), msg.header.frame_id, msg.linear_acceleration.x,
                           msg.angular_velocity.z, msg.orientation.z, msg.orientation.w])
    elif "anchors" in topic and not out["markers"]:
        out["markers"] = [[m.id, m.pose.position.x, m.pose.position.y, m.pose.position.z, m.color.g]
                          for m in msg.markers]
bag.close()
print(json.dumps(out))
"""


def _content(seed=3, n_cycles=30) -> BagContent:
    rng = np.random.default_rng(seed)
    anchors = Anchors(
        np.array([1, 2, 3, 4]), np.array([0.0, 10, 10, 0]), np.array([0.0, 0, 8, 8]), np.full(4, 2.5)
    )
    t = np.repeat(np.arange(n_cycles) * 0.1, 4)
    ranges = RangeStream(
        t_s=t,
        anchor_id=np.tile(anchors.anchor_id, n_cycles),
        range_m=rng.uniform(1, 12, t.size),
        rss_dbm=rng.uniform(-95, -70, t.size),
        seq=np.repeat(np.arange(n_cycles), 4),
        link_class=np.zeros(t.size, int),
    )
    return BagContent(
        anchors,
        tag_id=0,
        ranges=ranges,
        link_t_s=np.arange(n_cycles) * 0.1,
        link_class=np.zeros((n_cycles, 4), int),
        meta={"tag_z_m": 1.5},
    )


def test_real_rosbag_reads_forktrack_bag(tmp_path):
    import yaml
    from tests.conftest import BASE_SCENARIO

    from forktrack.commands.simulate import bag_content
    from forktrack.scenario import load_scenario
    from forktrack.simulation import simulate_run

    p = tmp_path / "box.yaml"
    p.write_text(yaml.safe_dump(BASE_SCENARIO, sort_keys=False))
    loaded = load_scenario(str(p))
    run = simulate_run(loaded, 2)
    write_bag(tmp_path / "run.bag", bag_content(loaded, run, 2))
    got = run_system(READ_SCRIPT, str(tmp_path / "run.bag"))
    assert got["topics"] == {
        "/gtec/gazebo/uwb/ranging/0": ["gtec_msgs/Ranging", len(run.ranges)],
        "/gtec/gazebo/uwb/anchors/0": ["visualization_msgs/MarkerArray", len(run.cycle_t_s)],
        "/gtec/gazebo/imu": ["sensor_msgs/Imu", len(run.imu)],
        "/gtec/gazebo/px4flow": ["mavros_msgs/OpticalFlowRad", len(run.flow)],
        "/gtec/gazebo/pos": ["geometry_msgs/PoseWithCovarianceStamped", len(run.truth)],
        "/forktrack/meta": ["std_msgs/String", 1],
        "/gtec/gazebo/building": ["visualization_msgs/MarkerArray", 1],
        "/gtec/odom": ["nav_msgs/Odometry", len(run.odom)],
    }
    assert got["md5"]["gtec_msgs/Ranging"] == rm.md5sum(rm.RANGING) == "d30ca10e8481651a0f8849efb5e0d638"
    assert got["md5"]["mavros_msgs/OpticalFlowRad"] == "65d93e03c6188c7ee30415b2a39ad40d"
    r = run.ranges
    for k, (t_ns, aid, tag, rng_mm, seq, rss, err) in enumerate(got["ranging"]):
        assert t_ns == round(r.t_s[k] * 1e9) and str(aid) == r.anchor_id[k] and tag == 0
        assert rng_mm == round(r.range_m[k] * 1000) and seq == r.seq[k] and rss == r.rss_dbm[k] and err == 0.0
    for k, (t_ns, frame, ax, wz, qz, qw) in enumerate(got["imu"]):
        assert t_ns == round(run.imu.t_s[k] * 1e9) and frame == "imu_link"
        assert ax == run.imu.ax_mps2[k] and wz == run.imu.wz_radps[k]
        assert np.arctan2(2 * qw * qz, 1 - 2 * qz * qz) == pytest.approx(run.imu.yaw_rad[k], abs=1e-12)
    assert [str(m[0]) for m in got["markers"]] == run.anchors.anchor_id.tolist()
    assert [m[1:4] for m in got["markers"]] == run.anchors.positions().tolist()


WRITE_SCRIPT = """
import json, sys, rosbag, genpy, genpy.dynamic, rospy
from genpy import Time
spec = json.load(open(sys.argv[2]))
Ranging = genpy.dynamic.generate_dynamic("gtec_msgs/Ranging", spec["ranging_msg"])["gtec_msgs/Ranging"]
Markers = genpy.dynamic.generate_dynamic("visualization_msgs/MarkerArray", spec["markers_msg"])
MarkerArray, Marker = Markers["visualization_msgs/MarkerArray"], Markers["visualization_msgs/Marker"]
bag = rosbag.Bag(sys.argv[1], "w")
t0 = 1_700_000_000
try:
    for t, aid, rng_mm, seq, rss in spec["ranges"]:
        msg = Ranging(anchorId=aid, tagId=7, range=rng_mm, seq=seq, rss=rss, errorEstimation=0.05)
        bag.write("/gtec/toa/ranging", msg, Time.from_sec(t0 + t))
    arr = MarkerArray()
    for aid, x, y, z in spec["anchors"]:
        m = Marker(id=aid, type=3, action=0)
        m.header.frame_id = "world"
        m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
        m.pose.orientation.w = 1.0
        arr.markers.append(m)
    bag.write("/gtec/toa/anchors", arr, Time.from_sec(t0))
finally:
    bag.close()
print(json.dumps({"md5": Ranging._md5sum}))
"""


def test_forktrack_reads_bag_written_by_real_rosbag(tmp_path):
    c = _content()
    r = c.ranges
    spec = {
        "ranging_msg": rm.RANGING_MSG_ROS1,
        "markers_msg": rm.typestore(1).generate_msgdef(rm.MARKERS)[0],
        "ranges": [
            [
                float(r.t_s[i]),
                int(r.anchor_id[i]),
                round(r.range_m[i] * 1000),
                int(r.seq[i]),
                float(r.rss_dbm[i]),
            ]
            for i in range(len(r))
        ],
        "anchors": [
            [int(i), float(x), float(y), float(z)]
            for i, x, y, z in zip(c.anchors.anchor_id, *c.anchors.positions().T, strict=True)
        ],
    }
    (tmp_path / "spec.json").write_text(json.dumps(spec))
    out = run_system(WRITE_SCRIPT, str(tmp_path / "real.bag"), str(tmp_path / "spec.json"))
    assert out["md5"] == rm.md5sum(rm.RANGING)  # genpy's md5 of the same text
    got = read_bag(tmp_path / "real.bag")
    assert got.meta["topics"]["uwb"] == "/gtec/toa/ranging"
    assert got.meta["time_origin_ns"] == 1_700_000_000 * 10**9  # wall-clock bag re-based
    np.testing.assert_allclose(got.ranges.t_s, r.t_s, atol=1e-6)
    np.testing.assert_allclose(got.ranges.range_m, np.round(r.range_m * 1000) / 1000)
    np.testing.assert_array_equal(got.ranges.anchor_id, r.anchor_id)
    np.testing.assert_array_equal(got.ranges.seq, r.seq)
    np.testing.assert_allclose(got.anchors.positions(), c.anchors.positions())
