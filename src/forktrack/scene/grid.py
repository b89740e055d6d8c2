"""Uniform-grid acceleration of the link tracer (issue 13): same results, fewer prisms visited.

Not wired into :func:`forktrack.scene.trace_links` yet; :func:`trace_links_grid` is a drop-in
with the same arguments (plus ``cell_m``) and the same :class:`~forktrack.scene.LinkTrace`.

**Grid.** The scene's bounding box is cut into square cells of side c (``cell_m``); every prism is
listed in each cell its 2-D AABB overlaps (CSR arrays ``start``/``items``). A query visits a
prism at most once (a per-query stamp per prism).

**Segments** (direct path, bounce legs). The cells a 2-D segment A → B touches are found column by
column (a conservative supercover): for column i, the segment's y-range over the column's
x-range, widened by 1e-9 m, gives the rows. Prisms in those cells are clipped exactly as the
brute-force tracer does (same Liang–Barsky code path, same EPS), so classes and lengths match it.

**Bounce candidates.** A bounce point Q of a path of length L ≤ R (``max_range_m``) satisfies
|TQ| ≤ R and |QA| ≤ R, so Q lies in the box [max(x_T, x_A) − R, min(x_T, x_A) + R] × (same in
y); only faces of prisms in the cells of that box are candidates (image method as in
:mod:`forktrack.scene.tracer`). Candidates are tried in increasing (L, face index), as the
brute-force search's first-minimum rule, until both legs are clear.

Cost per link: O(cells along the segment + prisms in them) for the direct path instead of O(P);
the bounce search scales with the faces within R instead of all F.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from forktrack.scene.building import Scene
from forktrack.scene.clip import EPS_BOUNCE_M, EPS_CROSS_M, aabb_miss, clip_prism
from forktrack.scene.tracer import LinkTrace
from forktrack.streams import LinkClass

LOS, SOFT, HARD, OUT = (
    np.int8(c) for c in (LinkClass.LOS, LinkClass.NLOS_SOFT, LinkClass.NLOS_HARD, LinkClass.OUT)
)
WIDEN_M = 1e-9  #: cells of a segment are widened by this [m] (conservative supercover)


class PrismGrid(NamedTuple):
    """Uniform grid over prism footprints: cell (i, j) holds items[start[i*ny + j] : start[...+1]]."""

    x0: float
    y0: float
    cell_m: float
    nx: int
    ny: int
    start: np.ndarray  #: (nx*ny + 1,) int64 CSR offsets
    items: np.ndarray  #: prism indices


def build_grid(scene: Scene, cell_m: float = 2.0) -> PrismGrid:
    """Bin the scene's prisms into square cells of ``cell_m`` [m] by their AABBs."""
    if not cell_m > 0:
        raise ValueError(f"cell_m must be > 0, got {cell_m}")
    pr = scene.prism_table
    x0, y0 = float(pr[:, 9].min()), float(pr[:, 10].min())
    nx = max(1, math.ceil((float(pr[:, 11].max()) - x0) / cell_m))
    ny = max(1, math.ceil((float(pr[:, 12].max()) - y0) / cell_m))
    i0 = np.clip(np.floor((pr[:, 9] - x0) / cell_m).astype(np.int64), 0, nx - 1)
    i1 = np.clip(np.floor((pr[:, 11] - x0) / cell_m).astype(np.int64), 0, nx - 1)
    j0 = np.clip(np.floor((pr[:, 10] - y0) / cell_m).astype(np.int64), 0, ny - 1)
    j1 = np.clip(np.floor((pr[:, 12] - y0) / cell_m).astype(np.int64), 0, ny - 1)
    cells, owners = [], []
    for k in range(pr.shape[0]):
        ii, jj = np.meshgrid(np.arange(i0[k], i1[k] + 1), np.arange(j0[k], j1[k] + 1), indexing="ij")
        cells.append((ii * ny + jj).ravel())
        owners.append(np.full(ii.size, k, dtype=np.int64))
    cell = np.concatenate(cells)
    owner = np.concatenate(owners)
    order = np.argsort(cell, kind="stable")
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    np.add.at(start, cell + 1, 1)
    return PrismGrid(x0, y0, float(cell_m), nx, ny, np.cumsum(start), owner[order])


