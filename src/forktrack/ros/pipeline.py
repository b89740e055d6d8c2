"""The live node's processing, without rospy: raw ROS 1 message bytes in, posteriors out.

:class:`Pipeline` takes serialized messages (what ``rospy.AnyMsg`` delivers) of the paper's topics,
decodes them columnar with :func:`forktrack.io.rosbag_read.decode` (one ``frombuffer`` per drained
batch), and feeds an :class:`~forktrack.estimation.online.OnlineLocator` in stamp order:

* **stamps** [s]: IMU and flow use their header stamps; gtec_msgs/Ranging has no header, so a range
  is stamped with the ROS time at which it was received (``/clock`` time under ``use_sim_time``).
  A UWB cycle (consecutive ranges sharing ``seq``) is stamped with its last range, as
  run_locator does, and closes when a range of another ``seq`` arrives or ``cycle_timeout`` s
  after its last range;
* **reordering**: events wait in a heap keyed ``(stamp, sensor code, arrival)`` until the ROS time
  is ``latency`` s past their stamp, then go to the filter in that order (ties: UWB, IMU, flow).
  An event that comes later than that is refused and counted (``late``);
* **anchors**: from an anchors CSV, or from the MarkerArray (marker id = Ranging.anchorId, marker
  text = anchor id, position [m], world frame; the last ADD of an id wins), applied as soon as they
  arrive;
* **meta**: a forktrack bag's ``/forktrack/meta`` (meta.json) supplies the tag height, the flow
  lever arm and the channel profile when the options do not. The filter is built when the first
  event leaves the heap, so the meta published at t = 0 is in time.
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from forktrack.anchor_ids import as_id_array, canonical_id, ros_anchor_numbers
from forktrack.errors import DataError, ForktrackError
from forktrack.estimation.config import LocatorConfig, parse_config
from forktrack.estimation.online import OnlineLocator, Step
from forktrack.io import ros_msgs as rm
from forktrack.io.rosbag_read import decode
from forktrack.streams import Anchors

log = logging.getLogger("forktrack.ros")

#: kinds of input, their message types (ROS 1 names) and their sensor codes in the heap
INPUT_TYPES = {
    "uwb": "gtec_msgs/Ranging",
    "anchors": "visualization_msgs/MarkerArray",
    "imu": "sensor_msgs/Imu",
    "flow": "mavros_msgs/OpticalFlowRad",
    "meta": "std_msgs/String",
}
_MSGTYPE = {"uwb": rm.RANGING, "imu": rm.IMU, "flow": rm.FLOW}


@dataclass
class Settings:
    """Node options (CLI > ROS private params > the bag's meta > these defaults)."""

    config: str = "uwb"  #: locator configuration, robust ones included (parse_config)
    tag_id: int | None = None  #: keep only ranges of this tagId (None: all); also names the topics
    tag_z_m: float | None = None  #: UWB tag height z̄ [m] (None: meta, else LocatorConfig's 1.5)
    flow_lever_arm_m: tuple[float, float] | None = None  #: flow camera position, body frame [m]
    profile: str | None = None  #: channel profile for the range-bias correction (None: meta's)
    bias_correction: bool = True
    anchors_csv: str | None = None  #: anchor_id,x_m,y_m,z_m (instead of the MarkerArray)
    rate_hz: float = 10.0  #: publishing rate of /gtec/kfpos in ROS time (0: only every update)
    every_update: bool = False  #: publish after every filter update
    latency_s: float = 0.1  #: reorder delay: an event is processed when ROS time ≥ stamp + latency
    cycle_timeout_s: float = 0.05  #: a UWB cycle closes this long after its last range
    idle_flush_s: float = 1.0  #: wall seconds without input after which all buffered events go
    anchor_wait_s: float = 5.0  #: events wait this long (ROS time) for the first anchors
    frame_id: str = rm.WORLD_FRAME
    topics: dict[str, list[str]] = field(default_factory=dict)  #: kind → candidate topics
    locator_config: str | None = None  #: locator parameters YAML (docs/locator-config.md)

    def topic_candidates(self) -> dict[str, list[str]]:
        """Topics per input kind: an override, else the paper's name then the original's later one."""
        tag = self.tag_id if self.tag_id is not None else 0
        out = {}
        for kind in INPUT_TYPES:
            if kind in self.topics:
                out[kind] = list(self.topics[kind])
            elif kind in ("uwb", "anchors"):
                out[kind] = [rm.DEFAULT_TOPICS[kind].format(tag=tag), *rm.ALT_TOPICS[kind]]
            else:
                out[kind] = [rm.DEFAULT_TOPICS[kind]]
        if self.anchors_csv:
            out.pop("anchors")
        sensors = parse_config(self.config)[0]
        for kind in ("imu", "flow"):
            if kind not in sensors:
                out.pop(kind)
        return out

    def validate(self) -> None:
        try:
            sensors, strategy = parse_config(self.config)
        except ForktrackError as exc:
            raise ForktrackError(exc.reason, field="--config") from None
        if strategy is not None and strategy.evidence_required:
            raise ForktrackError(f"{self.config!r} needs per-range NLOS evidence", field="--config")
        if "odom" in sensors:
            raise ForktrackError("the live node has no odometry input yet", field="--config")
        for name in ("latency_s", "cycle_timeout_s", "rate_hz", "idle_flush_s", "anchor_wait_s"):
            if not getattr(self, name) >= 0:
                raise ForktrackError(f"must be >= 0, got {getattr(self, name)}", field=name)
        if self.rate_hz == 0 and not self.every_update:
            raise ForktrackError("rate 0 needs --every-update (nothing would be published)", field="--rate")


class Pipeline:
    """Decoding, cycle assembly, reordering and the online filter (single-threaded use)."""

    def __init__(self, settings: Settings, on_estimate=None, logger: logging.Logger | None = None) -> None:
        settings.validate()
        self.log = logger or log
        self.s = settings
        self.on_estimate = on_estimate  #: called (t, x, P) after each update if every_update
        self.meta: dict = {}
        self.markers: dict[int, tuple[float, float, float]] = {}
        self.names: dict[int, str] = {}  #: Ranging.anchorId → anchor id (forktrack.anchor_ids)
        self.anchors: Anchors | None = None
        if settings.anchors_csv:
            from forktrack.io.log_readers import read_anchors_csv

            self.anchors = read_anchors_csv(settings.anchors_csv)
            numbers, _ = ros_anchor_numbers(self.anchors.anchor_id)
            self.names = dict(zip(numbers.tolist(), self.anchors.anchor_id.tolist(), strict=True))
        self.profile = None  #: the --profile ChannelProfile (loaded now: a bad name fails at start)
        if settings.bias_correction and settings.profile:
            from forktrack.channel import get_profile

            self.profile = get_profile(settings.profile)
        self.locator_section = None  #: the validated --locator-config (loaded now: a bad file fails at start)
        if settings.locator_config:
            from forktrack.locator_config import load_locator_file

            self.locator_section = load_locator_file(settings.locator_config)
            if getattr(self.locator_section, "estimate_anchor_offsets", False):
                self._check_anchor_offsets()
        self.loc: OnlineLocator | None = None
        self.heap: list[tuple] = []
        self._n = 0  # arrival counter (heap tie-break)
        self._cycle: tuple[int, list, list] | None = None  # (seq, anchor ids, ranges [m])
        self._cycle_t = -math.inf
        self._last_now = -math.inf
        self.new_estimate = False  #: a posterior not yet published
        self.dropped: dict[str, int] = {"other_tag": 0, "decode_error": 0, "late": 0, "time_jumps": 0}

    # --- inputs ---------------------------------------------------------------------------------------
    def _decode(self, kind: str, raws: list[bytes]) -> np.ndarray | None:
        try:
            return decode(_MSGTYPE[kind], 1, raws)
        except DataError:
            good = []
            for raw in raws:
                try:
                    decode(_MSGTYPE[kind], 1, [raw])
                    good.append(raw)
                except DataError as e:
                    self.dropped["decode_error"] += 1
                    self.log.error("%s: %s (message dropped)", kind, e.reason)
            return decode(_MSGTYPE[kind], 1, good) if good else None

    def _push(self, t: float, code: int, payload) -> None:
        self._n += 1
        heapq.heappush(self.heap, (t, code, self._n, payload))

    def add_ranging(self, recv_t: list[float], raws: list[bytes]) -> None:
        """Ranging messages with their receive times [s] (ROS time), in arrival order."""
        rec = self._decode("uwb", raws) if raws else None
        if rec is None:
            return
        keep = np.ones(len(rec), bool) if self.s.tag_id is None else rec["tag_id"] == self.s.tag_id
        self.dropped["other_tag"] += int(np.count_nonzero(~keep))
        for t, aid, mm, seq, ok in zip(
            recv_t,
            rec["anchor_id"].tolist(),
            rec["range"].tolist(),
            rec["seq"].tolist(),
            keep.tolist(),
            strict=True,
        ):
            if not ok:
                continue
            if self._cycle is not None and self._cycle[0] != seq:
                self._close_cycle()
            if self._cycle is None:
                self._cycle = (seq, [], [])
            self._cycle[1].append(aid)
            self._cycle[2].append(mm * 1e-3)
            self._cycle_t = t

    def _close_cycle(self) -> None:
        _, ids, r = self._cycle
        names = as_id_array([self.names.get(i, str(i)) for i in ids])
        self._push(self._cycle_t, 0, (names, np.array(r, float)))
        self._cycle = None

    def add_imu(self, raws: list[bytes]) -> None:
        rec = self._decode("imu", raws) if raws else None
        if rec is None:
            return
        t = _stamps_s(rec)
        q = [rec[k] for k in ("qx", "qy", "qz", "qw")]
        unset = (q[0] == 0) & (q[1] == 0) & (q[2] == 0) & (q[3] == 0)
        yaw = np.where(unset, np.nan, rm.quaternion_yaw(*q))
        for row in zip(
            t.tolist(), rec["ax"].tolist(), rec["ay"].tolist(), yaw.tolist(), rec["wz"].tolist(), strict=True
        ):
            self._push(row[0], 1, row[1:])

    def add_flow(self, raws: list[bytes]) -> None:
        rec = self._decode("flow", raws) if raws else None
        if rec is None:
            return
        cols = [_stamps_s(rec)] + [
            rec[k].astype(float) for k in ("integrated_x", "integrated_y", "integrated_zgyro", "distance")
        ]
        cols += [rec["integration_time_us"] * 1e-6, rec["quality"].astype(np.int64)]
        for row in zip(*(c.tolist() for c in cols), strict=True):
            self._push(row[0], 2, row[1:])

    def add_markers(self, raw: bytes) -> None:
        """A MarkerArray: marker id = Ranging.anchorId, text = the anchor id; position [m], world frame;
        the last ADD wins."""
        try:
            arr = rm.typestore(1).deserialize_ros1(raw, rm.MARKERS)
        except Exception as e:  # rosbags raises several types on bad bytes
            self.dropped["decode_error"] += 1
            self.log.error("anchors: undecodable MarkerArray (%s)", type(e).__name__)
            return
        changed = False
        for m in arr.markers:
            if m.action == 0:
                p = (float(m.pose.position.x), float(m.pose.position.y), float(m.pose.position.z))
                changed |= self.markers.get(int(m.id)) != p
                self.markers[int(m.id)] = p
                self.names[int(m.id)] = canonical_id(m.text) if str(m.text).strip() else str(int(m.id))
        if changed:
            ids = sorted(self.markers)
            xyz = np.array([self.markers[i] for i in ids], float)
            self.anchors = Anchors(as_id_array([self.names[i] for i in ids]), xyz[:, 0], xyz[:, 1], xyz[:, 2])
            if self.loc is not None:
                self.loc.set_anchors(self.anchors)
            self.log.info("anchors: %d from markers", len(ids))

    def add_meta(self, raw: bytes) -> None:
        try:
            self.meta = json.loads(rm.typestore(1).deserialize_ros1(raw, rm.STRING).data)
        except Exception:
            self.log.warning("meta: not a JSON std_msgs/String; ignored")

    def _check_anchor_offsets(self) -> None:
        """The anchor offsets (docs/anchor-offsets.md) need a fixed anchor list: refused at start,
        not at the first range."""
        if not self.s.anchors_csv:
            reason = ("estimate_anchor_offsets needs a fixed anchor list (one state per anchor): give "
                      "--anchors; the MarkerArray's list can change while the node runs")  # fmt: skip
            raise ForktrackError(reason, field="--locator-config")

    # --- processing -----------------------------------------------------------------------------------
    def make_locator(self) -> OnlineLocator:
        """The online locator for the anchors, meta and options known now (docs/locator-config.md)."""
        from forktrack.locator_config import apply_section, defaults_for_log, with_geometry

        s, meta = self.s, self.meta
        section = self.locator_section
        tag_z = s.tag_z_m if s.tag_z_m is not None else meta.get("tag_z_m")
        if tag_z is None and (section is None or "tag_z_m" not in section.model_fields_set):
            self.log.warning("no tag height (--tag-z, /forktrack/meta or --locator-config): using z = %.2f m",
                             LocatorConfig().tag_z_m)  # fmt: skip
        meta_geometry = {"tag_z_m": meta.get("tag_z_m"), "flow_lever_arm_m": meta.get("flow_lever_arm_m")}
        cli = {"tag_z_m": s.tag_z_m, "flow_lever_arm_m": s.flow_lever_arm_m}
        # precedence: defaults (locator_config.defaults_for_log) < /forktrack/meta < --locator-config
        # < --tag-z / --flow-lever-arm
        cfg = with_geometry(dataclasses.replace(defaults_for_log(meta), unknown_anchor="skip"),
                            {k: float(v) if k == "tag_z_m" else tuple(float(a) for a in v)
                             for k, v in meta_geometry.items() if v is not None})  # fmt: skip
        cfg = apply_section(cfg, section)
        cfg = with_geometry(cfg, {k: v for k, v in cli.items() if v is not None})
        prof = self.profile
        if prof is None and s.bias_correction and meta.get("profile"):
            from forktrack.channel import get_profile

            prof = get_profile(meta["profile"])
        empty = Anchors(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))
        self.log.info(
            "locator %s: tag z %.3f m, flow lever arm (%.3f, %.3f) m, bias correction %s",
            s.config,
            cfg.tag_z_m,
            *cfg.flow_lever_arm_m,
            prof.name if prof is not None else "off",
        )
        return OnlineLocator(self.anchors or empty, s.config, cfg, profile=prof)

    def process(self, now: float, flush: bool = False) -> int:
        """Close a timed-out cycle and run every event with stamp ≤ ``now − latency`` (all with
        ``flush``); ``now`` [s] is the ROS time. Returns the number of filter updates."""
        if now < self._last_now - 1.0:
            self.reset(f"ROS time jumped back {self._last_now - now:.1f} s")
        self._last_now = now
        if self._cycle is not None and (flush or now - self._cycle_t >= self.s.cycle_timeout_s):
            self._close_cycle()
        horizon = math.inf if flush else now - self.s.latency_s
        if self.anchors is None:  # hold events until the first anchors arrive (MarkerArray)
            horizon = min(horizon, now - self.s.anchor_wait_s)
        n = 0
        while self.heap and self.heap[0][0] <= horizon:
            t, code, _, payload = heapq.heappop(self.heap)
            if self.loc is None:
                self.loc = self.make_locator()
            loc = self.loc
            if code == 0:
                step = loc.add_cycle(t, *payload)
            elif code == 1:
                step = loc.add_imu(t, *payload)
            else:
                step = loc.add_flow(t, *payload)
            if step == Step.LATE:
                self.dropped["late"] += 1
            elif step != Step.SKIPPED:
                n += 1
                self.new_estimate = True
                if step == Step.INIT:
                    self.log.info("initialised at t = %.3f s: (%.2f, %.2f) m", t, loc.x[0], loc.x[1])
                if self.s.every_update and self.on_estimate is not None:
                    self.on_estimate(loc.t, loc.x, loc.P)
        return n

    def reset(self, why: str) -> None:
        self.log.warning("%s: filter reset", why)
        self.dropped["time_jumps"] += 1
        self.heap.clear()
        self._cycle = None
        if self.loc is not None:
            self.loc.reset()

    def summary(self) -> dict:
        return {"dropped": dict(self.dropped), **({"counts": self.loc.counts} if self.loc else {})}


