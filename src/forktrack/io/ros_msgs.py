"""ROS message definitions, type stores and columnar wire layouts for the paper's topics (§5).

Types (design.md §5; names as the ROS 1 originals, the ROS 2 names add ``/msg/``):

==========================================  ==========================  ==========================
topic (defaults, ``<id>`` = UWB tag id)      type                        forktrack stream
==========================================  ==========================  ==========================
``/gtec/gazebo/uwb/ranging/<id>``            gtec_msgs/Ranging           RangeStream (range in mm)
``/gtec/gazebo/uwb/anchors/<id>``            visualization_msgs/MarkerArray  Anchors + link states
``/gtec/gazebo/imu``                         sensor_msgs/Imu             ImuStream
``/gtec/gazebo/px4flow``                     mavros_msgs/OpticalFlowRad  FlowStream
``/gtec/gazebo/pos``                         geometry_msgs/PoseWithCovarianceStamped  Truth
``/gtec/kfpos``                              geometry_msgs/PoseWithCovarianceStamped  estimates
``/gtec/odom``                               nav_msgs/Odometry           OdomStream (io/ros_odom.py)
==========================================  ==========================  ==========================

gtec_msgs/Ranging is the paper's custom message (§5.2): ``int16 anchorId, int16 tagId, int32 range
[mm], int32 seq, float64 rss [dBm], float64 errorEstimation [m]``; it has no header, so its time is
the bag's record time. ROS 2 has no upstream port; forktrack registers a snake_case one
(``anchor_id, tag_id, range, seq, rss, error_estimation``) with the same field types and order.
mavros_msgs/OpticalFlowRad is not in the rosbags stores either and is registered from its text.
Everything else comes from the rosbags stores ``ROS1_NOETIC`` and ``ROS2_HUMBLE``.

**Columnar wire layouts.** Ranging, Imu, OpticalFlowRad and PoseWithCovarianceStamped have a fixed
layout once the header's ``frame_id`` length is known, so :func:`layout` gives a numpy structured
dtype for ROS 1 (packed, little endian) and for CDR (4-byte encapsulation header ``00 01 00 00``,
fields aligned to their size relative to byte 4). Whole topics are encoded with one ``tobytes`` and
decoded with one ``frombuffer`` per frame_id length: no per-message Python objects beyond the bytes
a bag stores. The tests check these layouts byte for byte against rosbags' serializers.
"""

from __future__ import annotations

import functools

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..streams import LINK_CLASS_COLOURS

RANGING = "gtec_msgs/msg/Ranging"
IMU = "sensor_msgs/msg/Imu"
FLOW = "mavros_msgs/msg/OpticalFlowRad"
POSE = "geometry_msgs/msg/PoseWithCovarianceStamped"
MARKERS = "visualization_msgs/msg/MarkerArray"
STRING = "std_msgs/msg/String"

#: gtec_msgs/msg/Ranging.msg as in the original ROS 1 package gtec_msgs (camelCase)
RANGING_MSG_ROS1 = """\
int16 anchorId
int16 tagId
int32 range
int32 seq
float64 rss
float64 errorEstimation
"""
#: the ROS 2 snake_case port (same field types and order)
RANGING_MSG_ROS2 = """\
int16 anchor_id
int16 tag_id
int32 range
int32 seq
float64 rss
float64 error_estimation
"""
#: mavros_msgs/msg/OpticalFlowRad.msg (mavros_msgs, identical in ROS 1 and ROS 2)
FLOW_MSG = """\
# OPTICAL_FLOW_RAD message data

std_msgs/Header header

uint32 integration_time_us
float32 integrated_x
float32 integrated_y
float32 integrated_xgyro
float32 integrated_ygyro
float32 integrated_zgyro
int16 temperature
uint8 quality
uint32 time_delta_distance_us
float32 distance
"""