@njit(cache=True)
def _segment_prisms(g, ax, ay, bx, by, stamp, query, out):
    """Distinct prisms of the cells touched by segment A–B → out[:n]; returns n."""
    n = 0
    c = g.cell_m
    lo_x, hi_x = min(ax, bx), max(ax, bx)
    i_lo = max(0, math.floor((lo_x - WIDEN_M - g.x0) / c))
    i_hi = min(g.nx - 1, math.floor((hi_x + WIDEN_M - g.x0) / c))
    dx = bx - ax
    for i in range(i_lo, i_hi + 1):
        if dx == 0.0:
            ya, yb = ay, by
        else:
            xa = max(lo_x, g.x0 + i * c)
            xb = min(hi_x, g.x0 + (i + 1) * c)
            ya = ay + (xa - ax) / dx * (by - ay)
            yb = ay + (xb - ax) / dx * (by - ay)
        j_lo = max(0, math.floor((min(ya, yb) - WIDEN_M - g.y0) / c))
        j_hi = min(g.ny - 1, math.floor((max(ya, yb) + WIDEN_M - g.y0) / c))
        for j in range(j_lo, j_hi + 1):
            cell = i * g.ny + j
            for p in range(g.start[cell], g.start[cell + 1]):
                k = g.items[p]
                if stamp[k] != query:
                    stamp[k] = query
                    out[n] = k
                    n += 1
    return n


@njit(cache=True)
def _box_prisms(g, x_lo, y_lo, x_hi, y_hi, stamp, query, out):
    """Distinct prisms of the cells overlapping the box → out[:n]; returns n."""
    n = 0
    c = g.cell_m
    i_lo = max(0, math.floor((x_lo - g.x0) / c))
    i_hi = min(g.nx - 1, math.floor((x_hi - g.x0) / c))
    j_lo = max(0, math.floor((y_lo - g.y0) / c))
    j_hi = min(g.ny - 1, math.floor((y_hi - g.y0) / c))
    for i in range(i_lo, i_hi + 1):
        for j in range(j_lo, j_hi + 1):
            cell = i * g.ny + j
            for p in range(g.start[cell], g.start[cell + 1]):
                k = g.items[p]
                if stamp[k] != query:
                    stamp[k] = query
                    out[n] = k
                    n += 1
    return n


class Scratch(NamedTuple):
    """Per-call work arrays (sized by the scene), reused across links."""

    stamp: np.ndarray  #: (P,) int64 last query that visited each prism
    hits: np.ndarray  #: (P,) int64 prisms of the current query
    tin: np.ndarray  #: (P,) entry parameters of crossed prisms
    tout: np.ndarray
    cand: np.ndarray  #: (4P, 5) bounce candidates: length, face, qx, qy, qz


def scratch_for(scene: Scene) -> Scratch:
    p = scene.n_prisms
    return Scratch(
        np.full(p, -1, np.int64), np.empty(p, np.int64), np.empty(p), np.empty(p), np.empty((4 * p, 5))
    )


