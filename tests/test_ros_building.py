"""The building in ROS bags: walls, racks and floor zones as latched CUBE markers at t = 0.

Bags written by ``forktrack simulate --bag`` (ROS 1 and MCAP) are read back with rosbags (and the
MCAP channel metadata with the ``mcap`` library; the ROS 1 connection header with Debian's real
rosbag when it is installed). Each cube's footprint (centre ± R(yaw)·(±sx/2, ±sy/2)) must be the
wall / rack / zone rectangle of the scenario, computed here from the scenario's own numbers.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from forktrack.cli import main
from forktrack.io.ros_building import BUILDING_TOPIC

SYSTEM_PYTHON = "/usr/bin/python3"


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> tuple[Path, dict]:
    from tests.conftest import BASE_SCENARIO

    data = json.loads(json.dumps(BASE_SCENARIO))
    data["building"]["walls"].append({"start": [2, 6], "end": [4, 7.5], "thickness_m": 0.2, "height_m": 2.5})
    data["building"]["obstacles"][0]["yaw_deg"] = 30.0
    data["sensors"] = {"flow": {"zones": [{"x_min": 6, "y_min": 1, "x_max": 9, "y_max": 3, "quality": 40}]}}
    path = tmp_path_factory.mktemp("building") / "hall.yaml"
    path.write_text(json.dumps(data))  # JSON is YAML
    return path, data


@pytest.fixture(scope="module")
def bags(scenario, tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    out = {}
    for ext in ("bag", "mcap"):
        out[ext] = d / f"hall.{ext}"
        args = [
            "simulate",
            str(scenario[0]),
            "--seed",
            "3",
            "--out",
            str(d / f"run-{ext}"),
            "--bag",
            str(out[ext]),
        ]
        assert main(args) == 0
    return out


def read_building(path: Path):
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == BUILDING_TOPIC]
        assert len(conns) == 1 and conns[0].msgtype == "visualization_msgs/msg/MarkerArray"
        msgs = [
            (t, reader.deserialize(d, conns[0].msgtype)) for _, t, d in reader.messages(connections=conns)
        ]
        return conns[0], msgs


def footprint(m) -> np.ndarray:
    """(4, 2) corners of a CUBE marker's footprint, from its pose and scale."""
    q = m.pose.orientation
    assert q.x == 0 and q.y == 0
    yaw = 2 * math.atan2(q.z, q.w)
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = m.scale.x / 2, m.scale.y / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    centre = np.array([m.pose.position.x, m.pose.position.y])
    return np.column_stack([local[:, 0] * c - local[:, 1] * s, local[:, 0] * s + local[:, 1] * c]) + centre


def same_corners(a: np.ndarray, b: np.ndarray) -> bool:
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    return bool(np.all(d.min(axis=1) < 1e-9) and np.all(d.min(axis=0) < 1e-9))


def wall_rectangle(w: dict) -> np.ndarray:
    p0, p1 = np.array(w["start"], float), np.array(w["end"], float)
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.array([-u[1], u[0]]) * w.get("thickness_m", 0.2) / 2
    return np.array([p0 - n, p1 - n, p1 + n, p0 + n])


def box_rectangle(o: dict) -> np.ndarray:
    yaw = math.radians(o.get("yaw_deg", 0.0))
    ex = np.array([math.cos(yaw), math.sin(yaw)]) * o["size"][0] / 2
    ey = np.array([-math.sin(yaw), math.cos(yaw)]) * o["size"][1] / 2
    c = np.array(o["center"], float)
    return np.array([c - ex - ey, c + ex - ey, c + ex + ey, c - ex + ey])


