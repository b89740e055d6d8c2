"""``kfpos`` — the live ROS 1 locator node, a drop-in for the original gtec kfpos node (paper §5).

Subscribes (``rospy.AnyMsg``; decoded by forktrack, so gtec_msgs and mavros_msgs need not be
installed) the paper's input topics, Tables 1–4 (``<tag>`` = ``--tag-id``, default 0):

==========================================  ==================================  =====================
topic (first one that delivers wins)        type                                use
==========================================  ==================================  =====================
``/gtec/gazebo/uwb/ranging/<tag>``,         gtec_msgs/Ranging                   ranges [mm], cycles
``/gtec/toa/ranging``                                                           by ``seq``
``/gtec/gazebo/uwb/anchors/<tag>``,         visualization_msgs/MarkerArray      anchors (or
``/gtec/toa/anchors``                                                           ``--anchors`` CSV)
``/gtec/gazebo/imu``                        sensor_msgs/Imu                     configs with imu
``/gtec/gazebo/px4flow``                    mavros_msgs/OpticalFlowRad          configs with flow
``/forktrack/meta``                         std_msgs/String                     tag height, lever arm,
                                                                                profile (optional)
==========================================  ==================================  =====================

and publishes ``/gtec/kfpos`` geometry_msgs/PoseWithCovarianceStamped (frame ``world``; position
[m] with z = 0, yaw quaternion; covariance [m², rad²]: xx, xy, yx, yy at 0, 1, 6, 7, yaw at 35, z
and roll/pitch 1e6 = not estimated) at ``--rate`` Hz of ROS time when there is a new posterior,
and/or after every update (``--every-update``). The header stamp is the posterior's time, the stamp
of the last batch processed (no extrapolation to "now").

Processing: :class:`forktrack.ros.pipeline.Pipeline` (stamps, reordering, cycles) and
:class:`forktrack.estimation.online.OnlineLocator` (run_locator's IEKF, batch by batch). For a
bag, play it with ``rosbag play --clock`` and ``use_sim_time`` true (Ranging has no header: its
stamp is the ROS time of arrival; ``--hz 1000`` on ``rosbag play`` keeps ``/clock`` fine-grained).

Options (each also a private ROS param, ``~name`` with ``_`` for ``-``; the command line wins):
``--config``, ``--tag-id``, ``--tag-z``, ``--flow-lever-arm X Y``, ``--profile``,
``--no-bias-correction``, ``--anchors``, ``--rate``, ``--every-update``, ``--latency``,
``--cycle-timeout``, ``--frame-id``, ``--topic KIND=NAME`` (uwb, anchors, imu, flow, meta,
estimate; param ``~topics/KIND``). ROS remappings (``/gtec/gazebo/imu:=/my/imu``, ``__name:=…``)
work as for any rospy node. Run: ``python -m forktrack.ros.node --config uwb+imu+flow``.
"""

from __future__ import annotations

import argparse
import collections
import logging
import signal
import sys
import threading
import time

from forktrack.errors import ForktrackError
from forktrack.estimation.config import SENSOR_CONFIGS
from forktrack.io import ros_msgs as rm
from forktrack.ros.pipeline import INPUT_TYPES, Pipeline, Settings, warm_up

NODE_NAME = "kfpos"
TOPIC_KINDS = (*INPUT_TYPES, "estimate")
#: option dest → Settings field (params use the option name with "_")
_FIELDS = {
    "config": "config",
    "tag_id": "tag_id",
    "tag_z": "tag_z_m",
    "flow_lever_arm": "flow_lever_arm_m",
    "profile": "profile",
    "anchors": "anchors_csv",
    "rate": "rate_hz",
    "every_update": "every_update",
    "latency": "latency_s",
    "cycle_timeout": "cycle_timeout_s",
    "idle_flush": "idle_flush_s",
    "anchor_wait": "anchor_wait_s",
    "frame_id": "frame_id",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="forktrack ros-node",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config",
        help="locator configuration (default uwb): "
        f"{', '.join(c for c in SENSOR_CONFIGS if 'odom' not in c)}, "
        "each optionally +<strategy> (e.g. uwb+imu+flow+nlos)",
    )
    p.add_argument("--tag-id", type=int, help="UWB tag id: topic names, and only its ranges are used")
    p.add_argument("--tag-z", type=float, help="tag height z̄ [m] (default: /forktrack/meta, else 1.5)")
    p.add_argument("--flow-lever-arm", type=float, nargs=2, metavar=("X", "Y"), help="flow camera, body [m]")
    p.add_argument("--profile", help="channel profile for the range-bias correction (default: meta's)")
    p.add_argument("--no-bias-correction", dest="bias_correction", action="store_false", default=None)
    p.add_argument("--anchors", help="anchors CSV anchor_id,x_m,y_m,z_m instead of the MarkerArray")
    p.add_argument("--rate", type=float, help="publishing rate [Hz] of ROS time (default 10; 0 = off)")
    p.add_argument("--every-update", action="store_true", default=None, help="publish after every update")
    p.add_argument("--latency", type=float, help="reorder delay [s] (default 0.1)")
    p.add_argument("--cycle-timeout", type=float, help="UWB cycle closes after [s] (default 0.05)")
    p.add_argument("--idle-flush", type=float, help="process all after [s] wall without input (default 1)")
    p.add_argument("--anchor-wait", type=float, help="events wait [s] for the first anchors (default 5)")
    p.add_argument("--frame-id", help="frame of the published pose (default world)")
    p.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="KIND=NAME",
        help=f"topic override; KIND one of {', '.join(TOPIC_KINDS)}",
    )
    return p


