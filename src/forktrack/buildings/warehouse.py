"""Parametric racked warehouse: hall, rack rows, aisles, cross-aisles, dock zone, anchors.

Frame (docs/conventions.md): world x along the hall's length L, y across its width W, z up,
metres. The outer walls' centre lines are the rectangle [0, L] × [0, W]; the usable floor starts
``wall_thickness_m / 2`` inside them.

Layout, from x = 0 (the dock wall) towards x = L::

    dock staging zone   x ∈ [t/2, t/2 + dock_depth_m]                (open floor, dock doors at x = 0)
    rack runs           ``bays_per_run`` bays of width b, then a cross-aisle of width c, repeated
    rear end aisle      ``end_aisle_m`` between the last bay and the rear wall

and across y (aisles run along x): wall clearance, a single row of depth d, then for each aisle k
an aisle of width w followed by a back-to-back double row (2 d + flue f), the last aisle followed
by a single row against the opposite wall; the two rows of a double row are separate boxes with
the open flue between them. The block is centred in the width; racks that do not
fit raise :class:`~forktrack.errors.ScenarioError` naming the parameter. Total racked width:

    W_racks = 2 d + n_aisles · w + (n_aisles − 1)(2 d + f)

Each rack is a solid box to the tracer (steel and loads), one per ``granularity`` unit: a whole
run between cross-aisles (``run``), a bay (``bay``) or a pallet position (``pallet``: bay width
split into ``pallets_per_bay``). A box has 4 vertical faces, all bounce surfaces.

Defaults follow racking practice (docs/warehouse.md): aisle width by truck type — counterbalance
3.66 m, reach 3.05 m, narrow-aisle 1.83 m, VNA 1.68 m —, bay 2.7 m (practice 2.3–2.7 m), frame
depth 1.0 m (0.9–1.1 m), flue 0.2 m (0.15–0.3 m), rack height 10 m (6–12 m, ``levels`` beams),
a cross-aisle every 20 bays.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from ..errors import ScenarioError

#: aisle width [m] by truck type (racking practice; docs/warehouse.md)
AISLE_WIDTH_BY_TRUCK_M = {"counterbalance": 3.66, "reach": 3.05, "narrow": 1.83, "vna": 1.68}

Pos = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class WarehouseSpec(BaseModel):
    """Parameters of a racked hall (all metres). ``aisle_width_m`` None → by ``truck``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    length_m: Pos = 120.0
    width_m: Pos = 60.0
    height_m: Pos = 14.0
    wall_thickness_m: Pos = 0.3
    truck: Literal["counterbalance", "reach", "narrow", "vna"] = "reach"
    aisle_width_m: Pos | None = None
    aisles: Annotated[int, Field(ge=1)] = 10
    bay_width_m: Annotated[float, Field(ge=0.5, le=5.0)] = 2.7
    frame_depth_m: Annotated[float, Field(ge=0.3, le=3.0)] = 1.0
    flue_m: NonNeg = 0.2
    rack_height_m: Pos = 10.0
    levels: Annotated[int, Field(ge=1, le=30)] = 6
    bays_per_run: Annotated[int, Field(ge=1)] = 20
    cross_aisle_m: Pos | None = None
    dock_depth_m: Annotated[float, Field(ge=4.0, allow_inf_nan=False)] = 12.0
    dock_doors: Annotated[int, Field(ge=1)] = 8
    end_aisle_m: Annotated[float, Field(ge=1.5, allow_inf_nan=False)] = 3.0
    wall_clearance_m: NonNeg = 0.5
    granularity: Literal["run", "bay", "pallet"] = "bay"
    pallets_per_bay: Annotated[int, Field(ge=1, le=6)] = 3

    @field_validator("rack_height_m")
    @classmethod
    def _rack_below_roof(cls, value: float, info: ValidationInfo) -> float:
        roof = info.data.get("height_m")
        if roof is not None and value >= roof:
            raise ValueError(f"racks of {value:g} m must be below the roof height {roof:g} m")
        return value

    @property
    def aisle_m(self) -> float:
        return self.aisle_width_m if self.aisle_width_m is not None else AISLE_WIDTH_BY_TRUCK_M[self.truck]

    @property
    def cross_m(self) -> float:
        return self.cross_aisle_m if self.cross_aisle_m is not None else self.aisle_m


@dataclass(frozen=True)
class RackBox:
    """A solid rack box: centre (x, y), size (along x, along y), height [m]."""

    name: str
    cx: float
    cy: float
    sx: float
    sy: float
    height_m: float


@dataclass(frozen=True)
class Layout:
    """A generated warehouse: walls, racks and the drivable network (aisle lines, transverse lines)."""

    spec: WarehouseSpec
    walls: list[tuple[tuple[float, float], tuple[float, float]]]
    racks: list[RackBox]
    aisle_y: list[float]  #: centre line y of each aisle [m]
    rack_x: tuple[float, float]  #: x extent of the racked block [m]
    cross_x: list[float]  #: centre x of each transverse corridor: dock front, cross-aisles, rear [m]
    run_x: list[tuple[float, float]]  #: x extent of each rack run [m]
    dock_x: tuple[float, float]  #: x extent of the dock staging zone [m]
    floor: tuple[float, float, float, float]  #: usable floor (xmin, ymin, xmax, ymax) [m]

    @property
    def face_count(self) -> int:
        return 4 * (len(self.walls) + len(self.racks))


