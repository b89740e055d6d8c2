"""Scene geometry for the UWB link tracer: walls and box obstacles as vertical prisms.

Frames and units (docs/conventions.md): world x, y on the floor, z up, metres, yaw in radians
counter-clockwise from +x. Every obstacle is a right prism standing on the floor, z ∈ [0, h], whose
footprint is an oriented rectangle with centre **c**, unit axes **u** = (cos ψ, sin ψ) and
**v** = (−sin ψ, cos ψ), and half-extents (a, b):

    footprint = { c + s·u + r·v : |s| ≤ a, |r| ≤ b }

- a wall ``(x0, y0, x1, y1, thickness_m, height_m)`` is its centre segment p0 → p1 extruded
  ±thickness/2 sideways: c = (p0 + p1)/2, u = (p1 − p0)/|p1 − p0|, a = |p1 − p0|/2, b = thickness/2;
- a box ``(cx, cy, size_x, size_y, yaw_rad, height_m)`` (racks, machines): u = (cos yaw, sin yaw),
  a = size_x/2, b = size_y/2.

Corners are stored counter-clockwise, k = 0..3: c − a·u − b·v, c + a·u − b·v, c + a·u + b·v,
c − a·u + b·v. Face k runs from corner k to corner k+1; for a counter-clockwise polygon its outward
unit normal is n = (e_y, −e_x) with e the face's unit direction. A face reflects only towards n.

All arrays are contiguous float64 (int64 for indices), read-only, so they can be handed straight to
numba kernels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

WALL = 0  #: prism kind code of a wall
BOX = 1  #: prism kind code of a box obstacle

#: column layout of :attr:`Scene.prism_table`
PRISM_COLUMNS = ("cx", "cy", "ux", "uy", "vx", "vy", "a", "b", "h", "xmin", "ymin", "xmax", "ymax")
#: column layout of :attr:`Scene.face_table`
FACE_COLUMNS = ("p0x", "p0y", "p1x", "p1y", "nx", "ny", "h")


@dataclass(frozen=True, eq=False)
class Scene:
    """Vertical prisms (P of them) and their vertical faces (F = 4P).

    Per prism: ``centre`` (P, 2) [m], ``axis_u`` / ``axis_v`` (P, 2) unit vectors, ``half`` (P, 2)
    half-extents (a, b) [m] along u, v, ``height`` (P,) [m], ``corners`` (P, 4, 2) [m]
    counter-clockwise, ``aabb`` (P, 4) footprint bounds (xmin, ymin, xmax, ymax) [m], ``kind`` (P,)
    int64 (:data:`WALL` or :data:`BOX`).

    Per face: ``face_p0`` / ``face_p1`` (F, 2) endpoints [m], ``face_normal`` (F, 2) outward unit
    normal, ``face_prism`` (F,) int64 owning prism, ``face_height`` (F,) [m] the owning prism's height.

    ``bbox`` (4,) is (xmin, ymin, xmax, ymax) [m] over all corners (zeros for an empty scene) and
    ``z_max`` [m] the tallest prism (0 for an empty scene).
    """

    centre: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    half: np.ndarray
    height: np.ndarray
    corners: np.ndarray
    aabb: np.ndarray
    kind: np.ndarray
    face_p0: np.ndarray
    face_p1: np.ndarray
    face_normal: np.ndarray
    face_prism: np.ndarray
    face_height: np.ndarray
    bbox: np.ndarray
    z_max: float

    @cached_property
    def prism_table(self) -> np.ndarray:
        """(P, 13) float64 kernel table, columns cx, cy, ux, uy, vx, vy, a, b, h, xmin, ymin, xmax,
        ymax (see :data:`PRISM_COLUMNS`)."""
        t = np.column_stack([self.centre, self.axis_u, self.axis_v, self.half, self.height, self.aabb])
        return _frozen(t.reshape(-1, len(PRISM_COLUMNS)))

    @cached_property
    def face_table(self) -> np.ndarray:
        """(F, 7) float64 kernel table, columns p0x, p0y, p1x, p1y, nx, ny, h (see
        :data:`FACE_COLUMNS`)."""
        t = np.column_stack([self.face_p0, self.face_p1, self.face_normal, self.face_height])
        return _frozen(t.reshape(-1, len(FACE_COLUMNS)))

    @cached_property
    def corner_graph(self):
        """:class:`~forktrack.scene.geodesic.CornerGraph` of the prism corners (built on first use,
        for the multi-edge diffraction search)."""
        from forktrack.scene.geodesic import corner_graph

        return corner_graph(self.prism_table, self.face_table)

    @property
    def n_prisms(self) -> int:
        return int(self.height.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.face_height.shape[0])

    @property
    def n_walls(self) -> int:
        return int(np.count_nonzero(self.kind == WALL))

    @property
    def n_boxes(self) -> int:
        return int(np.count_nonzero(self.kind == BOX))


def _check_row(row: Sequence[float], what: str, i: int) -> tuple[float, ...]:
    vals = tuple(float(v) for v in row)
    if len(vals) != 6:
        raise ValueError(f"{what}[{i}]: expected 6 numbers, got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{what}[{i}]: all values must be finite, got {vals}")
    return vals


def _wall_prism(row: Sequence[float], i: int) -> tuple[float, ...]:
    x0, y0, x1, y1, thick, h = _check_row(row, "walls", i)
    length = math.hypot(x1 - x0, y1 - y0)
    if length <= 0.0:
        raise ValueError(f"walls[{i}]: segment length must be > 0")
    if thick <= 0.0:
        raise ValueError(f"walls[{i}]: thickness_m must be > 0, got {thick}")
    if h <= 0.0:
        raise ValueError(f"walls[{i}]: height_m must be > 0, got {h}")
    ux, uy = (x1 - x0) / length, (y1 - y0) / length
    return (0.5 * (x0 + x1), 0.5 * (y0 + y1), ux, uy, 0.5 * length, 0.5 * thick, h)


def _box_prism(row: Sequence[float], i: int) -> tuple[float, ...]:
    cx, cy, sx, sy, yaw, h = _check_row(row, "boxes", i)
    if sx <= 0.0 or sy <= 0.0:
        raise ValueError(f"boxes[{i}]: size_x and size_y must be > 0, got {sx}, {sy}")
    if h <= 0.0:
        raise ValueError(f"boxes[{i}]: height_m must be > 0, got {h}")
    return (cx, cy, math.cos(yaw), math.sin(yaw), 0.5 * sx, 0.5 * sy, h)


def _frozen(a: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    out = np.ascontiguousarray(a, dtype=dtype)
    out.flags.writeable = False
    return out


def build_scene(walls: Sequence[Sequence[float]], boxes: Sequence[Sequence[float]] = ()) -> Scene:
    """Build a :class:`Scene` from wall rows ``(x0, y0, x1, y1, thickness_m, height_m)`` and box
    rows ``(cx, cy, size_x, size_y, yaw_rad, height_m)`` (all metres / radians, world frame).

    Raises ``ValueError`` for a zero-length wall, a non-positive thickness, size or height, or a
    non-finite value.
    """
    rows = [_wall_prism(w, i) for i, w in enumerate(walls)]
    rows += [_box_prism(b, i) for i, b in enumerate(boxes)]
    kind = np.array([WALL] * len(walls) + [BOX] * (len(rows) - len(walls)), dtype=np.int64)
    p = np.array(rows, dtype=np.float64).reshape(-1, 7)
    centre, u, half, height = p[:, 0:2], p[:, 2:4], p[:, 4:6], p[:, 6]
    v = np.column_stack([-u[:, 1], u[:, 0]])
    signs = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    corners = (
        centre[:, None, :]
        + (signs[None, :, 0:1] * half[:, None, 0:1]) * u[:, None, :]
        + (signs[None, :, 1:2] * half[:, None, 1:2]) * v[:, None, :]
    )
    face_p0 = corners.reshape(-1, 2)
    face_p1 = np.roll(corners, -1, axis=1).reshape(-1, 2)
    e = face_p1 - face_p0
    e /= np.linalg.norm(e, axis=1)[:, None]
    normal = np.column_stack([e[:, 1], -e[:, 0]])
    face_prism = np.repeat(np.arange(p.shape[0], dtype=np.int64), 4)
    if p.shape[0]:
        aabb = np.column_stack([corners.min(axis=1), corners.max(axis=1)])
        bbox = np.concatenate([aabb[:, 0:2].min(axis=0), aabb[:, 2:4].max(axis=0)])
        z_max = float(height.max())
    else:
        aabb, bbox, z_max = np.zeros((0, 4)), np.zeros(4), 0.0
    return Scene(
        centre=_frozen(centre),
        axis_u=_frozen(u),
        axis_v=_frozen(v),
        half=_frozen(half),
        height=_frozen(height),
        corners=_frozen(corners.reshape(-1, 4, 2)),
        aabb=_frozen(aabb.reshape(-1, 4)),
        kind=_frozen(kind, np.int64),
        face_p0=_frozen(face_p0),
        face_p1=_frozen(face_p1),
        face_normal=_frozen(normal),
        face_prism=_frozen(face_prism, np.int64),
        face_height=_frozen(height[face_prism]),
        bbox=_frozen(bbox),
        z_max=z_max,
    )