@pytest.mark.parametrize("ext", ["bag", "mcap"])
def test_building_markers_are_the_scenarios_walls_racks_and_zones(bags, scenario, ext):
    _, data = scenario
    conn, msgs = read_building(bags[ext])
    assert [t for t, _ in msgs] == [0]  # one message, at t = 0
    if ext == "bag":
        assert conn.ext.latching == 1
    else:
        (qos,) = conn.ext.offered_qos_profiles
        assert qos.durability.name == "TRANSIENT_LOCAL" and qos.history.name == "KEEP_LAST" and qos.depth == 1
    markers = msgs[0][1].markers
    by_ns = {ns: [m for m in markers if m.ns == ns] for ns in ("walls", "racks", "floor_zones")}
    walls, racks, zones = (
        data["building"]["walls"],
        data["building"]["obstacles"],
        data["sensors"]["flow"]["zones"],
    )
    assert [len(by_ns[k]) for k in by_ns] == [len(walls), len(racks), len(zones)] == [6, 1, 1]
    assert all(m.type == 1 and m.action == 0 and m.header.frame_id == "world" for m in markers)
    for ns in by_ns:
        assert [m.id for m in by_ns[ns]] == list(range(len(by_ns[ns])))
    for m, w in zip(by_ns["walls"], walls, strict=True):
        h = w.get("height_m", 3.0)
        assert same_corners(footprint(m), wall_rectangle(w)), w
        assert m.pose.position.z == pytest.approx(h / 2) and m.scale.z == pytest.approx(h)
    (rack,) = by_ns["racks"]
    assert same_corners(footprint(rack), box_rectangle(racks[0]))
    assert rack.scale.z == racks[0]["height_m"] and rack.pose.position.z == racks[0]["height_m"] / 2
    assert rack.text == racks[0]["name"]
    (zone,) = by_ns["floor_zones"]
    z = zones[0]
    rect = np.array([[z["x_min"], z["y_min"]], [z["x_max"], z["y_min"]], [z["x_max"], z["y_max"]],
                     [z["x_min"], z["y_max"]]], float)  # fmt: skip
    assert same_corners(footprint(zone), rect) and zone.scale.z == pytest.approx(0.01)
    assert 0 < zone.color.a < 1 and zone.text == "flow quality 40"


def test_mcap_channel_offers_transient_local_durability(bags):
    from mcap.reader import make_reader

    with bags["mcap"].open("rb") as fh:
        channels = make_reader(fh).get_summary().channels.values()
    (ch,) = [c for c in channels if c.topic == BUILDING_TOPIC]
    assert "durability: transient_local" in ch.metadata["offered_qos_profiles"]
    others = [c.metadata.get("offered_qos_profiles", "") for c in channels if c.topic != BUILDING_TOPIC]
    assert all("transient_local" not in q for q in others)


def _has_rosbag() -> bool:
    if not Path(SYSTEM_PYTHON).exists():
        return False
    return subprocess.run([SYSTEM_PYTHON, "-c", "import rosbag"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _has_rosbag(), reason="Debian ROS 1 (python3-rosbag) not installed")
def test_real_rosbag_sees_a_latched_building_topic(bags):
    script = (
        "import sys, json, rosbag\n"
        "bag = rosbag.Bag(sys.argv[1])\n"
        "c = [c for c in bag._get_connections() if c.topic == sys.argv[2]]\n"
        "n = [len(m.markers) for _, m, _ in bag.read_messages(topics=[sys.argv[2]])]\n"
        "print(json.dumps({'latching': [x.header.get('latching', b'').decode() for x in c], 'markers': n}))\n"
    )
    r = subprocess.run([SYSTEM_PYTHON, "-c", script, str(bags["bag"]), BUILDING_TOPIC], capture_output=True,
                       text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == {"latching": ["1"], "markers": [8]}


def test_locate_bag_out_carries_the_building_and_the_estimate_covariance(tmp_path):
    """A built-in scenario's bag through ``locate --bag-out``: the building is rebuilt from the
    scenario its meta names, the estimates carry their position covariance."""
    src, out, loc = tmp_path / "b.mcap", tmp_path / "est.mcap", tmp_path / "loc"
    assert (
        main(["simulate", "scenario-b", "--seed", "1", "--out", str(tmp_path / "run"), "--bag", str(src)])
        == 0
    )
    assert main(["locate", str(src), "--config", "uwb", "--out", str(loc), "--bag-out", str(out)]) == 0
    assert json.loads((loc / "locate.json").read_text())["bag_out"] == str(out)  # the result names the bag
    _, msgs = read_building(out)
    # scenario B: the hall's 4 walls and its 2 floor-quality zones (glossy strip, dark dock)
    markers = msgs[0][1].markers
    assert len(markers) == len(read_building(src)[1][0][1].markers) == 6
    assert sorted(m.ns for m in markers) == ["floor_zones"] * 2 + ["walls"] * 4
    est = np.genfromtxt(loc / "estimate.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    with AnyReader([out]) as reader:
        conns = [c for c in reader.connections if c.topic == "/gtec/kfpos"]
        poses = [reader.deserialize(d, conns[0].msgtype) for _, _, d in reader.messages(connections=conns)]
    assert len(poses) == len(est)
    for k in (0, len(est) // 2, len(est) - 1):
        cov = np.asarray(poses[k].pose.covariance).reshape(6, 6)
        want = [[est["cov_xx_m2"][k], est["cov_xy_m2"][k]], [est["cov_xy_m2"][k], est["cov_yy_m2"][k]]]
        np.testing.assert_allclose(cov[:2, :2], want, rtol=1e-5)
        assert poses[k].pose.pose.position.x == pytest.approx(est["x_m"][k], abs=1e-6)
