"""The grid tracer: the link tracer's rules of :mod:`forktrack.scene.tracer` at warehouse scale.

Same classes, lengths, crossed lengths, bounce points, path kinds and losses as the brute-force
kernel, bit for bit (paper §3: LOS, NLOS-soft, single specular bounce, OUT; ``max_bounces=1``
without diffraction only — the extended search always runs brute force). Units metres, world
frame. Per link it visits only

- nothing when d > R (OUT untraced, ``crossed_m`` NaN, as the brute force);
- for the direct segment T → A, the prisms of the anchor's angular bin towards T that are no
  farther from A than T (:mod:`forktrack.scene.anchor_bins`; the uniform grid of
  :mod:`forktrack.scene.grid` when T is straight below A);
- for a blocked link, the mirror planes that face the anchor within range (listed once per anchor
  with the anchor's image, :func:`~forktrack.scene.mirrors.anchor_planes`) and on each only the
  faces around its specular point (:func:`~forktrack.scene.mirrors.plane_bounces`), evaluated by
  :func:`~forktrack.scene.image.face_bounce`;
- for each candidate Q, the legs T → Q and Q → A against hint prisms first (the prism flush
  against the face; the last Q → A blocker of this anchor and face; the last T → Q blocker),
  since one blocking prism proves a leg blocked; the candidates left, in increasing
  (L, face index) as the brute force's first minimum, walk Q → A through the anchor's bins and
  T → Q through the grid from the tag, stopping at the first blocker
  (:func:`~forktrack.scene.grid.grid_blocker`).

Every prism test is the brute force's own clipping arithmetic with the same arguments and every
filter is conservative, so the structures only choose which tests run, never their answers.

:class:`TraceIndex` (grid, planes, flush neighbours) is built once per scene geometry and the
anchor bins once per anchor set and range; both are kept in a small cache keyed by the bytes of
the prism table (and of the anchors).
"""

from __future__ import annotations

import hashlib
import math
from typing import NamedTuple

import numpy as np
from numba import njit

from forktrack.scene.anchor_bins import MIN_RHO_M, AnchorBins, anchor_bins, bin_span
from forktrack.scene.building import Scene
from forktrack.scene.clip import EPS_BOUNCE_M
from forktrack.scene.grid import (
    PrismGrid,
    build_grid,
    flush_neighbours,
    grid_blocker,
    grid_crossings,
    grid_work,
    listed_crossings,
    prism_blocks,
    segment_blocks,
)
from forktrack.scene.image import bounce_loss_db
from forktrack.scene.mirrors import MirrorPlanes, anchor_planes, mirror_planes, plane_bounces
from forktrack.streams import LinkClass

DEFAULT_CELL_M = 2.0  #: grid cell side [m] (a few pallet boxes per cell)
_LOS, _SOFT, _HARD, _OUT = (
    np.int8(c) for c in (LinkClass.LOS, LinkClass.NLOS_SOFT, LinkClass.NLOS_HARD, LinkClass.OUT)
)
_K_NONE, _K_DIRECT, _K_R1 = np.int8(0), np.int8(1), np.int8(2)  # PathKind NONE, DIRECT, REFLECTION
_CACHE: dict[tuple, object] = {}
_CACHE_SIZE = 8


class TraceIndex(NamedTuple):
    """Acceleration structures of one scene geometry."""

    grid: PrismGrid
    planes: MirrorPlanes
    flush: np.ndarray  #: (F,) int64 prism flush against each face, or −1


def _cached(key: tuple, build):
    hit = _CACHE.get(key)
    if hit is None:
        hit = build()
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = hit
    return hit


def clear_cache() -> None:
    """Forget every cached :class:`TraceIndex` and anchor table (benchmarks time their build)."""
    _CACHE.clear()


def _geometry_key(scene: Scene) -> bytes:
    return hashlib.sha1(scene.prism_table.tobytes()).digest()


def trace_index(scene: Scene, cell_m: float = DEFAULT_CELL_M) -> TraceIndex:
    """The scene's :class:`TraceIndex` (cached by geometry and cell size)."""
    if scene.n_prisms == 0:
        raise ValueError("the grid tracer needs a scene with at least one prism")

    def build() -> TraceIndex:
        grid = build_grid(scene, cell_m)
        flush = flush_neighbours(scene.prism_table, scene.face_table, scene.face_prism, grid)
        return TraceIndex(grid, mirror_planes(scene), flush)

    return _cached(("index", _geometry_key(scene), float(cell_m)), build)


def bins_for(scene: Scene, anchors: np.ndarray, max_range_m: float) -> AnchorBins:
    """The :class:`~forktrack.scene.anchor_bins.AnchorBins` of these anchors (cached)."""
    key = ("bins", _geometry_key(scene), anchors.tobytes(), float(max_range_m))
    return _cached(key, lambda: anchor_bins(scene.prism_table, anchors, max_range_m))


