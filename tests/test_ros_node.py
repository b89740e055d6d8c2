"""The live kfpos node (forktrack.ros.node) against real ROS 1: roscore, rosbag play, rosbag record.

Everything runs on loopback: ``roscore`` on a free port of 127.0.0.1 (ROS_MASTER_URI, ROS_IP),
with ``use_sim_time``. A forktrack bag of scenario-b is played with ``rosbag play --clock``; two
nodes run at once (``uwb`` at 10 Hz on /gtec/kfpos, ``uwb+imu+flow`` at every update on another
topic); ``rosbag record`` records both, and the estimates are checked against the truth.

The node needs rospy, i.e. the system Python (/usr/bin/python3) with forktrack importable. The
interpreter is ``$FORKTRACK_ROS_PYTHON`` if set (a venv made as docs/ros.md says); otherwise the
test makes a throw-away venv from /usr/bin/python3 (``--system-site-packages``) whose ``.pth``
adds this interpreter's site-packages (no download). Skipped when /usr/bin/python3 lacks rospy,
or ``roscore`` / ``rosbag`` are missing. Every process is started in its own session and killed
at the end; each wait is bounded.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sysconfig
import time
import xmlrpc.client
from pathlib import Path

import numpy as np
import pytest

SYSTEM_PYTHON = "/usr/bin/python3"
RATE = 8  # rosbag play speed-up


def _system_has_rospy() -> bool:
    if not Path(SYSTEM_PYTHON).exists():
        return False
    return (
        subprocess.run(
            [SYSTEM_PYTHON, "-c", "import rospy, geometry_msgs.msg"], capture_output=True
        ).returncode
        == 0
    )


pytestmark = pytest.mark.skipif(
    not (_system_has_rospy() and shutil.which("roscore") and shutil.which("rosbag")),
    reason="Debian ROS 1 (python3-rospy, ros-core, python3-rosbag) not installed",
)


@pytest.fixture(scope="module")
def ros_python(tmp_path_factory) -> str:
    """An interpreter with rospy and forktrack: $FORKTRACK_ROS_PYTHON, or a bridged venv."""
    py = os.environ.get("FORKTRACK_ROS_PYTHON")
    if not py:
        venv = tmp_path_factory.mktemp("ros-venv")
        subprocess.run(
            [SYSTEM_PYTHON, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)],
            check=True,
            timeout=60,
        )
        dirs = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
        site = next((venv / "lib").glob("python3*/site-packages"))
        (site / "forktrack_bridge.pth").write_text(
            "".join(f"import site; site.addsitedir({d!r})\n" for d in dirs)
        )
        py = str(venv / "bin" / "python")
    r = subprocess.run(
        [py, "-c", "import rospy, forktrack.ros.node"], capture_output=True, text=True, timeout=120
    )
    if r.returncode != 0:
        pytest.skip(f"{py} cannot import rospy and forktrack: {r.stderr.strip().splitlines()[-1:]}")
    return py


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if cond():
                return
        except (OSError, xmlrpc.client.Fault):
            pass
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Ros:
    """A private ROS 1 graph on loopback; processes started here are killed by :meth:`close`."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.port = _free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
        self.env.update(
            ROS_MASTER_URI=self.uri,
            ROS_IP="127.0.0.1",
            ROS_HOME=str(tmp / "ros-home"),
            ROS_LOG_DIR=str(tmp / "ros-log"),
            PYTHONUNBUFFERED="1",
        )
        self.procs: list[tuple[subprocess.Popen, str]] = []
        self.master = xmlrpc.client.ServerProxy(self.uri)

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        log.close()
        self.procs.append((p, name))
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")[-3000:]

    def subscribers(self, topic: str) -> list[str]:
        _, _, (_, subs, _) = self.master.getSystemState("/test")
        return next((nodes for t, nodes in subs if t == topic), [])

    def stop(self, p: subprocess.Popen, timeout: float = 10.0) -> int | None:
        """SIGINT to the process group, then SIGKILL if it does not exit in time."""
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        return p.returncode

    def close(self) -> None:
        for p, _ in reversed(self.procs):
            try:
                self.stop(p, 5.0)
            except ProcessLookupError:
                pass


