"""docs/figures/ros-building-markers.png: what a forktrack MCAP holds for a 3-D view, drawn in 3-D.

There is no Foxglove on the build machine, so this reads the markers and poses back with rosbags and
draws them as a 3-D panel would: the building's CUBEs (/gtec/gazebo/building), the anchors
(/gtec/gazebo/uwb/anchors/0), the truth (/gtec/gazebo/pos) and the estimate (/gtec/kfpos).

    uv run forktrack simulate scenario-a --seed 1 --out run-a --bag run-a.mcap
    uv run forktrack locate run-a.mcap --config uwb+imu+flow --out loc --bag-out scenario-a-est.mcap
    uv run python docs/figures/ros_building_markers.py scenario-a-est.mcap docs/figures/ros-building-markers.png
"""

import math
import sys
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from mpl_toolkits.mplot3d.art3d import Poly3DCollection
from rosbags.highlevel import AnyReader

path, out = Path(sys.argv[1]), Path(sys.argv[2])
cubes, anchors, truth, est = [], [], [], []
with AnyReader([path]) as r:
    for conn, _, raw in r.messages():
        if conn.topic == "/gtec/gazebo/building":
            cubes = r.deserialize(raw, conn.msgtype).markers
        elif conn.topic.startswith("/gtec/gazebo/uwb/anchors") and not anchors:
            anchors = r.deserialize(raw, conn.msgtype).markers
        elif conn.topic == "/gtec/gazebo/pos":
            p = r.deserialize(raw, conn.msgtype).pose.pose.position
            truth.append((p.x, p.y))
        elif conn.topic == "/gtec/kfpos":
            p = r.deserialize(raw, conn.msgtype).pose.pose.position
            est.append((p.x, p.y))
fig = plt.figure(figsize=(8, 6.2))
ax = fig.add_subplot(projection="3d")
for m in cubes:
    q = m.pose.orientation
    yaw = 2 * math.atan2(q.z, q.w)
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy, hz = m.scale.x / 2, m.scale.y / 2, m.scale.z / 2
    corners = []
    for dz in (-hz, hz):
        for dx, dy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)):
            corners.append(
                (
                    m.pose.position.x + c * dx - s * dy,
                    m.pose.position.y + s * dx + c * dy,
                    m.pose.position.z + dz,
                )
            )
    v = np.array(corners)
    faces = [
        v[[0, 1, 2, 3]],
        v[[4, 5, 6, 7]],
        v[[0, 1, 5, 4]],
        v[[1, 2, 6, 5]],
        v[[2, 3, 7, 6]],
        v[[3, 0, 4, 7]],
    ]
    col = (m.color.r, m.color.g, m.color.b, min(m.color.a, 0.55 if m.ns == "walls" else 0.9))
    ax.add_collection3d(
        Poly3DCollection(faces, facecolors=col, edgecolors=(0.2, 0.2, 0.2, 0.4), linewidths=0.3)
    )
for m in anchors:
    ax.scatter(
        [m.pose.position.x], [m.pose.position.y], [m.pose.position.z], marker="^", s=60, color="#222222"
    )
    ax.text(m.pose.position.x, m.pose.position.y, m.pose.position.z + 0.4, m.text, fontsize=9)
tr, es = np.array(truth), np.array(est)
ax.plot(tr[:, 0], tr[:, 1], 0.02, color="black", lw=1.2, label="truth /gtec/gazebo/pos")
ax.plot(es[:, 0], es[:, 1], 0.02, color="#9467bd", lw=0.9, label="estimate /gtec/kfpos")
ax.set_xlim(0, 20)
ax.set_ylim(0, 20)
ax.set_zlim(0, 5)
ax.set_box_aspect((20, 20, 5))
ax.view_init(elev=38, azim=-62)
ax.set_xlabel("x [m]")
ax.set_ylabel("y [m]")
ax.set_zlabel("z [m]")
ax.set_title(
    f"{path.name}: /gtec/gazebo/building ({len(cubes)} cubes), anchors, truth, estimate", fontsize=10
)
ax.legend(loc="upper left", fontsize=8)
fig.tight_layout()
fig.savefig(out, dpi=110)