@njit(cache=True)
def _bins_crossings(pr, g, ab, ws, q, j, tx, ty, tz, ax, ay, az):
    """:func:`~forktrack.scene.grid.grid_crossings` of T → A through anchor j's bins."""
    rho = math.hypot(tx - ax, ty - ay)
    if rho < MIN_RHO_M:
        return grid_crossings(pr, g, ws, q, tx, ty, tz, ax, ay, az)
    e0, e1 = bin_span(ab, j, ax, ay, tx, ty)
    rho += 1e-9
    m = 0
    for e in range(e0, e1):
        if ab.rho[e] > rho:
            break
        ws.hits[m] = ab.prism[e]
        m += 1
    return listed_crossings(pr, ws.hits, m, ws.tin, ws.tout, tx, ty, tz, ax, ay, az)


@njit(cache=True)
def _bins_blocker(pr, g, ab, ws, q, j, qx, qy, qz, ax, ay, az, t0):
    """:func:`~forktrack.scene.grid.grid_blocker` of Q → A over t ∈ [t0, 1] through anchor j's bins."""
    rho = math.hypot(qx - ax, qy - ay)
    if rho < MIN_RHO_M:
        return grid_blocker(pr, g, ws, q, qx, qy, qz, ax, ay, az, t0, 1.0)
    e0, e1 = bin_span(ab, j, ax, ay, qx, qy)
    rho += 1e-9
    for e in range(e0, e1):
        if ab.rho[e] > rho:
            break
        if prism_blocks(pr, ab.prism[e], qx, qy, qz, ax, ay, az, t0, 1.0):
            return ab.prism[e]
    return -1


class Leg(NamedTuple):
    """A leg A → B, its d = B − A, length and the checked parameter span [t0, t1]."""

    ax: float
    ay: float
    az: float
    bx: float
    by: float
    bz: float
    dx: float
    dy: float
    dz: float
    seg: float
    t0: float
    t1: float


@njit(cache=True, inline="always")
def _leg(ax, ay, az, bx, by, bz, skip_start):
    """The leg A → B with :data:`EPS_BOUNCE_M` left out next to B (or next to A when
    ``skip_start``), as the brute force's ``_legs_clear``."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    length = math.sqrt(dx**2 + dy**2 + dz**2)  # the brute force's expression, kept literally
    e = EPS_BOUNCE_M / length if length > EPS_BOUNCE_M else 1.0
    t0, t1 = (e, 1.0) if skip_start else (0.0, 1.0 - e)
    return Leg(ax, ay, az, bx, by, bz, dx, dy, dz, seg, t0, t1)


@njit(cache=True, inline="always")
def _blocks(pr, k, g):
    return k >= 0 and segment_blocks(pr, k, g.ax, g.ay, g.az, g.bx, g.by, g.dx, g.dy, g.dz, g.seg, g.t0, g.t1)


@njit(cache=True, inline="always")
def _hinted(pr, hints, leg1, leg2):
    """True when one of the prisms ``hints`` blocks leg 1 or leg 2 (a proof of blockage)."""
    for k in hints:
        if _blocks(pr, k, leg1) or _blocks(pr, k, leg2):
            return True
    return False


@njit(cache=True)
def _bins_blocker(pr, g, ab, ws, q, j, leg):
    """A prism blocking the leg Q → A (anchor j) found through the anchor's bins, or −1."""
    rho = math.hypot(leg.bx - leg.ax, leg.by - leg.ay)
    if rho < MIN_RHO_M:
        return grid_blocker(pr, g, ws, q, leg.ax, leg.ay, leg.az, leg.bx, leg.by, leg.bz, leg.t0, leg.t1)
    e0, e1 = bin_span(ab, j, leg.bx, leg.by, leg.ax, leg.ay)
    rho += 1e-9
    for e in range(e0, e1):
        if ab.rho[e] > rho:
            break
        if _blocks(pr, ab.prism[e], leg):
            return ab.prism[e]
    return -1


@njit(cache=True, inline="always")
def _legs(tag, anc, c):
    leg1 = _leg(tag[0], tag[1], tag[2], c[2], c[3], c[4], False)
    return leg1, _leg(c[2], c[3], c[4], anc[0], anc[1], anc[2], True)


@njit(cache=True)
def _best_bounce(pr, fc, index, ab, ws, q, j, planes, n_planes, tag, anc, max_range, cand, face_hint,
                 tag_hint):  # fmt: skip
    """(row of ``cand`` of the shortest candidate with clear legs or −1, query stamp, tag hint).

    A prism that blocks a leg is a proof, so the likely blockers are tried first on every
    candidate: the prism flush against its face, anchor j's last Q → A blocker from this face
    (``face_hint``, updated) and the last T → Q blocker found (``tag_hint``). The survivors,
    in (L, face) order, get the full tests: Q → A through the anchor's bins, T → Q through the
    grid; the first clear one wins, as the brute force's first minimum."""
    g, mp, flush = index
    tx, ty, tz, ax, ay, az = tag[0], tag[1], tag[2], anc[0], anc[1], anc[2]
    n = plane_bounces(mp, fc, planes, n_planes, tx, ty, tz, ax, ay, az, max_range, cand)
    k = 0
    for r in range(n):
        f = int(cand[r, 1])
        leg1, leg2 = _legs(tag, anc, cand[r])
        if not _hinted(pr, (flush[f], face_hint[f], tag_hint), leg1, leg2):
            k = _insert(cand, k, r)
    for r in range(k):
        leg1, leg2 = _legs(tag, anc, cand[r])
        q += 1
        b = _bins_blocker(pr, g, ab, ws, q, j, leg2)
        if b >= 0:
            face_hint[int(cand[r, 1])] = b
            continue
        q += 1
        b = grid_blocker(pr, g, ws, q, leg1.ax, leg1.ay, leg1.az, leg1.bx, leg1.by, leg1.bz, leg1.t0, leg1.t1)
        if b < 0:
            return r, q, tag_hint
        tag_hint = b
    return -1, q, tag_hint