@njit(cache=True)
def _direct(pr, g, ws, q, ax, ay, az, bx, by, bz):
    """(crossed count, length in the last crossed prism, union length inside prisms) [m]."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    m = _segment_prisms(g, ax, ay, bx, by, ws.stamp, q, ws.hits)
    n = 0
    last = 0.0
    for h in range(m):
        k = ws.hits[h]
        if aabb_miss(pr, k, ax, ay, bx, by):
            continue
        t0, t1 = clip_prism(pr, k, ax, ay, az, dx, dy, dz, 0.0, 1.0)
        if (t1 - t0) * seg > EPS_CROSS_M:
            last = (t1 - t0) * seg
            i = n
            while i > 0 and ws.tin[i - 1] > t0:
                ws.tin[i] = ws.tin[i - 1]
                ws.tout[i] = ws.tout[i - 1]
                i -= 1
            ws.tin[i] = t0
            ws.tout[i] = t1
            n += 1
    total = 0.0
    if n > 0:
        lo, hi = ws.tin[0], ws.tout[0]
        for i in range(1, n):
            if ws.tin[i] > hi:
                total += hi - lo
                lo, hi = ws.tin[i], ws.tout[i]
            elif ws.tout[i] > hi:
                hi = ws.tout[i]
        total += hi - lo
    return n, last, total * seg


@njit(cache=True)
def _clear(pr, g, ws, q, ax, ay, az, bx, by, bz, t0, t1):
    """True when the part t ∈ [t0, t1] of segment A → B crosses no prism. Cells are walked from
    A's end (columns, then rows, in the segment's direction) and the walk stops at the first
    blocking prism."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    c = g.cell_m
    lo_x, hi_x = min(ax, bx), max(ax, bx)
    i_lo = max(0, math.floor((lo_x - WIDEN_M - g.x0) / c))
    i_hi = min(g.nx - 1, math.floor((hi_x + WIDEN_M - g.x0) / c))
    for step in range(i_hi - i_lo + 1):
        i = i_lo + step if dx >= 0.0 else i_hi - step
        if dx == 0.0:
            ya, yb = ay, by
        else:
            xa = max(lo_x, g.x0 + i * c)
            xb = min(hi_x, g.x0 + (i + 1) * c)
            ya = ay + (xa - ax) / dx * dy
            yb = ay + (xb - ax) / dx * dy
        j_lo = max(0, math.floor((min(ya, yb) - WIDEN_M - g.y0) / c))
        j_hi = min(g.ny - 1, math.floor((max(ya, yb) + WIDEN_M - g.y0) / c))
        for jstep in range(j_hi - j_lo + 1):
            j = j_lo + jstep if dy >= 0.0 else j_hi - jstep
            cell = i * g.ny + j
            for p in range(g.start[cell], g.start[cell + 1]):
                k = g.items[p]
                if ws.stamp[k] == q:
                    continue
                ws.stamp[k] = q
                if aabb_miss(pr, k, ax, ay, bx, by):
                    continue
                c0, c1 = clip_prism(pr, k, ax, ay, az, dx, dy, dz, t0, t1)
                if (c1 - c0) * seg > EPS_CROSS_M:
                    return False
    return True


@njit(cache=True)
def _candidates(fc, g, ws, q, tx, ty, tz, ax, ay, az, max_range):
    """Image-method candidates on the faces of prisms within reach → ws.cand[:n]; returns n."""
    m = _box_prisms(g, max(tx, ax) - max_range, max(ty, ay) - max_range, min(tx, ax) + max_range,
                    min(ty, ay) + max_range, ws.stamp, q, ws.hits)  # fmt: skip
    dz = az - tz
    n = 0
    for h in range(m):
        for f in range(4 * ws.hits[h], 4 * ws.hits[h] + 4):
            p0x, p0y, nx, ny = fc[f, 0], fc[f, 1], fc[f, 4], fc[f, 5]
            d_t = (tx - p0x) * nx + (ty - p0y) * ny
            d_a = (ax - p0x) * nx + (ay - p0y) * ny
            if d_t <= 0.0 or d_a <= 0.0:
                continue
            s = d_t / (d_t + d_a)
            ix = ax - 2.0 * d_a * nx
            iy = ay - 2.0 * d_a * ny
            qx = tx + s * (ix - tx)
            qy = ty + s * (iy - ty)
            ex, ey = fc[f, 2] - p0x, fc[f, 3] - p0y
            w = ((qx - p0x) * ex + (qy - p0y) * ey) / (ex * ex + ey * ey)
            qz = tz + s * dz
            if w < 0.0 or w > 1.0 or qz < 0.0 or qz > fc[f, 6]:
                continue
            length = math.sqrt((ix - tx) ** 2 + (iy - ty) ** 2 + dz * dz)
            if length <= max_range:
                ws.cand[n, 0], ws.cand[n, 1] = length, f
                ws.cand[n, 2], ws.cand[n, 3], ws.cand[n, 4] = qx, qy, qz
                n += 1
    return n


