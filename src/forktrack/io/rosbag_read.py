"""Read a ROS 1 bag, a ROS 2 MCAP file or a rosbag2 directory into the locator's inputs (RunInputs).

Topics (defaults in :mod:`forktrack.io.ros_msgs`, each overridable with ``topics={"uwb": ...}``):
ranges (gtec_msgs/Ranging; ``/gtec/gazebo/uwb/ranging/<tag>``, else the original code's
``/gtec/toa/ranging``, else the only Ranging topic), anchors (MarkerArray, marker id =
Ranging.anchorId, marker text = the string anchor id, position [m]; or given as :class:`Anchors`,
numbered by :func:`forktrack.anchor_ids.ros_anchor_numbers`), IMU, flow and truth (optional;
absent → None). Ranging
has no header: its time is the record time; the other types use their header stamps. Times become
float seconds from the bag's start when the bag carries wall-clock time (stamps beyond one day);
simulation-time bags (forktrack's, Gazebo's) keep their stamps. ``meta["time_origin_ns"]`` is the
offset subtracted.

Decoding is columnar (:func:`forktrack.io.ros_msgs.layout`): one ``numpy.frombuffer`` per topic and
frame_id length. Any problem — unreadable, truncated or corrupt bag, a missing topic, an unexpected
type or definition, anchors without a marker — raises a one-line :class:`DataError` naming the file
and topic.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from ..anchor_ids import as_id_array, canonical_id, ros_anchor_numbers
from ..errors import DataError
from ..streams import Anchors, FlowStream, ImuStream, RangeStream, Truth
from . import ros_msgs as rm
from .csv_table import UNKNOWN_LINK_CLASS
from .log_report import LogReport
from .ros_odom import ODOM, decode_odom, header_ns
from .run_dir import RunInputs

KINDS = ("uwb", "anchors", "imu", "flow", "truth", "meta", "odom")
WALL_CLOCK_NS = 86_400 * 10**9  #: stamps beyond one day are wall-clock time, re-based to the start
_UWB_TOPIC = re.compile(r"^/gtec/gazebo/uwb/ranging/(\d+)$")


def _pick(kind: str, by_topic: dict, topics: dict, tag_id: int | None, path: Path) -> str | None:
    """The topic to read for ``kind``: the override, the defaults, else the only topic of its type."""
    if topics.get(kind):
        if topics[kind] not in by_topic:
            raise DataError(
                f"topic not in the bag (it has {', '.join(sorted(by_topic))})", file=path, field=topics[kind]
            )
        return topics[kind]
    if kind in ("uwb", "anchors"):
        tags = sorted(int(m.group(1)) for t in by_topic if (m := _UWB_TOPIC.match(t)))
        if tag_id is None and len(tags) > 1:
            raise DataError(f"ranges of several tags {tags}: choose one with --topic uwb=...", file=path)
        tag = tag_id if tag_id is not None else (tags[0] if tags else 0)
        names = [rm.DEFAULT_TOPICS[kind].format(tag=tag), *rm.ALT_TOPICS[kind]]
    else:
        names = [rm.DEFAULT_TOPICS[kind]]
    for name in names:
        if name in by_topic:
            return name
    if kind in ("uwb", "anchors", "imu", "flow"):
        typed = [t for t, c in by_topic.items() if c.msgtype == rm.TOPIC_TYPES[kind]]
        if len(typed) == 1:
            return typed[0]
    return None


def _check_type(reader: AnyReader, conn, kind: str, path: Path) -> None:
    want = rm.TOPIC_TYPES[kind]
    if conn.msgtype != want:
        raise DataError(f"unknown message type {conn.msgtype} (expected {want})", file=path, field=conn.topic)
    if want in rm.COLUMNAR_TYPES:
        ours = rm.field_types(rm.typestore(2 if reader.is2 else 1), want)
        if rm.field_types(reader.typestore, conn.msgtype) != ours:
            raise DataError(
                f"{conn.msgtype} definition differs from the standard one", file=path, field=conn.topic
            )


def decode(msgtype: str, ros: int, raws: list, topic: str = "") -> np.ndarray:
    """Decode serialized messages of a columnar type into one structured array (input order)."""
    n = len(raws)
    if n == 0:
        return np.zeros(0, rm.layout(msgtype, ros, 0))
    sizes = np.fromiter((len(r) for r in raws), np.int64, n)
    buf = np.frombuffer(b"".join(raws), np.uint8)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    if msgtype == rm.RANGING:
        flen = np.zeros(n, np.int64)
    else:
        if (sizes < 16).any():
            raise DataError(f"{msgtype}: message too short ({int(sizes.min())} bytes)", field=topic)
        at = starts[:, None] + rm.FRAME_LEN_OFFSET + np.arange(4)
        flen = buf[at].copy().view("<u4").ravel().astype(np.int64) - (ros == 2)
    if ros == 2 and (buf[starts + 1] != 1).any():
        raise DataError(f"{msgtype}: not little-endian CDR", field=topic)
    out = np.zeros(n, rm.layout(msgtype, ros, 0))
    for fl in np.unique(flen):
        if fl < 0 or fl > 4096:
            raise DataError(f"{msgtype}: corrupt header (frame_id length {fl})", field=topic)
        dt = rm.layout(msgtype, ros, int(fl))
        rows = np.flatnonzero(flen == fl)
        if (sizes[rows] != dt.itemsize).any():
            bad = int(sizes[rows][sizes[rows] != dt.itemsize][0])
            raise DataError(f"{msgtype}: message of {bad} bytes, expected {dt.itemsize}", field=topic)
        joined = buf if rows.size == n else b"".join([raws[i] for i in rows.tolist()])
        rec = np.frombuffer(joined, dt)
        for name in out.dtype.names:
            if name != "frame":
                out[name][rows] = rec[name]
    return out


def _stamps(rec: np.ndarray, record_ns: np.ndarray) -> np.ndarray:
    """Header stamps in ns; the record time where the header is unset (all zero)."""
    if "sec" not in rec.dtype.names:
        return record_ns
    ns = rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nsec"].astype(np.int64)
    return record_ns if (ns == 0).all() and (record_ns != 0).any() else ns


def read_bag(
    path: str | Path,
    *,
    topics: dict[str, str] | None = None,
    anchors: Anchors | None = None,
    tag_id: int | None = None,
) -> RunInputs:
    """Read ranges, anchors, IMU, flow and truth of one bag (see the module docstring)."""
    path = Path(path)
    topics = dict(topics or {})
    if unknown := set(topics) - set(KINDS):
        raise DataError(
            f"unknown stream {sorted(unknown)[0]!r}; expected one of {', '.join(KINDS)}", field="--topic"
        )
    if not path.exists():
        raise DataError("no such file", file=path)
    raw: dict[str, tuple[list, list]] = {}
    try:
        with AnyReader([path]) as reader:
            by_topic = {c.topic: c for c in reader.connections}
            chosen = {k: t for k in KINDS if (t := _pick(k, by_topic, topics, tag_id, path)) is not None}
            if anchors is not None:
                chosen.pop("anchors", None)
            if "uwb" not in chosen:
                raise DataError("no gtec_msgs/Ranging topic in the bag (give --topic uwb=...)", file=path)
            for kind, topic in chosen.items():
                _check_type(reader, by_topic[topic], kind, path)
                raw[kind] = ([], [])
            if "anchors" not in chosen and anchors is None:
                raise DataError("no anchors: no MarkerArray topic in the bag; give --anchors", file=path)
            kind_of = {t: k for k, t in chosen.items()}
            conns = [c for c in reader.connections if c.topic in kind_of]
            for conn, t_ns, data in reader.messages(connections=conns):
                lists = raw[kind_of[conn.topic]]
                lists[0].append(t_ns)
                lists[1].append(bytes(data))
            ros = 2 if reader.is2 else 1
            markers = [reader.deserialize(d, rm.MARKERS) for d in raw.pop("anchors", ([], []))[1]]
            meta_msgs = [reader.deserialize(d, rm.STRING).data for d in raw.pop("meta", ([], []))[1]]
            odom_t, odom_raw = raw.pop("odom", ([], []))
            odom_msgs = [reader.deserialize(d, ODOM) for d in odom_raw]
    except DataError as e:
        raise DataError(e.reason, file=path, field=e.field) from None
    except Exception as e:  # rosbags raises many types for truncated / corrupt files
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise DataError(f"cannot read bag: {reason}", file=path) from None
    inputs = _assemble(path, ros, raw, chosen, markers, meta_msgs, anchors)
    if not odom_msgs:
        return inputs
    ns = header_ns(odom_msgs)
    ns = np.where(ns == 0, np.asarray(odom_t, np.int64), ns) - inputs.meta["time_origin_ns"]
    odom = decode_odom(odom_msgs, ns * 1e-9)
    inputs.report.rows_read["odom"] = inputs.report.rows_kept["odom"] = len(odom)
    return dataclasses.replace(inputs, odom=odom)


def _assemble(path, ros, raw, chosen, markers, meta_msgs, anchors) -> RunInputs:
    report = LogReport()
    meta: dict = {}
    if meta_msgs:
        try:
            meta = json.loads(meta_msgs[0])
        except json.JSONDecodeError:
            report.notes.append(f"{chosen['meta']}: not JSON; ignored")
    recs, ns = {}, {}
    for kind, (t_ns, datas) in raw.items():
        try:
            recs[kind] = decode(rm.TOPIC_TYPES[kind], ros, datas, chosen[kind])
        except DataError as e:
            raise DataError(e.reason, file=path, field=chosen[kind]) from None
        ns[kind] = _stamps(recs[kind], np.asarray(t_ns, np.int64))
        report.rows_read["ranges" if kind == "uwb" else kind] = len(datas)
    if len(recs["uwb"]) == 0:
        raise DataError("no messages", file=path, field=chosen["uwb"])
    start = min(int(v.min()) for v in ns.values() if v.size)
    origin = start if start > WALL_CLOCK_NS else 0
    t = {k: (v - origin) * 1e-9 for k, v in ns.items()}
    names = None
    if anchors is None:
        anchors, names = anchors_from_markers(markers, path, chosen["anchors"])
    ranges = _ranges(recs["uwb"], t["uwb"], anchors, report, path, chosen, names)
    imu = _imu(recs["imu"], t["imu"]) if "imu" in recs and len(recs["imu"]) else None
    flow = _flow(recs["flow"], t["flow"]) if "flow" in recs and len(recs["flow"]) else None
    truth = _truth(recs["truth"], t["truth"]) if "truth" in recs and len(recs["truth"]) else None
    for kind, s in (("imu", imu), ("flow", flow), ("truth", truth)):
        if s is not None:
            report.rows_kept[kind] = len(s)
    meta = {**meta, "source": str(path), "time_origin_ns": origin, "topics": chosen}
    return RunInputs(anchors, ranges, imu, flow, truth, meta, report)


def anchors_from_markers(markers: list, path: Path, topic: str | None) -> tuple[Anchors, dict[int, str]]:
    """Anchor positions from MarkerArray messages, the last ADD wins, and the Ranging.anchorId →
    anchor id map: the id is the marker's ``text`` when set (forktrack writes the string id there),
    else the marker id (forktrack.anchor_ids)."""
    pos: dict[int, tuple[float, float, float]] = {}
    names: dict[int, str] = {}
    for array in markers:
        for m in array.markers:
            if m.action == 0:
                p = m.pose.position
                pos[int(m.id)] = (float(p.x), float(p.y), float(p.z))
                names[int(m.id)] = canonical_id(m.text) if str(m.text).strip() else str(int(m.id))
    if not pos:
        raise DataError("no anchor markers in the MarkerArray messages", file=path, field=topic)
    if len(set(names.values())) < len(names):
        raise DataError("two anchor markers carry the same id text", file=path, field=topic)
    numbers = sorted(pos)
    xyz = np.array([pos[i] for i in numbers], dtype=float)
    ids = [names[i] for i in numbers]
    return Anchors(as_id_array(ids), xyz[:, 0], xyz[:, 1], xyz[:, 2]), {i: names[i] for i in numbers}


def _ranges(rec, t_s, anchors: Anchors, report: LogReport, path: Path, chosen: dict, names) -> RangeStream:
    numbers = rec["anchor_id"].astype(np.int64)
    if names is None:  # anchors from --anchors: numbered by the documented rule
        nums, _ = ros_anchor_numbers(anchors.anchor_id)
        names = dict(zip(nums.tolist(), anchors.anchor_id.tolist(), strict=True))
    missing = sorted(set(np.unique(numbers).tolist()) - set(names))
    if missing:
        where = chosen.get("anchors", "--anchors")
        raise DataError(
            f"no position for anchor(s) {', '.join(map(str, missing))} seen in the ranges",
            file=path,
            field=where,
        )
    r = rec["range"].astype(float) / 1000.0
    keep = r > 0
    report.skip("ranges", "range <= 0", np.count_nonzero(~keep))
    order = np.lexsort((rec["seq"][keep], t_s[keep]))
    sel = np.flatnonzero(keep)[order]
    report.rows_kept["ranges"] = int(sel.size)
    if sel.size == 0:
        raise DataError("no usable ranges (all <= 0)", file=path, field=chosen["uwb"])
    unique, inverse = np.unique(numbers[sel], return_inverse=True)
    return RangeStream(
        t_s=t_s[sel],
        anchor_id=as_id_array([names[i] for i in unique.tolist()])[inverse] if sel.size else as_id_array([]),
        range_m=r[sel],
        rss_dbm=rec["rss"][sel].astype(float),
        seq=rec["seq"][sel].astype(np.int64),
        link_class=np.full(sel.size, UNKNOWN_LINK_CLASS, np.int64),
    )


def _imu(rec, t_s) -> ImuStream:
    o = np.argsort(t_s, kind="stable")
    q = [rec[k][o] for k in ("qx", "qy", "qz", "qw")]
    unset = (q[0] == 0) & (q[1] == 0) & (q[2] == 0) & (q[3] == 0)
    yaw = np.where(unset, np.nan, rm.quaternion_yaw(*q))
    cols = {f"{k}_mps2": rec[k][o] for k in ("ax", "ay", "az")} | {
        f"{k}_radps": rec[k][o] for k in ("wx", "wy", "wz")
    }
    return ImuStream(t_s=t_s[o], yaw_rad=yaw, **cols)


def _flow(rec, t_s) -> FlowStream:
    o = np.argsort(t_s, kind="stable")
    cols = {
        f"integrated_{a}_rad": rec[f"integrated_{a}"][o].astype(float)
        for a in ("x", "y", "xgyro", "ygyro", "zgyro")
    }
    return FlowStream(
        t_s=t_s[o],
        integration_time_s=rec["integration_time_us"][o] * 1e-6,
        distance_m=rec["distance"][o].astype(float),
        quality=rec["quality"][o].astype(np.int64),
        **cols,
    )


def _truth(rec, t_s) -> Truth:
    o = np.argsort(t_s, kind="stable")
    nan = np.full(o.size, np.nan)
    yaw = rm.quaternion_yaw(*(rec[k][o] for k in ("qx", "qy", "qz", "qw")))
    return Truth(
        t_s=t_s[o],
        x_m=rec["px"][o],
        y_m=rec["py"][o],
        yaw_rad=yaw,
        vx_mps=nan,
        vy_mps=nan,
        ax_mps2=nan,
        ay_mps2=nan,
        v_mps=nan,
        omega_radps=nan,
        alpha_radps2=nan,
    )