@njit(cache=True, inline="always")
def _insert(cand, k, r):
    """Move row r (≥ k) into rows [0, k) kept sorted by (length, face); returns k + 1."""
    length, f, qx, qy, qz = cand[r, 0], cand[r, 1], cand[r, 2], cand[r, 3], cand[r, 4]
    i = k
    while i > 0 and (cand[i - 1, 0] > length or (cand[i - 1, 0] == length and cand[i - 1, 1] > f)):
        for c in range(5):
            cand[i, c] = cand[i - 1, c]
        i -= 1
    cand[i, 0], cand[i, 1], cand[i, 2], cand[i, 3], cand[i, 4] = length, f, qx, qy, qz
    return k + 1


@njit(cache=True)
def _grid_kernel(pr, fc, index, ab, ws, tags, anchors, soft, max_range, permittivity, out):
    """Fill the (N, M) outputs ``out`` = (cls, dist, path, crossed, kind, loss, pts)."""
    cls, dist, path, crossed, kind, loss, pts = out
    g, mp = index.grid, index.planes
    m = anchors.shape[0]
    planes = np.empty((m, mp.offset.shape[0], 8))
    n_planes = np.empty(m, np.int64)
    for j in range(m):
        n_planes[j] = anchor_planes(mp, anchors[j, 0], anchors[j, 1], max_range, planes[j])
    cand = np.empty((fc.shape[0], 5))
    face_hint = np.full((m, fc.shape[0]), -1, np.int64)
    q = 0
    tag_hint = -1  # kept from tag to tag: consecutive positions of a route share their blockers
    for i in range(tags.shape[0]):
        tx, ty, tz = tags[i, 0], tags[i, 1], tags[i, 2]
        for j in range(m):
            ax, ay, az = anchors[j, 0], anchors[j, 1], anchors[j, 2]
            d = math.sqrt((ax - tx) ** 2 + (ay - ty) ** 2 + (az - tz) ** 2)
            dist[i, j], crossed[i, j], path[i, j], loss[i, j] = d, np.nan, np.nan, np.nan
            pts[i, j, :] = np.nan
            cls[i, j], kind[i, j] = _OUT, _K_NONE
            if d > max_range:
                continue
            q += 1
            n, last, total = _bins_crossings(pr, g, ab, ws, q, j, tx, ty, tz, ax, ay, az)
            crossed[i, j] = total
            if n == 0 or (n == 1 and last <= soft):
                cls[i, j] = _LOS if n == 0 else _SOFT
                kind[i, j], path[i, j], loss[i, j] = _K_DIRECT, d, 0.0
                continue
            r, q, tag_hint = _best_bounce(pr, fc, index, ab, ws, q, j, planes[j], n_planes[j], tags[i],
                                          anchors[j], max_range, cand, face_hint[j], tag_hint)  # fmt: skip
            if r >= 0:
                f, length, qx, qy = int(cand[r, 1]), cand[r, 0], cand[r, 2], cand[r, 3]
                cls[i, j], kind[i, j], path[i, j] = _HARD, _K_R1, length
                pts[i, j, 0], pts[i, j, 1] = qx, qy
                loss[i, j] = bounce_loss_db(fc, f, tx, ty, tz, az, length, qx, qy, permittivity)


def grid_trace(
    scene: Scene,
    tags: np.ndarray,
    anchors: np.ndarray,
    soft_max_thickness_m: float,
    max_range_m: float,
    permittivity: float,
    cell_m: float = DEFAULT_CELL_M,
) -> tuple[np.ndarray, ...]:
    """(cls, dist, path, crossed, kind, loss, pts) for validated (N, 3) tags and (M, 3) anchors;
    ``pts`` is (N, M, 4) first and second interaction points. Called by
    :func:`forktrack.scene.trace_links` (``tracer="grid"``)."""
    index = trace_index(scene, cell_m)
    bins = bins_for(scene, anchors, max_range_m)
    n, m = tags.shape[0], anchors.shape[0]
    out = (
        np.empty((n, m), np.int8), np.empty((n, m)), np.empty((n, m)), np.empty((n, m)),
        np.empty((n, m), np.int8), np.empty((n, m)), np.empty((n, m, 4)),
    )  # fmt: skip
    _grid_kernel(scene.prism_table, scene.face_table, index, bins, grid_work(scene.n_prisms), tags, anchors,
                 float(soft_max_thickness_m), float(max_range_m), float(permittivity), out)  # fmt: skip
    return out
