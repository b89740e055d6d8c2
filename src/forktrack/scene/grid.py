"""Uniform grid over the prisms of a scene and the segment walks of the grid tracer (issue 13).

Units metres, world frame (x, y floor, z up); prisms as in :mod:`forktrack.scene.building`.

**Grid.** The scene's bounding box is cut into square cells of side c (``cell_m``); every prism is
listed in each cell its 2-D AABB overlaps (CSR arrays ``start``/``items``). A query visits a
prism at most once (a per-query stamp per prism, ``GridWork.stamp``).

**Segments** (direct path, bounce legs). The cells a 2-D segment A → B touches are found column by
column (a conservative supercover): for column i, the segment's y-range over the column's
x-range, widened by 1e-9 m, gives the rows. Prisms in those cells are clipped exactly as the
brute-force tracer does (:func:`~forktrack.scene.clip.clip_prism`, same EPS), so counts, lengths
and clear/blocked answers are the brute-force ones: a prism that the segment crosses overlaps
one of the visited cells. :func:`grid_blocker` walks from A's end and stops at the first blocker.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from forktrack.scene.building import Scene
from forktrack.scene.clip import EPS_CROSS_M, aabb_miss, clip_prism, insert_interval, union_length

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


class GridWork(NamedTuple):
    """Per-call work arrays of the walks (sized by the scene's P prisms)."""

    stamp: np.ndarray  #: (P,) int64 last query that visited each prism
    hits: np.ndarray  #: (P,) int64 prisms of the current query
    tin: np.ndarray  #: (P,) entry parameters of crossed prisms
    tout: np.ndarray  #: (P,) exit parameters


def grid_work(n_prisms: int) -> GridWork:
    p = n_prisms
    return GridWork(np.full(p, -1, np.int64), np.empty(p, np.int64), np.empty(p), np.empty(p))


@njit(cache=True)
def grid_crossings(pr, g, ws, q, ax, ay, az, bx, by, bz):
    """(crossed count, length in the last crossed prism, union length inside prisms) [m] of
    segment A → B over the prisms of its cells (query stamp ``q``): :func:`listed_crossings`."""
    m = _segment_prisms(g, ax, ay, bx, by, ws.stamp, q, ws.hits)
    return listed_crossings(pr, ws.hits, m, ws.tin, ws.tout, ax, ay, az, bx, by, bz)


@njit(cache=True)
def listed_crossings(pr, ids, m, tin, tout, ax, ay, az, bx, by, bz):
    """:func:`~forktrack.scene.clip.direct_crossings` of A → B over the prisms ``ids[:m]`` only
    (any order: the count and the union do not depend on it; the last length is used only when
    one prism is crossed)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    n = 0
    last = 0.0
    for h in range(m):
        k = ids[h]
        if aabb_miss(pr, k, ax, ay, bx, by):
            continue
        t0, t1 = clip_prism(pr, k, ax, ay, az, dx, dy, dz, 0.0, 1.0)
        if (t1 - t0) * seg > EPS_CROSS_M:
            last = (t1 - t0) * seg
            insert_interval(tin, tout, n, t0, t1)
            n += 1
    return n, last, union_length(tin, tout, n) * seg


@njit(cache=True)
def grid_blocker(pr, g, ws, q, ax, ay, az, bx, by, bz, t0, t1):
    """A prism that the part t ∈ [t0, t1] of segment A → B crosses, or −1 when it crosses none
    (the segment is clear). Cells are walked from A's end (columns, then rows, in the segment's
    direction) and the walk stops at the first blocking prism."""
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
                    return k
    return -1


@njit(cache=True, inline="always")
def prism_blocks(pr, k, ax, ay, az, bx, by, bz, t0, t1):
    """True when the part t ∈ [t0, t1] of segment A → B crosses prism k (the test of
    :func:`grid_blocker` and :func:`~forktrack.scene.clip.clear_span` for one prism)."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    return segment_blocks(pr, k, ax, ay, az, bx, by, dx, dy, dz, seg, t0, t1)


@njit(cache=True, inline="always")
def segment_blocks(pr, k, ax, ay, az, bx, by, dx, dy, dz, seg, t0, t1):
    """:func:`prism_blocks` with the segment's d = B − A and length |d| given."""
    if aabb_miss(pr, k, ax, ay, bx, by):
        return False
    c0, c1 = clip_prism(pr, k, ax, ay, az, dx, dy, dz, t0, t1)
    return (c1 - c0) * seg > EPS_CROSS_M


@njit(cache=True)
def flush_neighbours(pr, fc, fprism, g):
    """(F,) int64: for each face, a prism other than its own that contains the point 1e-4 m in
    front of the face's midpoint (a rack neighbour standing against it), or −1. A bounce on such
    a face is almost always blocked by that prism, so the grid tracer tests it first."""
    out = np.full(fc.shape[0], -1, np.int64)
    c = g.cell_m
    for f in range(fc.shape[0]):
        x = 0.5 * (fc[f, 0] + fc[f, 2]) + 1e-4 * fc[f, 4]
        y = 0.5 * (fc[f, 1] + fc[f, 3]) + 1e-4 * fc[f, 5]
        i = min(max(math.floor((x - g.x0) / c), 0), g.nx - 1)
        j = min(max(math.floor((y - g.y0) / c), 0), g.ny - 1)
        cell = i * g.ny + j
        for p in range(g.start[cell], g.start[cell + 1]):
            k = g.items[p]
            if k == fprism[f]:
                continue
            s = (x - pr[k, 0]) * pr[k, 2] + (y - pr[k, 1]) * pr[k, 3]
            r = (x - pr[k, 0]) * pr[k, 4] + (y - pr[k, 1]) * pr[k, 5]
            if abs(s) <= pr[k, 6] and abs(r) <= pr[k, 7]:
                out[f] = k
                break
    return out