#: default topics; ``{tag}`` is the UWB tag id
DEFAULT_TOPICS = {
    "uwb": "/gtec/gazebo/uwb/ranging/{tag}",
    "anchors": "/gtec/gazebo/uwb/anchors/{tag}",
    "imu": "/gtec/gazebo/imu",
    "flow": "/gtec/gazebo/px4flow",
    "truth": "/gtec/gazebo/pos",
    "estimate": "/gtec/kfpos",
    "meta": "/forktrack/meta",
    "odom": "/gtec/odom",
}
#: topic names of the later original code (gtec_toa), tried when the defaults are absent
ALT_TOPICS = {"uwb": ("/gtec/toa/ranging",), "anchors": ("/gtec/toa/anchors",)}
TOPIC_TYPES = {
    "uwb": RANGING,
    "anchors": MARKERS,
    "imu": IMU,
    "flow": FLOW,
    "truth": POSE,
    "estimate": POSE,
    "meta": STRING,
    "odom": "nav_msgs/msg/Odometry",
}
#: frame ids written by forktrack: world frame for poses and markers, body frame for the sensors
WORLD_FRAME = "world"
IMU_FRAME = "imu_link"
FLOW_FRAME = "px4flow"


@functools.cache
def typestore(ros: int) -> Typestore:
    """The rosbags type store for ROS 1 (``ros=1``, Noetic) or ROS 2 (``ros=2``, Humble) with
    gtec_msgs/Ranging and mavros_msgs/OpticalFlowRad registered."""
    if ros not in (1, 2):
        raise ValueError(f"ros must be 1 or 2, got {ros!r}")
    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    types = get_types_from_msg(RANGING_MSG_ROS1 if ros == 1 else RANGING_MSG_ROS2, RANGING)
    types.update(get_types_from_msg(FLOW_MSG, FLOW))
    ts.register(types)
    return ts


def md5sum(msgtype: str) -> str:
    """ROS 1 md5sum of a registered type (what a .bag connection record carries)."""
    return typestore(1).generate_msgdef(msgtype)[1]


def rihs01(msgtype: str) -> str:
    """ROS 2 type hash (``RIHS01_…``) of a registered type."""
    return typestore(2).hash_rihs01(msgtype)


def field_types(ts: Typestore, msgtype: str) -> tuple:
    """Nested tuple of a type's field types without field names: two definitions with the same
    shape serialize identically (so camelCase and snake_case Ranging are interchangeable)."""
    out = []
    for _, (kind, desc) in ts.fielddefs[msgtype][1]:
        out.append(_desc_shape(ts, kind, desc))
    return tuple(out)


def _desc_shape(ts: Typestore, kind, desc):
    if int(kind) == 2:  # NAME: a nested message
        return field_types(ts, desc)
    if int(kind) in (3, 4):  # ARRAY / SEQUENCE of (subdesc, length)
        sub, n = desc
        return (int(kind), _desc_shape(ts, *sub), n)
    return (int(kind), desc)


# --- columnar layouts -----------------------------------------------------------------------------
_F8 = "<f8"
#: fields after the header (name, numpy format[, shape]); ``None`` marks "no header" (Ranging)
_TAILS: dict[str, tuple[bool, list[tuple]]] = {
    RANGING: (
        False,
        [
            ("anchor_id", "<i2"),
            ("tag_id", "<i2"),
            ("range", "<i4"),
            ("seq", "<i4"),
            ("rss", _F8),
            ("error_estimation", _F8),
        ],
    ),
    IMU: (
        True,
        [
            ("qx", _F8),
            ("qy", _F8),
            ("qz", _F8),
            ("qw", _F8),
            ("orientation_covariance", _F8, 9),
            ("wx", _F8),
            ("wy", _F8),
            ("wz", _F8),
            ("angular_velocity_covariance", _F8, 9),
            ("ax", _F8),
            ("ay", _F8),
            ("az", _F8),
            ("linear_acceleration_covariance", _F8, 9),
        ],
    ),
    FLOW: (
        True,
        [
            ("integration_time_us", "<u4"),
            ("integrated_x", "<f4"),
            ("integrated_y", "<f4"),
            ("integrated_xgyro", "<f4"),
            ("integrated_ygyro", "<f4"),
            ("integrated_zgyro", "<f4"),
            ("temperature", "<i2"),
            ("quality", "u1"),
            ("time_delta_distance_us", "<u4"),
            ("distance", "<f4"),
        ],
    ),
    POSE: (
        True,
        [
            ("px", _F8),
            ("py", _F8),
            ("pz", _F8),
            ("qx", _F8),
            ("qy", _F8),
            ("qz", _F8),
            ("qw", _F8),
            ("covariance", _F8, 36),
        ],
    ),
}
COLUMNAR_TYPES = frozenset(_TAILS)
#: byte offset of the header's frame_id length (uint32) in ROS 1 and in CDR messages alike
FRAME_LEN_OFFSET = 12


