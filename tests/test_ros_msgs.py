"""Message definitions, hashes and the columnar wire layouts of forktrack.io.ros_msgs."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from forktrack.io import ros_msgs as rm

#: std_msgs/Header md5 (ROS 1, "uint32 seq\ntime stamp\nstring frame_id")
HEADER_MD5 = hashlib.md5(b"uint32 seq\ntime stamp\nstring frame_id").hexdigest()


def ros1_md5(lines: list[str]) -> str:
    """The ROS 1 md5 rule for a flat message: comments and blank lines dropped, one ``type name``
    per line (embedded message types replaced by their md5), no trailing newline."""
    return hashlib.md5("\n".join(lines).encode()).hexdigest()


def test_ranging_md5_independent():
    text = [ln for ln in rm.RANGING_MSG_ROS1.splitlines() if ln.strip()]
    want = ros1_md5(text)
    assert rm.md5sum(rm.RANGING) == want
    # the value in the gtec_msgs package's generated code
    assert want == "d30ca10e8481651a0f8849efb5e0d638"


def test_optical_flow_md5_independent():
    assert HEADER_MD5 == "2176decaecbce78abc3b96ef049fabed"
    body = [ln for ln in rm.FLOW_MSG.splitlines() if ln.strip() and not ln.startswith("#")]
    body = [f"{HEADER_MD5} header" if ln.startswith("std_msgs/Header") else ln for ln in body]
    assert rm.md5sum(rm.FLOW) == ros1_md5(body) == "65d93e03c6188c7ee30415b2a39ad40d"


@pytest.mark.parametrize(
    "msgtype, md5",
    [
        (rm.IMU, "6a62c6daae103f4ff57a132d6f95cec2"),
        (rm.POSE, "953b798c0f514ff060a53a3498ce6246"),
        (rm.MARKERS, "d155b9ce5188fbaf89745847fd5882d7"),
        (rm.STRING, "992ce8a1687cec8c8bd883ec73ca41d1"),
    ],
)
def test_standard_md5(msgtype, md5):
    assert rm.md5sum(msgtype) == md5


def test_ros2_port_is_snake_case_with_same_shape():
    ts1, ts2 = rm.typestore(1), rm.typestore(2)
    names2 = [n for n, _ in ts2.fielddefs[rm.RANGING][1]]
    names1 = [n for n, _ in ts1.fielddefs[rm.RANGING][1]]
    assert names1 == ["anchorId", "tagId", "range", "seq", "rss", "errorEstimation"]
    assert names2 == ["anchor_id", "tag_id", "range", "seq", "rss", "error_estimation"]
    assert rm.field_types(ts1, rm.RANGING) == rm.field_types(ts2, rm.RANGING)
    for t in (rm.RANGING, rm.FLOW, rm.IMU, rm.POSE, rm.MARKERS):
        h = rm.rihs01(t)
        assert h.startswith("RIHS01_") and len(h) == 7 + 64


def _fill(rec: np.ndarray, rng: np.random.Generator) -> None:
    for name in rec.dtype.names:
        if name in ("encap", "frame", "frame_len"):
            continue
        a = rec[name]
        if a.dtype.kind == "f":
            rec[name] = rng.normal(size=a.shape) * 100
        else:
            info = np.iinfo(a.dtype)
            rec[name] = rng.integers(max(info.min, -30000), min(info.max, 30000), size=a.shape)


@pytest.mark.parametrize("ros", [1, 2])
@pytest.mark.parametrize("msgtype", sorted(rm.COLUMNAR_TYPES))
@pytest.mark.parametrize("frame", ["", "w", "abc", "imu_link", "a_longer_frame"])
def test_layout_matches_rosbags_serializer(ros, msgtype, frame):
    ts = rm.typestore(ros)
    rec = rm.empty_records(msgtype, ros, 4, frame)
    _fill(rec, np.random.default_rng(7))
    ser = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    de = ts.deserialize_ros1 if ros == 1 else ts.deserialize_cdr
    for i in range(4):
        raw = rec[i].tobytes()
        msg = de(raw, msgtype)
        assert bytes(ser(msg, msgtype)) == raw
        if rm.layout(msgtype, ros, 0).names[0] != "anchor_id" and msgtype != rm.RANGING:
            assert msg.header.frame_id == frame
    if msgtype == rm.RANGING:
        msg = de(rec[0].tobytes(), msgtype)
        anchor = msg.anchorId if ros == 1 else msg.anchor_id
        assert anchor == rec["anchor_id"][0] and msg.range == rec["range"][0]


def test_stamps_and_quaternions():
    ns = rm.stamps_ns(np.array([0.0, 0.1, 1.999999999, 12.5]))
    assert ns.tolist() == [0, 100_000_000, 1_999_999_999, 12_500_000_000]
    rec = rm.empty_records(rm.IMU, 1, 4, "x")
    rm.set_stamps(rec, ns)
    assert rec["sec"].tolist() == [0, 0, 1, 12] and rec["nsec"][3] == 500_000_000
    yaw = np.array([0.0, 1.0, -3.0, np.pi])
    qz, qw = rm.yaw_quaternion(yaw)
    back = rm.quaternion_yaw(0 * qz, 0 * qz, qz, qw)
    assert np.allclose(np.angle(np.exp(1j * (back - yaw))), 0, atol=1e-12)


def test_link_colours_follow_figure_1():
    r, g, b, a = rm.link_rgba(0)
    assert g > r and g > b and a == 1.0  # LOS green
    r, g, b, _ = rm.link_rgba(2)
    assert b > r and b > g  # NLOS-hard blue
    r, g, b, _ = rm.link_rgba(3)
    assert r > g and r > b  # out of range red