def _stamps_s(rec: np.ndarray) -> np.ndarray:
    """Header stamps [s] (as run_locator's bag reader: integer ns × 1e-9)."""
    return (rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nsec"].astype(np.int64)) * 1e-9


def warm_up(config: str, bias_correction: bool = True) -> None:
    """Compile (or load from numba's cache) the filter kernels, and the bias correction's
    inversion unless it is off, before the first message (a first call costs seconds)."""
    a = Anchors(
        np.array([1, 2, 3, 4]), np.array([0.0, 10, 10, 0]), np.array([0.0, 0, 10, 10]), np.full(4, 3.0)
    )
    prof = None
    if bias_correction:
        from forktrack.channel import get_profile

        prof = get_profile()
    loc = OnlineLocator(a, config, LocatorConfig(unknown_anchor="skip"), profile=prof)
    ids = a.anchor_id
    for k, t in enumerate((0.0, 0.1)):
        d = np.hypot(np.hypot(5.0 - a.x_m, 5.0 - a.y_m), 1.5 - a.z_m) + 0.01 * k
        loc.add_cycle(t, ids, d)
    loc.add_imu(0.15, 0.0, 0.0, 0.0, 0.0)
    loc.add_flow(0.2, 0.0, 0.0, 0.0, 0.5, 0.05, 200)
