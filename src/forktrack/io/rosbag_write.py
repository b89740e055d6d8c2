"""Write forktrack streams as a ROS 1 bag (``.bag``) or a ROS 2 MCAP bag (``.mcap`` or a directory).

Topics, types and units are those of :mod:`forktrack.io.ros_msgs` (the paper's Tables 1–4). Every
message's record time, and its header stamp where the type has a header, is the simulation time
[s] of the sample as ROS time (``t = 0`` is the start of the run, like Gazebo's sim time).

* Ranging (one per range): ``range`` = round(range_m · 1000) [mm], ``rss`` [dBm], ``seq`` the UWB
  cycle, ``tagId`` the tag, ``errorEstimation`` 0 (forktrack does not estimate it).
* Ranging ``anchorId`` and the marker ``id`` are the anchor's int16 number (the id itself for
  integer ids, else 0 … M−1 in natural order: :mod:`forktrack.anchor_ids`); the marker ``text``
  carries the string id, so a bag round trip keeps ids such as ``A3`` or ``0x1a2b``.
* MarkerArray (one per UWB cycle): a CYLINDER per anchor, ``id`` = anchor number, frame ``world``,
  position [m], coloured by that cycle's link state as the paper's Figure 1 (LOS green, NLOS-soft
  yellow, NLOS-hard blue, out of range red); without link states (real logs) anchors are grey and
  published once.
* Imu (frame ``imu_link``, body frame): linear_acceleration = specific force [m/s²], angular_velocity
  [rad/s], orientation = yaw quaternion; covariances 0 (unknown, as the ROS convention).
* OpticalFlowRad (frame ``px4flow``): the PX4 angular flows [rad] (sign convention in
  docs/conventions.md), ``integration_time_us``, ``distance`` [m], ``quality`` 0…255.
* std_msgs/String on ``/forktrack/meta`` (one message at t = 0): the run's meta.json (tag height,
  lever arms, channel profile), so ``forktrack locate run.bag`` needs no geometry options.
* PoseWithCovarianceStamped (frame ``world``): truth on ``/gtec/gazebo/pos`` (vehicle centre, z = 0,
  yaw), estimates on ``/gtec/kfpos`` (covariance xx, xy, yy [m²] set; z and rotations 1e6 = unknown).
* MarkerArray on ``/gtec/gazebo/building`` (one message at t = 0, latched): walls, racks and flow
  floor zones as CUBEs (:mod:`forktrack.io.ros_building`).

The bag is written to a temporary sibling and renamed into place: a failure leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from ..anchor_ids import is_int16_id, ros_anchor_numbers
from ..errors import DataError
from ..streams import Anchors, FlowStream, ImuStream, OdomStream, RangeStream, Truth
from . import ros_msgs as rm
from .ros_odom import encode_odom

UNKNOWN_COVARIANCE = 1e6  #: variance written for pose components forktrack does not estimate


@dataclass(frozen=True)
class PoseTrack:
    """A 2-D pose track to publish: stamps [s], position [m], yaw [rad], covariance [m²] or None."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    cov_xx: np.ndarray | None = None
    cov_xy: np.ndarray | None = None
    cov_yy: np.ndarray | None = None


@dataclass(frozen=True)
class BagContent:
    """What goes into a bag. ``link_t_s`` (N,) and ``link_class`` (N, M) are the UWB cycles' link
    states (columns in ``anchors`` order) for the coloured anchor markers."""

    anchors: Anchors
    tag_id: int = 0
    ranges: RangeStream | None = None
    imu: ImuStream | None = None
    flow: FlowStream | None = None
    odom: OdomStream | None = None  #: nav_msgs/Odometry on /gtec/odom (io/ros_odom.py)
    truth: PoseTrack | None = None
    estimate: PoseTrack | None = None
    link_t_s: np.ndarray | None = None
    link_class: np.ndarray | None = None
    meta: dict | None = None  #: run metadata, written as JSON on ``/forktrack/meta`` (std_msgs/String)
    #: the building's :class:`~forktrack.io.ros_building.Cube` markers, latched at t = 0
    building: tuple | list | None = None


