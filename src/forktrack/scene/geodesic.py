"""Multi-edge diffraction: the shortest path around the prisms (through doorways, round corridor
corners) as a chain of vertical-edge diffractions.

Units metres and dB, world frame (x, y floor, z up). The vertices are the prism corners (C = 4P,
corner 4k + j = start of face j of prism k). Two corners *see* each other when the segment between
them crosses no prism (1e-6 m next to each corner excluded); the two ends of one face always see
each other (the path runs along the face; only the other prisms are checked). Visibility is
tested on the floor plan (the plane z = 1 mm), where every prism blocks, whatever its height. The **corner
graph** holds the all-pairs shortest horizontal lengths D[i, j] over visible corner-to-corner
legs (Floyd–Warshall, once per scene) and the next hop of each shortest path.

For a link T → A whose direct path is blocked, the geodesic horizontal length is

    H = min over corners i seen by T, j seen by A of  |T − cᵢ| + D[i, j] + |c_j − A|,

the 3-D length L = √(H² + (z_A − z_T)²) (height linear along the unfolded path; every vertical edge
is taken to span the path's height). The shortest path bends only round obstacle corners, in the
direction that wraps them, so it is the taut string of the 2-D floor plan.

**Loss**: consecutive vertices on one prism (a wall end of finite thickness, a door jamb) form one
thick edge; each edge e contributes the ITU-R P.526 knife-edge loss J(ν) with its total bend θₑ and
the horizontal distances d₁, d₂ from the previous and to the next path point (T, another edge, A;
the Epstein–Peterson construction for several edges, P.526 §4.4.2), measured to the middle of a
thick edge. The total interaction loss is the sum over edges (:mod:`forktrack.scene.paths`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from forktrack.scene.clip import EPS_BOUNCE_M, EPS_CROSS_M, aabb_miss, clear_leg, clip_prism
from forktrack.scene.paths import edge_loss_db

#: height [m] of the horizontal plane on which corner visibility is tested: every prism blocks
PLAN_Z_M = 1e-3


@dataclass(frozen=True, eq=False)
class CornerGraph:
    """Visibility graph of a scene's prism corners (C of them) with all-pairs shortest paths."""

    corners: np.ndarray  #: (C, 2) corner positions [m]
    length_m: np.ndarray  #: (C, C) shortest horizontal corner-to-corner length [m]; inf if none
    next_hop: np.ndarray  #: (C, C) int64 next corner on the shortest path i → j (−1 if none)


@njit(cache=True)
def _clear_except(pr, skip, ax, ay, bx, by, z):
    """True when the horizontal segment A → B at height z crosses no prism other than ``skip``."""
    dx, dy = bx - ax, by - ay
    seg = math.sqrt(dx * dx + dy * dy)
    e = EPS_BOUNCE_M / seg if seg > EPS_BOUNCE_M else 1.0
    for k in range(pr.shape[0]):
        if k == skip or aabb_miss(pr, k, ax, ay, bx, by):
            continue
        c0, c1 = clip_prism(pr, k, ax, ay, z, dx, dy, 0.0, e, 1.0 - e)
        if (c1 - c0) * seg > EPS_CROSS_M:
            return False
    return True


@njit(cache=True)
def _build_graph(pr, fc, z_probe):
    c = fc.shape[0]
    dist = np.full((c, c), np.inf)
    nxt = np.full((c, c), -1, dtype=np.int64)
    for i in range(c):
        dist[i, i] = 0.0
        nxt[i, i] = i
        for j in range(i + 1, c):
            ki, kj = i // 4, j // 4
            ax, ay, bx, by = fc[i, 0], fc[i, 1], fc[j, 0], fc[j, 1]
            if ki == kj:
                if (j - i) % 2 == 0:  # diagonal through the prism
                    continue
                ok = _clear_except(pr, ki, ax, ay, bx, by, z_probe)
            else:
                ok = clear_leg(pr, ax, ay, z_probe, bx, by, z_probe, True, True)
            if ok:
                dist[i, j] = dist[j, i] = math.hypot(bx - ax, by - ay)
                nxt[i, j], nxt[j, i] = j, i
    for m in range(c):
        for i in range(c):
            if dist[i, m] == np.inf:
                continue
            for j in range(c):
                alt = dist[i, m] + dist[m, j]
                if alt < dist[i, j]:
                    dist[i, j] = alt
                    nxt[i, j] = nxt[i, m]
    return dist, nxt


def corner_graph(prism_table: np.ndarray, face_table: np.ndarray) -> CornerGraph:
    """Build the :class:`CornerGraph` of a scene's kernel tables (visibility on the floor plan)."""
    dist, nxt = _build_graph(prism_table, face_table, PLAN_Z_M)
    corners = np.ascontiguousarray(face_table[:, 0:2])
    for a in (corners, dist, nxt):
        a.flags.writeable = False
    return CornerGraph(corners=corners, length_m=dist, next_hop=nxt)