@njit(cache=True)
def _best_bounce(pr, fc, g, ws, q, tx, ty, tz, ax, ay, az, max_range):
    """Row of ws.cand of the shortest (then lowest face index) candidate with clear legs, or −1;
    ``q`` is advanced by the queries it makes and returned."""
    n = _candidates(fc, g, ws, q, tx, ty, tz, ax, ay, az, max_range)
    if n == 0:
        return -1, q
    by_face = np.argsort(ws.cand[:n, 1])
    order = by_face[np.argsort(ws.cand[by_face, 0], kind="mergesort")]  # by (length, face)
    for best in order:
        qx, qy, qz = ws.cand[best, 2], ws.cand[best, 3], ws.cand[best, 4]
        l1 = math.sqrt((qx - tx) ** 2 + (qy - ty) ** 2 + (qz - tz) ** 2)
        l2 = math.sqrt((ax - qx) ** 2 + (ay - qy) ** 2 + (az - qz) ** 2)
        e1 = EPS_BOUNCE_M / l1 if l1 > EPS_BOUNCE_M else 1.0
        e2 = EPS_BOUNCE_M / l2 if l2 > EPS_BOUNCE_M else 1.0
        q += 1
        ok = _clear(pr, g, ws, q, tx, ty, tz, qx, qy, qz, 0.0, 1.0 - e1)
        q += 1
        if ok and _clear(pr, g, ws, q, qx, qy, qz, ax, ay, az, e2, 1.0):
            return best, q
    return -1, q


@njit(cache=True)
def _trace_grid_kernel(pr, fc, g, ws, tags, anchors, soft_max, max_range, cls, dist, path, crossed, bounce):
    q = 0
    for i in range(tags.shape[0]):
        tx, ty, tz = tags[i, 0], tags[i, 1], tags[i, 2]
        for j in range(anchors.shape[0]):
            ax, ay, az = anchors[j, 0], anchors[j, 1], anchors[j, 2]
            d = math.sqrt((ax - tx) ** 2 + (ay - ty) ** 2 + (az - tz) ** 2)
            q += 1
            n, last, total = _direct(pr, g, ws, q, tx, ty, tz, ax, ay, az)
            dist[i, j] = d
            crossed[i, j] = total
            path[i, j] = np.nan
            bounce[i, j, 0] = np.nan
            bounce[i, j, 1] = np.nan
            cls[i, j] = OUT
            if d > max_range:
                continue
            if n == 0 or (n == 1 and last <= soft_max):
                cls[i, j] = LOS if n == 0 else SOFT
                path[i, j] = d
                continue
            q += 1
            b, q = _best_bounce(pr, fc, g, ws, q, tx, ty, tz, ax, ay, az, max_range)
            if b >= 0:
                cls[i, j] = HARD
                path[i, j] = ws.cand[b, 0]
                bounce[i, j, 0] = ws.cand[b, 2]
                bounce[i, j, 1] = ws.cand[b, 3]


def trace_links_grid(
    scene: Scene,
    tag_xyz: np.ndarray,
    anchors_xyz: np.ndarray,
    *,
    soft_max_thickness_m: float = 0.25,
    max_range_m: float = 14.0,
    grid: PrismGrid | None = None,
    cell_m: float = 2.0,
) -> LinkTrace:
    """:func:`forktrack.scene.trace_links` through a :class:`PrismGrid` (built if not given)."""
    tags = np.ascontiguousarray(np.atleast_2d(np.asarray(tag_xyz, dtype=np.float64)))
    anchors = np.ascontiguousarray(np.asarray(anchors_xyz, dtype=np.float64))
    if tags.ndim != 2 or tags.shape[1] != 3 or anchors.ndim != 2 or anchors.shape[1] != 3:
        raise ValueError(
            f"tag_xyz and anchors_xyz must be (N, 3) and (M, 3), got {tags.shape}, {anchors.shape}"
        )
    if not (np.all(np.isfinite(tags)) and np.all(np.isfinite(anchors))):
        raise ValueError("tag and anchor positions must be finite")
    if not soft_max_thickness_m >= 0.0 or not max_range_m > 0.0:
        raise ValueError("soft_max_thickness_m must be >= 0 and max_range_m > 0")
    g = grid if grid is not None else build_grid(scene, cell_m)
    n, m = tags.shape[0], anchors.shape[0]
    cls = np.empty((n, m), dtype=np.int8)
    dist, path, crossed = np.empty((n, m)), np.empty((n, m)), np.empty((n, m))
    bounce = np.empty((n, m, 2))
    limits = (float(soft_max_thickness_m), float(max_range_m))
    work = scratch_for(scene)
    _trace_grid_kernel(scene.prism_table, scene.face_table, g, work, tags, anchors, *limits,
                       cls, dist, path, crossed, bounce)  # fmt: skip
    return LinkTrace(link_class=cls, distance_m=dist, path_m=path, crossed_m=crossed, bounce_xy=bounce)