@functools.cache
def layout(msgtype: str, ros: int, frame_len: int = 0) -> np.dtype:
    """Structured dtype of one serialized message: ROS 1 (``ros=1``) or CDR little endian
    (``ros=2``), for a header ``frame_id`` of ``frame_len`` bytes (ignored for Ranging).

    Header columns: ROS 1 ``seq, sec, nsec, frame_len, frame``; CDR ``encap, sec, nsec, frame_len,
    frame`` (the CDR string length counts its NUL). ``itemsize`` is the message size in bytes."""
    has_header, tail = _TAILS[msgtype]
    names, formats, offsets = [], [], []

    def add(name, fmt, off):
        names.append(name)
        formats.append(fmt)
        offsets.append(off)

    base = 0 if ros == 1 else 4
    if ros == 2:
        add("encap", ("u1", 4), 0)
    pos = base
    if has_header:
        if ros == 1:
            add("seq_header", "<u4", 0)
        add("sec", "<u4" if ros == 1 else "<i4", 4)
        add("nsec", "<u4", 8)
        add("frame_len", "<u4", 12)
        n = frame_len if ros == 1 else frame_len + 1
        if n:
            add("frame", f"S{n}", 16)
        pos = 16 + n
    for name, fmt, *shape in tail:
        size = np.dtype(fmt).itemsize
        if ros == 2:
            pos = base + -(-(pos - base) // size) * size
        add(name, (fmt, shape[0]) if shape else fmt, pos)
        pos += size * (shape[0] if shape else 1)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})


def empty_records(msgtype: str, ros: int, n: int, frame_id: str = "") -> np.ndarray:
    """``n`` zeroed records of :func:`layout` with the header's frame_id (and CDR encapsulation) set."""
    frame = frame_id.encode()
    rec = np.zeros(n, dtype=layout(msgtype, ros, len(frame)))
    if ros == 2:
        rec["encap"][:, 1] = 1  # CDR_LE
    if _TAILS[msgtype][0]:
        rec["frame_len"] = len(frame) + (ros == 2)
        if "frame" in rec.dtype.names:
            rec["frame"] = frame
    return rec


def stamps_ns(t_s: np.ndarray) -> np.ndarray:
    """Simulation times [s] as int64 nanoseconds (the bag's record time and header stamps)."""
    return np.round(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64)


def set_stamps(rec: np.ndarray, ns: np.ndarray) -> None:
    """Fill header ``sec`` / ``nsec`` from nanoseconds."""
    rec["sec"] = ns // 1_000_000_000
    rec["nsec"] = ns % 1_000_000_000


def record_stamps(rec: np.ndarray) -> np.ndarray:
    """Header stamps of decoded records as float seconds."""
    return rec["sec"].astype(np.float64) + rec["nsec"].astype(np.float64) * 1e-9


def yaw_quaternion(yaw_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(qz, qw) of a rotation by yaw about world z (qx = qy = 0)."""
    return np.sin(0.5 * yaw_rad), np.cos(0.5 * yaw_rad)


def quaternion_yaw(qx, qy, qz, qw) -> np.ndarray:
    """Yaw [rad] in (−π, π] of quaternions (ZYX convention)."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def link_rgba(link_class: int) -> tuple[float, float, float, float]:
    """Marker colour (r, g, b, a in 0…1) of a link class, as in the paper's Figure 1."""
    h = LINK_CLASS_COLOURS[int(link_class)].lstrip("#")
    return int(h[0:2], 16) / 255.0, int(h[2:4], 16) / 255.0, int(h[4:6], 16) / 255.0, 1.0