def bag_version(path: str | Path, fmt: str | None = None) -> int:
    """ROS version of the bag at ``path``: ``fmt`` ``ros1``/``ros2`` if given, else by extension
    (``.bag`` → 1, ``.mcap`` → 2)."""
    if fmt is not None:
        if fmt not in ("ros1", "ros2"):
            raise DataError(f"unknown bag format {fmt!r}; expected ros1 or ros2", field="--bag-format")
        return 1 if fmt == "ros1" else 2
    suffix = Path(path).suffix
    if suffix in (".bag", ".mcap"):
        return 1 if suffix == ".bag" else 2
    raise DataError("cannot tell the bag format: name it .bag or .mcap, or give --bag-format", file=path)


def truth_track(truth: Truth) -> PoseTrack:
    return PoseTrack(truth.t_s, truth.x_m, truth.y_m, truth.yaw_rad)


# --- encoders: stream -> (stamps ns, serialized messages) ----------------------------------------
def _split(rec: np.ndarray) -> list[memoryview]:
    buf = memoryview(rec.tobytes())
    s = rec.dtype.itemsize
    return [buf[i * s : (i + 1) * s] for i in range(rec.shape[0])]


def anchor_number_map(anchors: Anchors) -> dict[str, int]:
    """Anchor id → its int16 Ranging.anchorId (:func:`forktrack.anchor_ids.ros_anchor_numbers`)."""
    numbers, _ = ros_anchor_numbers(anchors.anchor_id)
    return dict(zip(anchors.anchor_id.tolist(), numbers.tolist(), strict=True))


def _number_of(anchor_id: str, number: dict[str, int]) -> int:
    if anchor_id in number:
        return number[anchor_id]
    if is_int16_id(anchor_id):  # a range to an anchor without a marker keeps its integer id
        return int(anchor_id)
    raise DataError(f"range to anchor {anchor_id!r}, which is not among the anchors", field="anchor_id")


def encode_ranges(
    r: RangeStream, tag_id: int, ros: int, anchors: Anchors | None = None
) -> tuple[np.ndarray, list]:
    """Ranging messages; ``anchors`` gives the id → int16 numbering (ids themselves without it)."""
    rec = rm.empty_records(rm.RANGING, ros, len(r))
    if anchors is not None and len(anchors):
        number = anchor_number_map(anchors)
        unique, inverse = np.unique(r.anchor_id, return_inverse=True)
        rec["anchor_id"] = np.array([_number_of(i, number) for i in unique.tolist()], np.int64)[inverse]
    else:
        rec["anchor_id"] = ros_anchor_numbers(r.anchor_id)[0]
    rec["tag_id"] = tag_id
    rec["range"] = np.round(r.range_m * 1000.0)
    rec["seq"] = r.seq
    rec["rss"] = r.rss_dbm
    return rm.stamps_ns(r.t_s), _split(rec)


def encode_imu(s: ImuStream, ros: int) -> tuple[np.ndarray, list]:
    rec = rm.empty_records(rm.IMU, ros, len(s), rm.IMU_FRAME)
    ns = rm.stamps_ns(s.t_s)
    rm.set_stamps(rec, ns)
    rec["qz"], rec["qw"] = rm.yaw_quaternion(s.yaw_rad)
    for dst, src in (("ax", s.ax_mps2), ("ay", s.ay_mps2), ("az", s.az_mps2)):
        rec[dst] = src
    for dst, src in (("wx", s.wx_radps), ("wy", s.wy_radps), ("wz", s.wz_radps)):
        rec[dst] = src
    return ns, _split(rec)


def encode_flow(s: FlowStream, ros: int) -> tuple[np.ndarray, list]:
    rec = rm.empty_records(rm.FLOW, ros, len(s), rm.FLOW_FRAME)
    ns = rm.stamps_ns(s.t_s)
    rm.set_stamps(rec, ns)
    us = np.round(s.integration_time_s * 1e6)
    rec["integration_time_us"] = us
    rec["time_delta_distance_us"] = us
    for axis in ("x", "y", "xgyro", "ygyro", "zgyro"):
        rec[f"integrated_{axis}"] = getattr(s, f"integrated_{axis}_rad")
    rec["distance"] = s.distance_m
    rec["quality"] = np.clip(s.quality, 0, 255)
    return ns, _split(rec)


def encode_poses(p: PoseTrack, ros: int) -> tuple[np.ndarray, list]:
    rec = rm.empty_records(rm.POSE, ros, p.t_s.shape[0], rm.WORLD_FRAME)
    ns = rm.stamps_ns(p.t_s)
    rm.set_stamps(rec, ns)
    rec["px"], rec["py"] = p.x_m, p.y_m
    yaw = np.where(np.isfinite(p.yaw_rad), p.yaw_rad, 0.0)
    rec["qz"], rec["qw"] = rm.yaw_quaternion(yaw)
    if p.cov_xx is not None:
        cov = rec["covariance"]
        cov[:, [14, 21, 28, 35]] = UNKNOWN_COVARIANCE
        cov[:, 0], cov[:, 1], cov[:, 6], cov[:, 7] = p.cov_xx, p.cov_xy, p.cov_xy, p.cov_yy
    return ns, _split(rec)


