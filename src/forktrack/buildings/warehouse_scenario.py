"""A generated warehouse as a scenario file: layout + anchors + a fleet of generated routes.

The result is an ordinary scenario mapping (docs/scenario.md) that :func:`forktrack.scenario
.parse_scenario` validates: racks are ``building.obstacles`` boxes, the fleet's trucks are in
``fleet.trucks`` (truck 0 is also the scenario's own ``vehicle``/``route``, so single-truck
commands such as ``forktrack simulate`` work on the file), and ``channel_access`` holds the
TDMA/ALOHA defaults. Truck i's route is drawn from ``SeedSequence(seed, spawn_key=(i,))``, so
the first N trucks of a 100-truck file are the trucks of an N-truck file with the same seed.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .warehouse import Layout, WarehouseSpec, generate_layout
from .warehouse_routes import dock_wall_anchors, grid_anchors, rack_end_anchors, route_commands


class WarehouseAnchors(BaseModel):
    """Anchor placement: ``rack_ends`` (aisle ends of every run) or an ``grid`` of nx × ny."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    placement: Literal["rack_ends", "grid"] = "rack_ends"
    grid: tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]] = (8, 4)
    height_m: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 8.0
    dock: Annotated[int, Field(ge=0)] = 4
    spacing_m: Annotated[float, Field(ge=2.0, allow_inf_nan=False)] | None = None


class WarehouseFleet(BaseModel):
    """Generated trucks: count, route kind mix, picks per pick run, dwell, speed, start offsets."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    trucks: Annotated[int, Field(ge=1, le=1000)] = 20
    kind: Literal["pick", "dock", "mixed"] = "mixed"
    picks: Annotated[int, Field(ge=1, le=20)] = 2
    dwell_s: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 5.0
    speed_mps: Annotated[float, Field(gt=0, le=2.0, allow_inf_nan=False)] = 1.5
    max_offset_s: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 10.0
    seed: Annotated[int, Field(ge=0)] = 13


def _truck(layout: Layout, fleet: WarehouseFleet, i: int) -> dict:
    rng = np.random.default_rng(np.random.SeedSequence(fleet.seed, spawn_key=(i,)))
    kind = fleet.kind if fleet.kind != "mixed" else ("pick" if i % 2 == 0 else "dock")
    (x, y, yaw), lines = route_commands(
        layout, kind, rng, picks=fleet.picks, dwell_s=fleet.dwell_s, speed_mps=fleet.speed_mps
    )
    offset = round(float(rng.uniform(0.0, fleet.max_offset_s)), 2)
    return {
        "name": f"{kind}-{i}",
        "tag_id": i + 1,
        "start": {"x": round(x, 3), "y": round(y, 3), "yaw_deg": yaw},
        "route": {"commands": lines, "actuation": QUIET_ACTUATION},
        "start_offset_s": offset,
    }


#: actuation noise of generated routes: a driver following an aisle corrects heading drift, which
#: an open-loop replay cannot, so the heading-gain and yaw-rate noise are 5x below the default
QUIET_ACTUATION = {
    "speed_scale_sigma": 0.01,
    "yaw_rate_scale_sigma": 0.002,
    "speed_noise_sigma_mps": 0.01,
    "yaw_rate_noise_sigma_radps": 0.002,
}


def warehouse_scenario(
    spec: WarehouseSpec, anchors: WarehouseAnchors, fleet: WarehouseFleet, *, max_range_m: float, name: str
) -> tuple[dict, Layout]:
    """The scenario mapping of a generated warehouse and its layout."""
    layout = generate_layout(spec)
    if anchors.placement == "grid":
        xyz = grid_anchors(layout, anchors.grid[0], anchors.grid[1], anchors.height_m)
    else:
        xyz = rack_end_anchors(layout, anchors.height_m, anchors.spacing_m)
        xyz += dock_wall_anchors(layout, anchors.dock, anchors.height_m)
    trucks = [_truck(layout, fleet, i) for i in range(fleet.trucks)]
    t = spec.wall_thickness_m
    data = {
        "name": name,
        "description": (
            f"Generated warehouse {spec.length_m:g} m x {spec.width_m:g} m, {spec.aisles} aisles of "
            f"{spec.aisle_m:g} m ({spec.truck}), racks {spec.rack_height_m:g} m, {len(xyz)} anchors, "
            f"{len(trucks)} trucks"
        ),
        "building": {
            "walls": [
                {"start": list(a), "end": list(b), "thickness_m": t, "height_m": spec.height_m}
                for a, b in layout.walls
            ],
            "obstacles": [
                {
                    "name": r.name,
                    "center": [round(r.cx, 4), round(r.cy, 4)],
                    "size": [round(r.sx, 4), round(r.sy, 4)],
                    "height_m": r.height_m,
                }
                for r in layout.racks
            ],
        },
        "anchors": [
            {"id": i + 1, "x": round(x, 3), "y": round(y, 3), "z": z} for i, (x, y, z) in enumerate(xyz)
        ],
        "vehicle": {"start": trucks[0]["start"]},
        "sensors": {"uwb": {"max_range_m": max_range_m}},
        "route": trucks[0]["route"],
        "campaign": {"runs": 10, "configs": ["uwb"]},
        "fleet": {"trucks": trucks},
        "channel_access": {"mode": "tdma"},
    }
    return data, layout