def settings_from(args: argparse.Namespace, params: dict) -> tuple[Settings, str]:
    """Settings and the output topic from parsed options and private params (options win)."""
    s = Settings()
    for dest, name in _FIELDS.items():
        value = getattr(args, dest)
        if value is None:
            value = params.get(dest)
        if value is not None:
            setattr(s, name, tuple(float(v) for v in value) if dest == "flow_lever_arm" else value)
    if args.bias_correction is not None:
        s.bias_correction = args.bias_correction
    elif "bias_correction" in params:
        s.bias_correction = bool(params["bias_correction"])
    topics = {k: str(v) for k, v in (params.get("topics") or {}).items()}
    for arg in args.topic:
        kind, sep, name = arg.partition("=")
        if not sep or not name.strip():
            raise ForktrackError(f"expected KIND=TOPIC, got {arg!r}", field="--topic")
        topics[kind.strip()] = name.strip()
    if unknown := set(topics) - set(TOPIC_KINDS):
        raise ForktrackError(
            f"unknown topic kind {sorted(unknown)[0]!r}; expected one of {', '.join(TOPIC_KINDS)}",
            field="--topic",
        )
    out = topics.pop("estimate", rm.DEFAULT_TOPICS["estimate"])
    s.topics = {k: [v] for k, v in topics.items()}
    s.validate()
    return s, out


