"""Where an installer can mount an anchor: candidate points on walls, pillars, a ceiling, or a file.

- ``walls``: both vertical faces of every wall, sampled every ``spacing_m`` along the face and
  pushed ``MOUNT_OFFSET_M`` off it along the face's outward normal n (the anchor hangs in front
  of the wall), at height H; a face lower than H cannot carry it.
- ``pillars``: the same on the faces of the obstacles (pillars, racks, machines).
- ``ceiling``: a square grid of pitch ``spacing_m`` over the building at height H (default: the
  tallest wall less ``MOUNT_OFFSET_M``), except above an obstacle that reaches H.
- a CSV file ``x_m,y_m,z_m`` (header required, one candidate per row): every row must hold three
  finite numbers inside the building.

A point is kept only if it lies inside the building's bounds and outside every wall and obstacle
footprint. Candidate sets are (C, 3) float arrays [m] in a deterministic order.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..errors import DataError, ForktrackError
from ..scene import Scene
from ..scene.building import BOX, WALL
from .grid import inside_any_prism

MOUNT_OFFSET_M = 0.05  #: distance of a wall / pillar anchor from the face it is screwed to [m]
MOUNTS = ("walls", "pillars", "ceiling")
CSV_COLUMNS = ("x_m", "y_m", "z_m")


def default_height(mount: str, scene: Scene, anchors_z: np.ndarray) -> float:
    """H [m]: the existing anchors' median height on walls / pillars (3 m without anchors), the
    tallest wall less the mount offset on the ceiling."""
    if mount == "ceiling":
        walls = scene.height[scene.kind == WALL]
        return float(walls.max() - MOUNT_OFFSET_M) if walls.size else 3.0
    return float(np.median(anchors_z)) if anchors_z.size else 3.0


def _keep(scene: Scene, bounds, pts: np.ndarray) -> np.ndarray:
    xmin, ymin, xmax, ymax = bounds
    inside = (pts[:, 0] > xmin) & (pts[:, 0] < xmax) & (pts[:, 1] > ymin) & (pts[:, 1] < ymax)
    return pts[inside & ~inside_any_prism(scene, pts[:, :2])]


def face_candidates(scene: Scene, bounds, kind: int, height_m: float, spacing_m: float) -> np.ndarray:
    """Points in front of the faces of the prisms of ``kind`` (WALL or BOX) tall enough for H."""
    out = []
    for f in range(scene.n_faces):
        if scene.kind[scene.face_prism[f]] != kind or scene.face_height[f] < height_m:
            continue
        p0, p1, n = scene.face_p0[f], scene.face_p1[f], scene.face_normal[f]
        length = float(np.hypot(*(p1 - p0)))
        k = max(1, math.floor(length / spacing_m))
        t = (np.arange(k) + 0.5) / k
        xy = p0 + t[:, None] * (p1 - p0) + MOUNT_OFFSET_M * n
        out.append(np.column_stack([xy, np.full(k, height_m)]))
    pts = np.concatenate(out) if out else np.zeros((0, 3))
    return _keep(scene, bounds, pts)


def ceiling_candidates(scene: Scene, bounds, height_m: float, spacing_m: float) -> np.ndarray:
    xmin, ymin, xmax, ymax = bounds
    xs = np.arange(xmin + spacing_m / 2, xmax, spacing_m)
    ys = np.arange(ymin + spacing_m / 2, ymax, spacing_m)
    xx, yy = np.meshgrid(xs, ys)
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, height_m)])
    tall = [k for k in range(scene.n_prisms) if scene.height[k] >= height_m]
    blocked = np.zeros(pts.shape[0], dtype=bool)
    for k in tall:
        rel = pts[:, :2] - scene.centre[k]
        blocked |= (np.abs(rel @ scene.axis_u[k]) <= scene.half[k, 0]) & (
            np.abs(rel @ scene.axis_v[k]) <= scene.half[k, 1]
        )
    xmin, ymin, xmax, ymax = bounds
    pts = pts[~blocked]
    ok = (pts[:, 0] > xmin) & (pts[:, 0] < xmax) & (pts[:, 1] > ymin) & (pts[:, 1] < ymax)
    return pts[ok]


def read_candidates_csv(path: Path, bounds) -> np.ndarray:
    """Candidates from a ``x_m,y_m,z_m`` CSV; a broken row raises DataError naming file and line."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read candidate file ({exc})", file=path) from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip() for c in rows[0]] != list(CSV_COLUMNS):
        raise DataError(f"the header must be {','.join(CSV_COLUMNS)}", file=path, field="line 1")
    xmin, ymin, xmax, ymax = bounds
    pts = []
    for i, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 3:
            raise DataError(f"expected 3 values, got {len(row)}", file=path, field=f"line {i}")
        try:
            x, y, z = (float(c) for c in row)
        except ValueError:
            raise DataError(f"not a number in {','.join(row)!r}", file=path, field=f"line {i}") from None
        if not all(map(math.isfinite, (x, y, z))):
            raise DataError("values must be finite", file=path, field=f"line {i}")
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise DataError(
                f"candidate ({x:g}, {y:g}) is outside the building "
                f"[{xmin:g}, {xmax:g}] x [{ymin:g}, {ymax:g}] m",
                file=path,
                field=f"line {i}",
            )
        pts.append((x, y, z))
    if not pts:
        raise DataError("no candidate rows", file=path)
    return np.array(pts, dtype=float)


def candidate_points(mount: str, scene: Scene, bounds, height_m: float, spacing_m: float) -> np.ndarray:
    """The (C, 3) candidate set of a mount name or a CSV path (module docstring)."""
    if mount == "walls":
        return face_candidates(scene, bounds, WALL, height_m, spacing_m)
    if mount == "pillars":
        return face_candidates(scene, bounds, BOX, height_m, spacing_m)
    if mount == "ceiling":
        return ceiling_candidates(scene, bounds, height_m, spacing_m)
    p = Path(mount)
    if p.suffix.lower() == ".csv" or p.exists():
        return read_candidates_csv(p, bounds)
    raise ForktrackError(
        f"expected one of {', '.join(MOUNTS)} or a candidates .csv file, got {mount!r}", field="--mount"
    )