def encode_markers(c: BagContent, ros: int) -> tuple[np.ndarray, list]:
    """One MarkerArray per UWB cycle (or one, grey, without link states); serialized by rosbags."""
    ts = rm.typestore(ros)
    T = ts.types
    a = c.anchors
    if c.link_t_s is not None and c.link_class is not None and len(c.link_t_s):
        times, classes = np.asarray(c.link_t_s, float), np.asarray(c.link_class)
    else:
        t0 = c.ranges.t_s[0] if c.ranges is not None and len(c.ranges) else 0.0
        times, classes = np.array([t0]), np.full((1, len(a)), -1)
    ns = rm.stamps_ns(times)
    numbers = anchor_number_map(a)
    colours = {k: T["std_msgs/msg/ColorRGBA"](*rm.link_rgba(k)) for k in range(4)}
    colours[-1] = T["std_msgs/msg/ColorRGBA"](0.6, 0.6, 0.6, 1.0)
    stamp = T["builtin_interfaces/msg/Time"]
    header = T["std_msgs/msg/Header"]
    marker = T["visualization_msgs/msg/Marker"]
    array = T[rm.MARKERS]
    poses = [
        T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](float(x), float(y), float(z)),
            T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
        )
        for x, y, z in a.positions()
    ]
    scale = T["geometry_msgs/msg/Vector3"](0.2, 0.2, 0.5)
    forever = T["builtin_interfaces/msg/Duration"](0, 0)
    extra = {}
    if ros == 2:
        extra = {
            "texture_resource": "",
            "uv_coordinates": [],
            "mesh_file": T["visualization_msgs/msg/MeshFile"]("", np.zeros(0, np.uint8)),
            "texture": T["sensor_msgs/msg/CompressedImage"](
                header(stamp(0, 0), ""), "", np.zeros(0, np.uint8)
            ),
        }
    hdr_kw = {} if ros == 2 else {"seq": 0}
    out = []
    serialize = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    for k in range(times.shape[0]):
        h = header(
            stamp=stamp(int(ns[k] // 1_000_000_000), int(ns[k] % 1_000_000_000)),
            frame_id=rm.WORLD_FRAME,
            **hdr_kw,
        )
        markers = [
            marker(
                header=h,
                ns="uwb_anchors",
                id=numbers[aid],
                type=3,
                action=0,
                pose=poses[j],
                scale=scale,
                color=colours[int(classes[k, j])],
                lifetime=forever,
                frame_locked=False,
                points=[],
                colors=[],
                text=aid,
                mesh_resource="",
                mesh_use_embedded_materials=False,
                **extra,
            )
            for j, aid in enumerate(a.anchor_id.tolist())
        ]
        out.append(serialize(array(markers=markers), rm.MARKERS))
    return ns, out


# --- writing --------------------------------------------------------------------------------------
def topic_name(kind: str, tag_id: int, topics: dict[str, str] | None = None) -> str:
    return (topics or {}).get(kind) or rm.DEFAULT_TOPICS[kind].format(tag=tag_id)


def encode_all(c: BagContent, ros: int, topics: dict[str, str] | None = None) -> list[tuple]:
    """(topic, msgtype, stamps_ns, messages) for every non-empty stream of ``c``."""
    parts = []
    if c.ranges is not None:
        parts.append(("uwb", *encode_ranges(c.ranges, c.tag_id, ros, c.anchors)))
    if len(c.anchors):
        parts.append(("anchors", *encode_markers(c, ros)))
    if c.imu is not None:
        parts.append(("imu", *encode_imu(c.imu, ros)))
    if c.flow is not None:
        parts.append(("flow", *encode_flow(c.flow, ros)))
    if c.odom is not None:
        parts.append(("odom", *encode_odom(c.odom, ros)))
    if c.truth is not None:
        parts.append(("truth", *encode_poses(c.truth, ros)))
    if c.estimate is not None:
        parts.append(("estimate", *encode_poses(c.estimate, ros)))
    if c.meta is not None:
        ts = rm.typestore(ros)
        text = json.dumps(c.meta, sort_keys=True, default=str)
        raw = (ts.serialize_ros1 if ros == 1 else ts.serialize_cdr)(ts.types[rm.STRING](text), rm.STRING)
        parts.append(("meta", np.zeros(1, np.int64), [raw]))
    out = [
        (topic_name(k, c.tag_id, topics), rm.TOPIC_TYPES[k], ns, msgs) for k, ns, msgs in parts if len(msgs)
    ]
    if c.building:
        from .ros_building import BUILDING_TOPIC, encode_building

        out.append((BUILDING_TOPIC, rm.MARKERS, *encode_building(list(c.building), ros)))
    return out


def write_bag(
    path: str | Path, content: BagContent, *, fmt: str | None = None, topics: dict[str, str] | None = None
) -> dict[str, int]:
    """Write ``content`` to ``path`` atomically; returns message counts by topic.

    ``.bag`` (or ``fmt="ros1"``): a ROS 1 bag. ``.mcap``: a single ROS 2 MCAP file (what Foxglove
    and ``ros2 bag play`` open). Any other name with ``fmt="ros2"``: a rosbag2 directory
    (``metadata.yaml`` + MCAP). Messages are written in time order (ties: topic order)."""
    path = Path(path)
    ros = bag_version(path, fmt)
    parts = encode_all(content, ros, topics)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        if ros == 1:
            tmp = tmpdir / path.name
            _write(Writer1(tmp), parts, ros)
        else:
            tmp = tmpdir / "bag"
            _write(Writer2(tmp, version=9, storage_plugin=StoragePlugin.MCAP), parts, ros)
            if path.suffix == ".mcap":
                tmp = tmp / "bag.mcap"
        if path.is_dir() and not tmp.is_dir():
            raise DataError("is a directory, not overwriting it with a bag file", file=path)
        if tmp.is_dir() and path.exists():
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(tmpdir)
    return {topic: len(msgs) for topic, _, _, msgs in parts}


def _write(writer, parts: list[tuple], ros: int) -> None:
    ts = rm.typestore(ros)
    writer.open()
    try:
        conns = [
            writer.add_connection(topic, msgtype, typestore=ts, **_connection_options(topic, ros))
            for topic, msgtype, _, _ in parts
        ]
        if not parts:
            return
        ns = np.concatenate([p[2] for p in parts])
        which = np.concatenate([np.full(len(p[3]), i) for i, p in enumerate(parts)])
        index = np.concatenate([np.arange(len(p[3])) for p in parts])
        for k in np.lexsort((which, ns)).tolist():
            i = int(which[k])
            writer.write(conns[i], int(ns[k]), parts[i][3][int(index[k])])
    finally:
        writer.close()


def _connection_options(topic: str, ros: int) -> dict:
    """Latched (ROS 1) / transient-local (ROS 2) for the building topic, defaults otherwise."""
    from .ros_building import BUILDING_TOPIC, latched_connection_options

    return latched_connection_options(ros) if topic == BUILDING_TOPIC else {}


def content_of_inputs(inputs, estimate=None) -> BagContent:
    """A locator's inputs (:class:`~forktrack.io.run_dir.RunInputs`) plus an optional
    :class:`~forktrack.estimation.Estimate` as bag content, stamped back in the source's time
    (``meta["time_origin_ns"]`` added); meta travels on ``/forktrack/meta``."""
    meta = dict(inputs.meta)
    origin = int(meta.get("time_origin_ns", 0) or 0) * 1e-9

    def shift(s):
        return None if s is None else s if origin == 0 else dataclasses.replace(s, t_s=s.t_s + origin)

    est = None
    if estimate is not None:
        est = PoseTrack(
            estimate.t_s + origin,
            estimate.x_m,
            estimate.y_m,
            estimate.yaw_rad,
            estimate.cov_xx,
            estimate.cov_xy,
            estimate.cov_yy,
        )
    truth = truth_track(shift(inputs.truth)) if inputs.truth is not None else None
    tag = meta.get("tag_id", 0)
    return BagContent(
        anchors=inputs.anchors,
        tag_id=int(tag) if isinstance(tag, int) else 0,
        ranges=shift(inputs.ranges),
        imu=shift(inputs.imu),
        flow=shift(inputs.flow),
        truth=truth,
        estimate=est,
        meta={k: v for k, v in meta.items() if k not in ("time_origin_ns", "source", "topics")},
    )