class Node:
    """rospy glue: callbacks queue raw bytes; one worker thread decodes, filters and publishes."""

    def __init__(self, rospy, settings: Settings, out_topic: str) -> None:
        from geometry_msgs.msg import PoseWithCovarianceStamped

        self.rospy = rospy
        self.s = settings
        self.queue: collections.deque = collections.deque()
        self.active: dict[str, str] = {}  # kind → the topic that delivered first
        self.bad_topics: set[str] = set()
        # "rosout.*" loggers reach rospy's handlers (stdout and /rosout)
        self.pipeline = Pipeline(
            settings, on_estimate=self.publish, logger=logging.getLogger("rosout.forktrack")
        )
        self.msg = PoseWithCovarianceStamped()
        self.msg.header.frame_id = settings.frame_id
        cov = list(self.msg.pose.covariance)
        for k in (14, 21, 28):
            cov[k] = 1e6
        self.cov = cov
        self.pub = rospy.Publisher(out_topic, PoseWithCovarianceStamped, queue_size=100)
        self.subs = [
            rospy.Subscriber(topic, rospy.AnyMsg, self._callback, (kind, topic), queue_size=1000)
            for kind, topics in settings.topic_candidates().items()
            for topic in topics
        ]
        self.last_input = time.monotonic()

    def _callback(self, msg, key) -> None:
        kind, topic = key
        recv = self.rospy.get_rostime().to_nsec() * 1e-9 if kind == "uwb" else 0.0
        active = self.active.setdefault(kind, topic)
        if active != topic or topic in self.bad_topics:
            return
        header = getattr(msg, "_connection_header", None) or {}
        if header.get("type", INPUT_TYPES[kind]) != INPUT_TYPES[kind] or (
            kind in ("uwb", "imu", "flow")
            and header.get("md5sum", "*") not in ("*", rm.md5sum(rm.TOPIC_TYPES[kind]))
        ):
            self.bad_topics.add(topic)
            del self.active[kind]
            self.rospy.logerr(
                f"{topic}: unknown message type {header.get('type')} (expected "
                f"{INPUT_TYPES[kind]}); topic ignored"
            )
            return
        self.queue.append((kind, recv, msg._buff))

    def _drain(self) -> bool:
        items = []
        while self.queue:
            items.append(self.queue.popleft())
        if not items:
            return False
        by_kind: dict[str, list] = collections.defaultdict(list)
        for kind, recv, raw in items:
            by_kind[kind].append((recv, raw))
        p = self.pipeline
        for raw in (r for _, r in by_kind.pop("meta", [])):
            p.add_meta(raw)
        for raw in (r for _, r in by_kind.pop("anchors", [])):
            p.add_markers(raw)
        if "uwb" in by_kind:
            p.add_ranging([t for t, _ in by_kind["uwb"]], [r for _, r in by_kind["uwb"]])
        if "imu" in by_kind:
            p.add_imu([r for _, r in by_kind["imu"]])
        if "flow" in by_kind:
            p.add_flow([r for _, r in by_kind["flow"]])
        return True

    def publish(self, t: float, x, P) -> None:
        m = self.msg
        ns = round(t * 1e9)  # the posterior's time [s] as ROS time
        m.header.stamp = self.rospy.Time(ns // 1_000_000_000, ns % 1_000_000_000)
        pos, q = m.pose.pose.position, m.pose.pose.orientation
        pos.x, pos.y, pos.z = float(x[0]), float(x[1]), 0.0
        qz, qw = rm.yaw_quaternion(float(x[6]))
        q.x, q.y, q.z, q.w = 0.0, 0.0, float(qz), float(qw)
        c = self.cov
        c[0], c[7], c[35] = float(P[0, 0]), float(P[1, 1]), float(P[6, 6])
        c[1] = c[6] = float(P[0, 1])
        m.pose.covariance = c
        self.pub.publish(m)
        self.pipeline.new_estimate = False

    def spin(self) -> None:
        """Worker loop (~500 Hz wall): drain, process up to ROS time − latency, publish at the rate."""
        rospy, p, s = self.rospy, self.pipeline, self.s
        period = 1.0 / s.rate_hz if s.rate_hz > 0 else 0.0
        next_pub = -1.0
        while not rospy.is_shutdown():
            got = self._drain()
            wall = time.monotonic()
            if got:
                self.last_input = wall
            now = rospy.get_rostime().to_nsec() * 1e-9
            idle = wall - self.last_input > s.idle_flush_s
            p.process(now, flush=idle and (bool(p.heap) or p._cycle is not None))
            if now < next_pub - 1.0:
                next_pub = -1.0  # time jumped back
            if period and now >= next_pub and p.new_estimate and p.loc is not None:
                self.publish(p.loc.t, p.loc.x, p.loc.P)
                next_pub = max(next_pub + period, now) if next_pub > 0 else now + period
            time.sleep(0.002)


def main(argv: list[str] | None = None) -> int:
    """Run the node until shutdown (Ctrl-C, rosnode kill). Returns the exit status (2: bad options)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "-h" in argv or "--help" in argv:
        build_parser().parse_args(argv)  # prints the options and exits 0, with or without rospy
    try:
        import rospy
    except ImportError:
        print(
            "forktrack ros-node: error: rospy is not importable; run under the system Python with ROS 1 "
            "(see docs/ros.md, 'Live node')",
            file=sys.stderr,
        )
        return 2
    args = build_parser().parse_args(rospy.myargv([NODE_NAME, *argv])[1:])
    try:
        settings_from(args, {})  # bad options fail before contacting the master
        rospy.init_node(NODE_NAME, disable_signals=True)
        for sig in (signal.SIGINT, signal.SIGTERM):  # a clean exit 0 on Ctrl-C / kill
            signal.signal(sig, lambda *_: rospy.signal_shutdown("signal"))
        params = {
            k: rospy.get_param(f"~{k}")
            for k in [*_FIELDS, "bias_correction", "topics"]
            if rospy.has_param(f"~{k}")
        }
        settings, out_topic = settings_from(args, params)
        warm_up(settings.config, settings.bias_correction)
        node = Node(rospy, settings, out_topic)
    except ForktrackError as e:
        print(f"forktrack ros-node: error: {e}", file=sys.stderr)
        return 2
    topics = ", ".join(t for ts in settings.topic_candidates().values() for t in ts)
    rospy.loginfo(f"kfpos ready ({settings.config}): subscribed {topics}; publishing {out_topic}")
    worker = threading.Thread(target=node.spin, name="kfpos-worker", daemon=True)
    worker.start()
    rospy.spin()
    for sig in (signal.SIGINT, signal.SIGTERM):  # shutting down: a repeated Ctrl-C / kill must not
        signal.signal(sig, signal.SIG_IGN)  # interrupt the flush and turn exit 0 into a signal death
    worker.join(timeout=2.0)
    rospy.loginfo(f"kfpos done: {node.pipeline.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
