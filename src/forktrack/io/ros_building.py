"""The building as ROS markers: walls, racks and floor zones as CUBEs on a latched topic.

Published once at t = 0 on ``/gtec/gazebo/building`` (visualization_msgs/MarkerArray, frame
``world``) so that RViz and Foxglove draw the hall under the anchors, truth and estimates with no
set-up. The topic is *latched*: ROS 1 connection header ``latching=1``; ROS 2
``offered_qos_profiles`` with durability TRANSIENT_LOCAL (and KEEP_LAST 1, RELIABLE), so a late
subscriber of ``rosbag play`` / ``ros2 bag play`` still receives it.

Geometry (world frame, metres; a CUBE's pose is its centre, its scale the full sizes):

* wall p0 → p1 with thickness t and height h: centre ((p0 + p1)/2, h/2), scale (|p1 − p0|, t, h),
  yaw atan2(p1y − p0y, p1x − p0x) — the footprint of ``report.floorplan.wall_polygon``;
* box obstacle (a rack) centred at c with sizes (sx, sy), yaw ψ, height h: centre (c, h/2),
  scale (sx, sy, h), yaw ψ;
* flow floor zone [x_min, x_max] × [y_min, y_max]: a 1 cm slab, centre (mid, 0.005), scale
  (Δx, Δy, 0.01), translucent.

Orientation is the yaw quaternion (0, 0, sin(ψ/2), cos(ψ/2)). Namespaces ``walls``, ``racks``,
``floor_zones``; ids count from 0 in each; text = the rack's name or the zone's flow quality.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import ros_msgs as rm

BUILDING_TOPIC = "/gtec/gazebo/building"
ZONE_THICKNESS_M = 0.01
CUBE = 1  #: visualization_msgs/Marker.CUBE
ADD = 0  #: visualization_msgs/Marker.ADD
COLOURS = {  # r, g, b, a in 0…1, as the floor plan figures (report/floorplan.py)
    "walls": (0.30, 0.30, 0.30, 1.0),
    "racks": (0.78, 0.66, 0.49, 1.0),
    "floor_zones": (0.47, 0.63, 0.86, 0.35),
}


@dataclass(frozen=True)
class Cube:
    """One CUBE marker: namespace, centre [m], full sizes [m], yaw [rad], label."""

    ns: str
    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw_rad: float
    text: str = ""


def building_cubes(scenario) -> list[Cube]:
    """The cubes of a :class:`forktrack.scenario.Scenario`'s walls, obstacles and flow zones."""
    cubes = []
    for w in scenario.building.walls:
        (x0, y0), (x1, y1) = w.start, w.end
        length = math.hypot(x1 - x0, y1 - y0)
        cubes.append(Cube("walls", ((x0 + x1) / 2, (y0 + y1) / 2, w.height_m / 2),
                          (length, w.thickness_m, w.height_m), math.atan2(y1 - y0, x1 - x0)))  # fmt: skip
    for o in scenario.building.obstacles:
        centre = (o.center[0], o.center[1], o.height_m / 2)
        size = (o.size[0], o.size[1], o.height_m)
        cubes.append(Cube("racks", centre, size, math.radians(o.yaw_deg), o.name or ""))
    for z in scenario.sensors.flow.zones:
        centre = ((z.x_min + z.x_max) / 2, (z.y_min + z.y_max) / 2, ZONE_THICKNESS_M / 2)
        size = (z.x_max - z.x_min, z.y_max - z.y_min, ZONE_THICKNESS_M)
        cubes.append(Cube("floor_zones", centre, size, 0.0, f"flow quality {z.quality}"))
    return cubes


def latched_connection_options(ros: int) -> dict:
    """``add_connection`` keyword arguments that make a rosbags connection latched."""
    if ros == 1:
        return {"latching": 1}
    from rosbags.rosbag2.metadata import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    unset = QosTime(0, 0)  # rmw's "unspecified": no deadline, no lifespan
    qos = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, unset,
              unset, QosLiveliness.AUTOMATIC, unset, False)  # fmt: skip
    return {"offered_qos_profiles": [qos]}


def encode_building(cubes: list[Cube], ros: int) -> tuple[np.ndarray, list]:
    """One MarkerArray at t = 0 holding every cube; serialized by rosbags."""
    ts = rm.typestore(ros)
    T = ts.types
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](0, 0),
        frame_id=rm.WORLD_FRAME,
        **({} if ros == 2 else {"seq": 0}),
    )
    extra = {}
    if ros == 2:
        empty = np.zeros(0, np.uint8)
        extra = {
            "texture_resource": "",
            "uv_coordinates": [],
            "mesh_file": T["visualization_msgs/msg/MeshFile"]("", empty),
            "texture": T["sensor_msgs/msg/CompressedImage"](header, "", empty),
        }
    ids: dict[str, int] = {}
    markers = []
    for c in cubes:
        ids[c.ns] = ids.get(c.ns, -1) + 1
        pose = T["geometry_msgs/msg/Pose"](
            T["geometry_msgs/msg/Point"](*(float(v) for v in c.centre)),
            T["geometry_msgs/msg/Quaternion"](0.0, 0.0, math.sin(c.yaw_rad / 2), math.cos(c.yaw_rad / 2)),
        )
        markers.append(
            T["visualization_msgs/msg/Marker"](
                header=header, ns=c.ns, id=ids[c.ns], type=CUBE, action=ADD, pose=pose,
                scale=T["geometry_msgs/msg/Vector3"](*(float(v) for v in c.size)),
                color=T["std_msgs/msg/ColorRGBA"](*COLOURS[c.ns]),
                lifetime=T["builtin_interfaces/msg/Duration"](0, 0), frame_locked=False, points=[],
                colors=[], text=c.text, mesh_resource="", mesh_use_embedded_materials=False, **extra,
            )
        )  # fmt: skip
    serialize = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    return np.zeros(1, np.int64), [serialize(T[rm.MARKERS](markers=markers), rm.MARKERS)]


def building_cubes_of_meta(meta: dict) -> list[Cube] | None:
    """The building of the scenario a run's meta.json names (``scenario``), or None when it names
    none or one that cannot be loaded here (a scenario file elsewhere): the markers are an extra."""
    from ..errors import ForktrackError
    from ..scenario import load_scenario

    name = meta.get("scenario")
    if not isinstance(name, str) or not name:
        return None
    try:
        return building_cubes(load_scenario(name, check_route=False).scenario)
    except ForktrackError:
        return None