@njit(cache=True)
def visible_corners(pr, fc, front, px, py, out):
    """Corners seen from the point P = (px, py) on the floor plan into ``out`` (C,) bool: its own
    prism by the front test (``front``: P's front distances to every face), the others by clipping
    the leg P → corner."""
    pz = PLAN_Z_M
    for i in range(fc.shape[0]):
        k, j = i // 4, i % 4
        f_prev = 4 * k + (j + 3) % 4
        out[i] = (front[f_prev] > 0.0 or front[i] > 0.0) and clear_leg(
            pr, px, py, pz, fc[i, 0], fc[i, 1], pz, False, True
        )


@njit(cache=True)
def _path_loss(fc, nxt, i, j, tx, ty, ax, ay, wavelength, pts):
    """Knife-edge loss [dB] of the chain T → cᵢ → … → c_j → A (module docstring); ``pts`` is a
    (C + 2, 2) scratch array. Returns (loss, number of path points)."""
    pts[0, 0], pts[0, 1] = tx, ty
    n = 1
    v = i
    while True:
        pts[n, 0], pts[n, 1] = fc[v, 0], fc[v, 1]
        n += 1
        if v == j:
            break
        v = nxt[v, j]
    pts[n, 0], pts[n, 1] = ax, ay
    n += 1
    loss = 0.0
    s = 1
    prism = np.empty(n, dtype=np.int64)
    v = i
    for m in range(1, n - 1):
        prism[m] = v // 4
        if v != j:
            v = nxt[v, j]
    while s < n - 1:
        e = s
        while e + 1 < n - 1 and prism[e + 1] == prism[s]:
            e += 1
        bend = 0.0
        inner = 0.0
        for m in range(s, e + 1):
            ux, uy = pts[m, 0] - pts[m - 1, 0], pts[m, 1] - pts[m - 1, 1]
            wx, wy = pts[m + 1, 0] - pts[m, 0], pts[m + 1, 1] - pts[m, 1]
            bend += abs(math.atan2(ux * wy - uy * wx, ux * wx + uy * wy))
            if m < e:
                inner += math.hypot(wx, wy)
        d1 = math.hypot(pts[s, 0] - pts[s - 1, 0], pts[s, 1] - pts[s - 1, 1]) + 0.5 * inner
        d2 = math.hypot(pts[e + 1, 0] - pts[e, 0], pts[e + 1, 1] - pts[e, 1]) + 0.5 * inner
        loss += edge_loss_db(bend, d1, d2, wavelength)
        s = e + 1
    return loss, n


@njit(cache=True)
def anchor_tail(fc, dist, vis_a, ax, ay, tail, last):
    """For every corner i, the shortest horizontal length from cᵢ to A over the corners A sees,
    tail[i] = min_j D[i, j] + |c_j − A| [m] (∞ if none), and that last corner j (``last``)."""
    c = fc.shape[0]
    for i in range(c):
        tail[i] = np.inf
        last[i] = -1
    for j in range(c):
        if not vis_a[j]:
            continue
        h_a = math.hypot(ax - fc[j, 0], ay - fc[j, 1])
        for i in range(c):
            h = dist[i, j] + h_a
            if h < tail[i]:
                tail[i], last[i] = h, j


@njit(cache=True)
def best_geodesic(pr, fc, nxt, tag, anc, opts, best_m, out, front_t, tail, last, key, pts):
    """The geodesic diffraction chain of a blocked link if its metric beats ``best_m``; writes
    (metric, length, loss, first corner x, y, last corner x, y) to ``out``; returns the new best
    metric. ``front_t``: the tag's front distances; ``tail`` / ``last``: :func:`anchor_tail` of the
    anchor; ``key`` (C,) and ``pts`` (C + 2, 2) scratch. The first corner is the one minimising
    |T − cᵢ| + tail[i] among the corners T sees; visibility is clipped lazily, in that order."""
    tx, ty, tz, ax, ay, az = tag[0], tag[1], tag[2], anc[0], anc[1], anc[2]
    c = fc.shape[0]
    for i in range(c):
        k, j = i // 4, i % 4
        own = front_t[4 * k + (j + 3) % 4] > 0.0 or front_t[i] > 0.0  # T outside its own prism
        key[i] = math.hypot(fc[i, 0] - tx, fc[i, 1] - ty) + tail[i] if own else np.inf
    bi = -1
    while True:
        i_min, h_best = -1, np.inf
        for i in range(c):
            if key[i] < h_best:
                i_min, h_best = i, key[i]
        if i_min < 0:
            return best_m
        if clear_leg(pr, tx, ty, PLAN_Z_M, fc[i_min, 0], fc[i_min, 1], PLAN_Z_M, False, True):
            bi = i_min
            break
        key[i_min] = np.inf
    bj = last[bi]
    length = math.sqrt(h_best * h_best + (az - tz) ** 2)
    if length > opts.max_range_m or 20.0 * math.log10(length) >= best_m:
        return best_m
    loss, n = _path_loss(fc, nxt, bi, bj, tx, ty, ax, ay, opts.wavelength_m, pts)
    metric = 20.0 * math.log10(length) + opts.loss_weight * loss
    if metric >= best_m:
        return best_m
    out[0], out[1], out[2] = metric, length, loss
    out[3], out[4], out[5], out[6] = pts[1, 0], pts[1, 1], pts[n - 2, 0], pts[n - 2, 1]
    return metric