def _poses(bag: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Recorded PoseWithCovarianceStamped per topic: (stamps [s], records)."""
    from rosbags.highlevel import AnyReader

    from forktrack.io import ros_msgs as rm
    from forktrack.io.rosbag_read import decode

    raws: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, _, data in reader.messages():
            raws.setdefault(conn.topic, []).append(bytes(data))
    out = {}
    for topic, msgs in raws.items():
        rec = decode(rm.POSE, 1, msgs, topic)
        out[topic] = ((rec["sec"].astype(np.int64) * 10**9 + rec["nsec"]) * 1e-9, rec)
    return out


@pytest.mark.slow  # ~40 s: simulate, roscore, node start-up, 78 s of bag played at 8x
def test_node_tracks_played_bag(tmp_path, ros_python):
    from forktrack.cli import main as cli
    from forktrack.io.run_dir import read_run_dir
    from forktrack.metrics import position_errors

    run = tmp_path / "run-b"
    assert (
        cli(["simulate", "scenario-b", "--seed", "1", "--out", str(run), "--bag", str(run / "run.bag")]) == 0
    )
    truth = read_run_dir(run).truth
    ros = Ros(tmp_path)
    try:
        ros.start("roscore", ["roscore", "-p", str(ros.port)])
        _wait(lambda: ros.master.getSystemState("/test")[0] == 1, 30, "roscore")
        ros.master.setParam("/test", "/use_sim_time", True)
        node = [ros_python, "-m", "forktrack.ros.node"]
        # the geometry is given: rosbag play loses /forktrack/meta (its only message, at t = 0)
        geo = ["--tag-z", "1.5", "--profile", "gtec-2020", "--latency", "0.3"]
        uwb = ros.start("node-uwb", [*node, "--config", "uwb", "--rate", "10", *geo, "__name:=kfpos_uwb"])
        fused = ros.start(
            "node-fused",
            [
                *node,
                "--config",
                "uwb+imu+flow",
                "--rate",
                "0",
                "--every-update",
                *geo,
                "--topic",
                "estimate=/gtec/kfpos_fused",
                "__name:=kfpos_fused",
            ],
        )
        _wait(
            lambda: (
                {"/kfpos_uwb", "/kfpos_fused"} <= set(ros.subscribers("/gtec/gazebo/uwb/ranging/0"))
                and "/kfpos_fused" in ros.subscribers("/gtec/gazebo/px4flow")
            ),
            60,
            "the nodes to subscribe",
        )
        rec = ros.start(
            "record",
            [
                "rosbag",
                "record",
                "-O",
                str(tmp_path / "est.bag"),
                "/gtec/kfpos",
                "/gtec/kfpos_fused",
                "__name:=record_kfpos",
            ],
        )
        _wait(
            lambda: (
                {"/gtec/kfpos", "/gtec/kfpos_fused"}
                <= {t for t in ("/gtec/kfpos", "/gtec/kfpos_fused") if "/record_kfpos" in ros.subscribers(t)}
            ),
            30,
            "rosbag record",
        )
        play = ros.start(
            "play",
            [
                "rosbag",
                "play",
                "--clock",
                "--hz",
                "1000",
                "-r",
                str(RATE),
                "-d",
                "2",
                "-q",
                str(run / "run.bag"),
            ],
        )
        play.wait(timeout=30 + 78 / RATE)
        assert play.returncode == 0, ros.log("play")
        time.sleep(1.5)  # the nodes flush their last events after 1 s without input
        assert ros.stop(rec) in (0, -signal.SIGINT), ros.log("record")
        for p, name in ((uwb, "node-uwb"), (fused, "node-fused")):
            assert p.poll() is None, ros.log(name)
        for p, name in ((uwb, "node-uwb"), (fused, "node-fused")):
            assert ros.stop(p) == 0, ros.log(name)  # one SIGINT: a clean exit 0
    finally:
        ros.close()

    poses = _poses(tmp_path / "est.bag")
    for topic, n_min, mae_max in (("/gtec/kfpos", 700, 0.15), ("/gtec/kfpos_fused", 9000, 0.08)):
        t, r = poses[topic]
        assert len(t) >= n_min, (topic, len(t), ros.log("node-uwb"), ros.log("node-fused"))
        assert np.all(np.diff(t) >= 0) and 0 <= t[0] < 5.0 and t[-1] <= truth.t_s[-1] + 1e-6, (
            topic
        )  # sim time
        err, mask = position_errors(t, r["px"], r["py"], truth.t_s, truth.x_m, truth.y_m)
        print(topic, len(t), "MAE", np.mean(err), "max", np.max(err))
        assert mask.all() and np.mean(err) < mae_max, (topic, np.mean(err), np.max(err))
        cov = r["covariance"]
        assert np.all(cov[:, 0] > 0) and np.all(cov[:, 7] > 0) and np.all(cov[:, 14] == 1e6)
        assert np.array_equal(cov[:, 1], cov[:, 6])
    assert "initialised" in ros.log("node-fused") and "bias correction gtec-2020" in ros.log("node-uwb")
