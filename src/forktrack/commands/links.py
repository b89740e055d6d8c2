"""``forktrack links``: the link state from one tag position to every anchor of a scenario."""

from __future__ import annotations

import math

import numpy as np

from ..errors import ForktrackError
from ..scenario import load_scenario
from ..scene import trace_links
from ..simulation import anchors_of, effective_profile, scene_of
from ..streams import LINK_CLASS_NAMES


def link_report(scenario: str, x: float, y: float, z: float | None = None) -> dict:
    """``{"scenario", "profile", "tag": {x, y, z}, "anchors": [{id, class, distance_m, path_m}]}``
    with ``path_m`` None when the link is out of range."""
    loaded = load_scenario(scenario, check_route=False)
    scn = loaded.scenario
    xmin, ymin, xmax, ymax = scn.building.bounds
    if not (xmin <= x <= xmax and ymin <= y <= ymax):
        raise ForktrackError(
            f"tag position ({x:g}, {y:g}) is outside the building "
            f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}] m",
            field="--at",
        )
    tag_z = scn.vehicle.tag_height_m if z is None else z
    if not math.isfinite(tag_z):
        raise ForktrackError("tag height must be finite", field="--z")
    uwb = scn.sensors.uwb
    profile = effective_profile(scn)
    anchors = anchors_of(scn)
    trace = trace_links(
        scene_of(scn),
        np.array([x, y, tag_z], dtype=float),
        anchors.positions(),
        soft_max_thickness_m=uwb.nlos_soft_max_thickness_m,
        max_range_m=profile.max_range_m,
        **scn.scene.trace_kwargs(),
    )
    rows = []
    for j, aid in enumerate(anchors.anchor_id):
        path = float(trace.path_m[0, j])
        rows.append(
            {
                "id": str(aid),
                "class": LINK_CLASS_NAMES[int(trace.link_class[0, j])],
                "distance_m": round(float(trace.distance_m[0, j]), 6),
                "path_m": None if not math.isfinite(path) else round(path, 6),
            }
        )
    return {
        "scenario": scn.name,
        "profile": profile.name,
        "tag": {"x": x, "y": y, "z": tag_z},
        "anchors": rows,
    }
