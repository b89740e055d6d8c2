"""Wheel odometry in bags: nav_msgs/Odometry on ``/gtec/odom`` ↔ :class:`~forktrack.streams.OdomStream`.

Mapping (REP 103 / nav_msgs conventions): ``twist.twist.linear.x`` = speed along the truck's
heading [m/s] (body frame ``base_link``, the ``child_frame_id``), ``twist.twist.angular.z`` = yaw
rate [rad/s], counter-clockwise positive; header frame ``odom``; the header stamp is the sample
time. The pose is left zero with covariance −1 on the diagonal (unknown, as REP 105 allows for a
twist-only source). A NaN component (a truck that gives speed only) travels as NaN.

nav_msgs/Odometry carries two strings (frame ids), so it is serialized and decoded message by
message with the rosbags type store rather than through a columnar layout; odometry rates
(≤ 100 Hz) keep that cheap.
"""

from __future__ import annotations

import numpy as np

from ..streams import OdomStream
from . import ros_msgs as rm

ODOM = "nav_msgs/msg/Odometry"
ODOM_TOPIC = "/gtec/odom"
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"


def encode_odom(s: OdomStream, ros: int) -> tuple[np.ndarray, list]:
    """(stamps ns, serialized nav_msgs/Odometry messages) of an odometry stream."""
    ts = rm.typestore(ros)
    T = ts.types
    serialize = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    ns = rm.stamps_ns(s.t_s)
    unknown = np.zeros(36)
    unknown[::7] = -1.0
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](0.0, 0.0, 0.0), T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        ),
        unknown,
    )
    vec = T["geometry_msgs/msg/Vector3"]
    hdr_kw = {} if ros == 2 else {"seq": 0}
    out = []
    for k in range(len(s)):
        stamp = T["builtin_interfaces/msg/Time"](int(ns[k] // 1_000_000_000), int(ns[k] % 1_000_000_000))
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            T["geometry_msgs/msg/Twist"](
                vec(float(s.speed_mps[k]), 0.0, 0.0), vec(0.0, 0.0, float(s.yaw_rate_radps[k]))
            ),
            np.zeros(36),
        )
        msg = T[ODOM](
            T["std_msgs/msg/Header"](stamp=stamp, frame_id=ODOM_FRAME, **hdr_kw), BASE_FRAME, pose, twist
        )
        out.append(serialize(msg, ODOM))
    return ns, out


def decode_odom(msgs: list, t_s: np.ndarray) -> OdomStream:
    """OdomStream (time-sorted) from deserialized nav_msgs/Odometry messages stamped ``t_s`` [s]."""
    speed = np.array([m.twist.twist.linear.x for m in msgs], dtype=float)
    yaw = np.array([m.twist.twist.angular.z for m in msgs], dtype=float)
    o = np.argsort(t_s, kind="stable")
    return OdomStream(t_s=np.asarray(t_s, float)[o], speed_mps=speed[o], yaw_rate_radps=yaw[o])


def header_ns(msgs: list) -> np.ndarray:
    return np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in msgs], np.int64)
