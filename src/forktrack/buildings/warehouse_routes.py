"""Anchors and forklift routes of a generated warehouse (:mod:`forktrack.buildings.warehouse`).

**Anchors** (``grid`` or ``rack_ends``), all at one height:

- ``grid``: nx × ny anchors; x uniform, x_i = x_min + (i + ½)(x_max − x_min)/nx over the usable
  floor; the ny rows hang above ny aisle centre lines chosen evenly among the aisles (an anchor is
  never inside a rack box).
- ``rack_ends``: at both ends of every rack run of every aisle, on the rack-end upright at the
  aisle's edge, alternating sides: 2 · n_aisles · n_runs anchors (more with a spacing along the
  runs), plus ``dock`` anchors on the
  dock wall (the run-start anchors all stand on one line x = const, a degenerate geometry for a
  tag in the dock zone).

**Routes** run on the drivable network: aisle centre lines y = y_k (x within the racked block) and
transverse corridors x = x_c (dock staging zone, cross-aisles, rear end aisle). A trip from
(x_a, aisle a) to (x_b, aisle b) with a ≠ b goes along aisle a to the corridor x_c minimising
|x_a − x_c| + |x_c − x_b|, across to aisle b, then along it (Manhattan path, every corner a
``moveto`` that stops and turns in place). Route kinds, each drawn from its own seed:

- ``pick``: from a dock door, ``picks`` pick faces in random aisles/bays (a stop of ``dwell_s``
  at each), back to the door;
- ``dock``: a door → the staging lane → one put-away location → the door (pallet in, pallet out).
"""

from __future__ import annotations

import math

import numpy as np

from .warehouse import Layout


def grid_anchors(layout: Layout, nx: int, ny: int, z_m: float) -> list[tuple[float, float, float]]:
    """nx × ny anchors over the floor, rows above evenly chosen aisles (see module docstring)."""
    xmin, _, xmax, _ = layout.floor
    n = len(layout.aisle_y)
    ny = min(ny, n)
    rows = [layout.aisle_y[round((j + 0.5) * n / ny - 0.5)] for j in range(ny)]
    xs = [xmin + (i + 0.5) * (xmax - xmin) / nx for i in range(nx)]
    return [(x, y, z_m) for y in rows for x in xs]


def rack_end_anchors(
    layout: Layout, z_m: float, spacing_m: float | None = None
) -> list[tuple[float, float, float]]:
    """An anchor at both ends of every rack run of every aisle, on the rack-end upright at the
    aisle's edge (0.1 m inside the aisle), alternating between the aisle's two sides; with
    ``spacing_m`` also on the uprights between, the run cut into ⌈length / spacing⌉ equal parts."""
    ends: set[float] = set()
    for x0, x1 in layout.run_x:
        parts = math.ceil((x1 - x0) / spacing_m - 1e-9) if spacing_m else 1
        ends.update(x0 + i * (x1 - x0) / parts for i in range(parts + 1))
    ends = sorted(ends)
    half = layout.spec.aisle_m / 2 - 0.1
    return [(x, y + (half if (i + k) % 2 else -half), z_m)
            for k, y in enumerate(layout.aisle_y) for i, x in enumerate(ends)]  # fmt: skip


def dock_wall_anchors(layout: Layout, n: int, z_m: float) -> list[tuple[float, float, float]]:
    """``n`` anchors on the dock wall (0.3 m in front of it), evenly spread across the width: they
    give the dock zone a second line of anchors (the run-start anchors alone are collinear)."""
    xmin, ymin, _, ymax = layout.floor
    return [(xmin + 0.3, ymin + (i + 0.5) * (ymax - ymin) / n, z_m) for i in range(n)]


def _bay_x(layout: Layout, rng: np.random.Generator) -> float:
    """A random pick position along an aisle: the middle of a random bay of a random run."""
    x0, x1 = layout.run_x[int(rng.integers(len(layout.run_x)))]
    bays = max(1, round((x1 - x0) / layout.spec.bay_width_m))
    return x0 + (int(rng.integers(bays)) + 0.5) * (x1 - x0) / bays


def _corridor(layout: Layout, xa: float, xb: float) -> float:
    """The transverse corridor x minimising the detour |x_a − x_c| + |x_c − x_b|."""
    return min(layout.cross_x, key=lambda xc: abs(xa - xc) + abs(xc - xb))


#: a place on the network: (x, y, aisle index) with aisle None for a point in the dock zone
Place = tuple[float, float, "int | None"]


def trip(layout: Layout, pa: Place, pb: Place) -> list[tuple[float, float]]:
    """Waypoints (x, y) from ``pa`` to ``pb`` on the aisle network (``pa`` itself excluded)."""
    xa, ya, ka = pa
    xb, yb, kb = pb
    if ka is not None and ka == kb:
        path = [(xb, yb)]
    elif ka is None and kb is None:  # the dock zone is open floor
        path = [(xb, yb)]
    elif ka is None:  # dock zone -> aisle mouth -> along the aisle
        path = [(layout.cross_x[0], yb), (xb, yb)]
    else:
        xc = layout.cross_x[0] if kb is None else _corridor(layout, xa, xb)
        path = [(xc, ya), (xc, yb), (xb, yb)]
    out: list[tuple[float, float]] = []
    prev = (xa, ya)
    for p in path:
        if abs(p[0] - prev[0]) + abs(p[1] - prev[1]) > 1e-6:
            out.append(p)
            prev = p
    return out


def dock_doors(layout: Layout) -> list[tuple[float, float]]:
    """Stand-off points 2 m in front of each dock door (doors evenly spaced on the wall x = 0)."""
    xmin, ymin, _, ymax = layout.floor
    n = layout.spec.dock_doors
    return [(xmin + 2.0, ymin + (i + 0.5) * (ymax - ymin) / n) for i in range(n)]


def route_commands(
    layout: Layout, kind: str, rng: np.random.Generator, *, picks: int, dwell_s: float, speed_mps: float
) -> tuple[tuple[float, float, float], list[str]]:
    """(start pose (x, y, yaw_deg), DSL lines) of one generated ``pick`` or ``dock`` run."""
    doors = dock_doors(layout)
    door = doors[int(rng.integers(len(doors)))]
    here: Place = (door[0], door[1], None)
    stops: list[Place] = []
    n_aisles = len(layout.aisle_y)
    visits = picks if kind == "pick" else 1
    for _ in range(visits):
        k = int(rng.integers(n_aisles))
        stops.append((_bay_x(layout, rng), layout.aisle_y[k], k))
    if kind == "pick":  # visit aisles in order of x along the way (a picker's S-shaped tour)
        stops.sort(key=lambda p: (p[2], p[0]))
    back = doors[int(rng.integers(len(doors)))] if kind == "dock" else door
    stops.append((back[0], back[1], None))
    lines = ["stop 1"]
    for target in stops:
        for x, y in trip(layout, here, target):
            lines.append(f"moveto {x:.3f} {y:.3f} {speed_mps:g}")
        if target[2] is not None:
            lines.append(f"stop {dwell_s:g}")
        here = target
    lines.append("stop 1")
    return (door[0], door[1], 0.0), lines
