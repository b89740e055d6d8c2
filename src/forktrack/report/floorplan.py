"""The building drawn under every map figure: walls, box obstacles and anchors (plain data in).

Geometry follows ``forktrack.scene.building`` (docs/conventions.md frames, metres, radians):

- a wall ``(x0, y0, x1, y1, thickness_m)`` is its centre segment p0 → p1 widened ±thickness/2
  sideways, drawn as the filled oriented rectangle with corners p0 ∓ (t/2)·n, p1 ± (t/2)·n, where
  n = (−u_y, u_x) is the left normal of u = (p1 − p0)/|p1 − p0|;
- a box ``(cx, cy, sx, sy, yaw_rad)`` is the rectangle of full sizes sx × sy centred on (cx, cy),
  its sx side along (cos yaw, sin yaw);
- an anchor ``(id, x, y)`` is a labelled marker.

The functions draw into a given :class:`matplotlib.axes.Axes` and touch no global pyplot state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection

from ..anchor_ids import canonical_id

WALL_COLOUR = "#4d4d4d"
BOX_COLOUR = "#c8a97e"
BOX_EDGE = "#8a6d45"
ANCHOR_COLOUR = "#222222"


@dataclass(frozen=True)
class FloorPlan:
    """Walls ``(x0, y0, x1, y1, thickness_m)``, boxes ``(cx, cy, sx, sy, yaw_rad)`` and anchors
    ``(id, x, y)``, as sequences of tuples (or (W, 5) / (B, 5) arrays for walls and boxes)."""

    walls: Sequence[Sequence[float]] = field(default_factory=tuple)
    boxes: Sequence[Sequence[float]] = field(default_factory=tuple)
    anchors: Sequence[tuple[str, float, float]] = field(default_factory=tuple)  #: ids: forktrack.anchor_ids

    def __post_init__(self) -> None:
        for name in ("walls", "boxes"):
            a = np.asarray(getattr(self, name), dtype=float).reshape(-1, 5)
            object.__setattr__(self, name, a)
        anchors = tuple((canonical_id(i), float(x), float(y)) for i, x, y in self.anchors)
        object.__setattr__(self, "anchors", anchors)

    @property
    def anchor_xy(self) -> np.ndarray:
        """(M, 2) anchor positions [m]."""
        return np.array([(x, y) for _, x, y in self.anchors], dtype=float).reshape(-1, 2)

    def polygons(self) -> tuple[np.ndarray, np.ndarray]:
        """Footprints as (W, 4, 2) wall and (B, 4, 2) box corner arrays [m]."""
        walls = np.array([wall_polygon(*w) for w in self.walls]).reshape(-1, 4, 2)
        boxes = np.array([box_polygon(*b) for b in self.boxes]).reshape(-1, 4, 2)
        return walls, boxes


def wall_polygon(x0: float, y0: float, x1: float, y1: float, thickness_m: float) -> np.ndarray:
    """Corners (4, 2) [m] of a wall's footprint, counter-clockwise from p0's right side."""
    dx, dy = x1 - x0, y1 - y0
    length = math.hypot(dx, dy)
    ux, uy = (dx / length, dy / length) if length > 0 else (1.0, 0.0)
    nx, ny = -uy * thickness_m / 2.0, ux * thickness_m / 2.0
    return np.array([[x0 - nx, y0 - ny], [x1 - nx, y1 - ny], [x1 + nx, y1 + ny], [x0 + nx, y0 + ny]])


def box_polygon(cx: float, cy: float, sx: float, sy: float, yaw_rad: float) -> np.ndarray:
    """Corners (4, 2) [m] of a box's footprint, counter-clockwise."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    local = np.array([[-sx, -sy], [sx, -sy], [sx, sy], [-sx, sy]]) / 2.0
    return np.column_stack([cx + c * local[:, 0] - s * local[:, 1], cy + s * local[:, 0] + c * local[:, 1]])


def extent(
    floor: FloorPlan | None, *xy: np.ndarray, margin_m: float = 0.8
) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) [m] covering the building, the anchors and the given (n, 2) point
    sets (non-finite points ignored), widened by ``margin_m``."""
    pts = [np.asarray(p, dtype=float).reshape(-1, 2) for p in xy]
    if floor is not None:
        walls, boxes = floor.polygons()
        pts += [walls.reshape(-1, 2), boxes.reshape(-1, 2), floor.anchor_xy]
    allp = np.concatenate(pts) if pts else np.zeros((0, 2))
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if allp.shape[0] == 0:
        return -1.0, 1.0, -1.0, 1.0
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def draw_floorplan(
    ax: Axes,
    floor: FloorPlan | None,
    *,
    anchors: bool = True,
    anchor_labels: bool = True,
    anchor_size: float = 60.0,
    muted: bool = False,
) -> None:
    """Draw walls (dark grey), boxes (tan) and, optionally, anchors (labelled triangles) on ``ax``.

    ``muted`` lightens everything so data drawn on top (routes, link classes) stands out. Sets
    equal aspect and the x [m] / y [m] labels.
    """
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if floor is None:
        return
    alpha = 0.45 if muted else 1.0
    walls, boxes = floor.polygons()
    if boxes.shape[0]:
        ax.add_collection(
            PolyCollection(
                boxes, facecolors=BOX_COLOUR, edgecolors=BOX_EDGE, linewidths=0.6, alpha=alpha, zorder=1
            )
        )
    if walls.shape[0]:
        ax.add_collection(
            PolyCollection(
                walls, facecolors=WALL_COLOUR, edgecolors=WALL_COLOUR, linewidths=0.3, alpha=alpha, zorder=2
            )
        )
    if anchors and floor.anchors:
        xy = floor.anchor_xy
        ax.scatter(
            xy[:, 0], xy[:, 1], s=anchor_size, marker="^", c=ANCHOR_COLOUR, edgecolors="white",
            linewidths=0.8, alpha=alpha, zorder=6, label="anchor",
        )  # fmt: skip
        if anchor_labels:
            for aid, x, y in floor.anchors:
                ax.annotate(
                    str(aid), (x, y), xytext=(5, 5), textcoords="offset points", fontsize=9,
                    color=ANCHOR_COLOUR, alpha=alpha, zorder=7,
                    path_effects=[patheffects.withStroke(linewidth=2.5, foreground="white")],
                )  # fmt: skip


def floorplan_of(scenario) -> FloorPlan:
    """The floor plan of a :class:`forktrack.scenario.Scenario`: walls (centre line + thickness),
    box obstacles (centre, size, yaw [rad]) and anchors (id, x, y)."""
    b = scenario.building
    return FloorPlan(
        walls=[(*w.start, *w.end, w.thickness_m) for w in b.walls],
        boxes=[(*o.center, *o.size, math.radians(o.yaw_deg)) for o in b.obstacles],
        anchors=[(a.id, a.x, a.y) for a in scenario.anchors],
    )