def _fail(field: str, reason: str) -> ScenarioError:
    return ScenarioError(reason, field=field)


def _rows_y(
    spec: WarehouseSpec, floor_y: tuple[float, float]
) -> tuple[list[tuple[float, float]], list[float]]:
    """y extents of the rack rows and y of the aisle centre lines, centred in the floor width."""
    d, f, w, n = spec.frame_depth_m, spec.flue_m, spec.aisle_m, spec.aisles
    block = 2 * d + n * w + (n - 1) * (2 * d + f)
    room = floor_y[1] - floor_y[0] - 2 * spec.wall_clearance_m
    if block > room + 1e-9:
        raise _fail(
            "aisles",
            f"{n} aisles of {w:g} m with frame depth {d:g} m and flue {f:g} m need {block:.2f} m of width; "
            f"the hall has {room:.2f} m inside the wall clearance (width_m {spec.width_m:g})",
        )
    y = floor_y[0] + spec.wall_clearance_m + (room - block) / 2
    rows = [(y, y + d)]
    aisles = []
    y += d
    for k in range(n):
        aisles.append(y + w / 2)
        y += w
        rows.append((y, y + d))
        if k < n - 1:  # the back-to-back partner behind the flue
            rows.append((y + d + f, y + 2 * d + f))
            y += d + f
        y += d
    return rows, aisles


def _runs_x(spec: WarehouseSpec, floor_x: tuple[float, float]) -> list[tuple[float, float, int]]:
    """(x0, x1, bays) of each rack run between the dock zone and the rear end aisle."""
    x0 = floor_x[0] + spec.dock_depth_m
    x_end = floor_x[1] - spec.end_aisle_m
    b, c = spec.bay_width_m, spec.cross_m
    runs = []
    x = x0
    while True:
        bays = min(spec.bays_per_run, math.floor((x_end - x) / b + 1e-9))
        if bays < 1:
            break
        runs.append((x, x + bays * b, bays))
        x += bays * b + c
    if not runs:
        raise _fail(
            "length_m",
            f"no bay of {b:g} m fits between the dock zone ({spec.dock_depth_m:g} m) and the end aisle "
            f"({spec.end_aisle_m:g} m) in a hall of {spec.length_m:g} m",
        )
    return runs


def _row_boxes(spec: WarehouseSpec, row: int, y0: float, y1: float, runs) -> list[RackBox]:
    """The boxes of one rack row, split by the granularity."""
    out = []
    for r, (x0, x1, bays) in enumerate(runs):
        if spec.granularity == "run":
            cuts = [x0, x1]
        else:
            per = spec.pallets_per_bay if spec.granularity == "pallet" else 1
            step = (x1 - x0) / (bays * per)
            cuts = [x0 + i * step for i in range(bays * per + 1)]
        for i in range(len(cuts) - 1):
            out.append(
                RackBox(
                    name=f"rack-r{row}-run{r}-{i}",
                    cx=(cuts[i] + cuts[i + 1]) / 2,
                    cy=(y0 + y1) / 2,
                    sx=cuts[i + 1] - cuts[i],
                    sy=y1 - y0,
                    height_m=spec.rack_height_m,
                )
            )
    return out


def generate_layout(spec: WarehouseSpec) -> Layout:
    """The hall's walls, rack boxes and drivable network (raises ScenarioError if racks do not fit)."""
    L, W, t = spec.length_m, spec.width_m, spec.wall_thickness_m
    floor = (t / 2, t / 2, L - t / 2, W - t / 2)
    if spec.dock_depth_m + spec.end_aisle_m >= floor[2] - floor[0]:
        raise _fail("dock_depth_m", f"dock zone and end aisle leave no room for racks in length_m {L:g}")
    rows, aisles = _rows_y(spec, (floor[1], floor[3]))
    runs = _runs_x(spec, (floor[0], floor[2]))
    racks = [box for k, (y0, y1) in enumerate(rows) for box in _row_boxes(spec, k, y0, y1, runs)]
    corners = [(0.0, 0.0), (L, 0.0), (L, W), (0.0, W)]
    walls = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    cross = [runs[0][0] - spec.dock_depth_m / 2]
    cross += [(a[1] + b[0]) / 2 for a, b in itertools.pairwise(runs)]
    cross.append((runs[-1][1] + floor[2]) / 2)
    return Layout(
        spec=spec,
        walls=walls,
        racks=racks,
        aisle_y=aisles,
        rack_x=(runs[0][0], runs[-1][1]),
        cross_x=cross,
        run_x=[(a, b) for a, b, _ in runs],
        dock_x=(floor[0], floor[0] + spec.dock_depth_m),
        floor=floor,
    )
