"""Segment-against-prism clipping kernels shared by the link tracer and the indirect-path search.

Units metres, world frame (x, y floor, z up); prisms are rows of
:attr:`~forktrack.scene.building.Scene.prism_table` (columns :data:`~forktrack.scene.building.PRISM_COLUMNS`).

The segment P(t) = A + t (B − A), t ∈ [0, 1], is clipped against a prism (Liang–Barsky): in the
prism's local frame s(t) = (P(t) − c)·u, r(t) = (P(t) − c)·v are linear in t, so |s| ≤ a, |r| ≤ b
and 0 ≤ z(t) ≤ h each give a t-interval; their intersection [t_in, t_out] gives the traversed
length ℓ = (t_out − t_in)·|B − A|. A prism is *crossed* when ℓ > :data:`EPS_CROSS_M`.
"""

from __future__ import annotations

import math

from numba import njit

EPS_CROSS_M = 1e-9  #: a prism counts as crossed above this traversed length [m]
EPS_BOUNCE_M = 1e-6  #: length of each leg next to an interaction point left out of the leg check [m]


@njit(cache=True, inline="always")
def slab(p, d, lo, hi, t0, t1):
    """Intersect [t0, t1] with {t : lo ≤ p + t d ≤ hi}."""
    if d == 0.0:
        if p < lo or p > hi:
            return 1.0, 0.0
        return t0, t1
    ta = (lo - p) / d
    tb = (hi - p) / d
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)


@njit(cache=True, inline="always")
def clip_prism(pr, k, ax, ay, az, dx, dy, dz, t0, t1):
    """Parameter interval of segment A + t d, t ∈ [t0, t1], inside prism k (empty if t1 ≤ t0)."""
    rx = ax - pr[k, 0]
    ry = ay - pr[k, 1]
    ux, uy, vx, vy = pr[k, 2], pr[k, 3], pr[k, 4], pr[k, 5]
    t0, t1 = slab(rx * ux + ry * uy, dx * ux + dy * uy, -pr[k, 6], pr[k, 6], t0, t1)
    if t1 <= t0:
        return t0, t1
    t0, t1 = slab(rx * vx + ry * vy, dx * vx + dy * vy, -pr[k, 7], pr[k, 7], t0, t1)
    if t1 <= t0:
        return t0, t1
    return slab(az, dz, 0.0, pr[k, 8], t0, t1)


@njit(cache=True, inline="always")
def aabb_miss(pr, k, ax, ay, bx, by):
    """True when the 2-D bounds of segment A–B and prism k's footprint do not overlap."""
    miss_x = max(ax, bx) < pr[k, 9] or min(ax, bx) > pr[k, 11]
    return miss_x or max(ay, by) < pr[k, 10] or min(ay, by) > pr[k, 12]


@njit(cache=True, inline="always")
def insert_interval(tin, tout, n, t0, t1):
    """Insert [t0, t1] into the n intervals ``tin[:n]``, ``tout[:n]`` kept sorted by entry
    parameter (insertion sort: a link crosses a handful of prisms)."""
    i = n
    while i > 0 and tin[i - 1] > t0:
        tin[i] = tin[i - 1]
        tout[i] = tout[i - 1]
        i -= 1
    tin[i] = t0
    tout[i] = t1


@njit(cache=True, inline="always")
def union_length(tin, tout, n):
    """Length of the union of the n intervals sorted by entry parameter (overlaps counted once)."""
    total = 0.0
    if n > 0:
        lo, hi = tin[0], tout[0]
        for i in range(1, n):
            if tin[i] > hi:
                total += hi - lo
                lo, hi = tin[i], tout[i]
            elif tout[i] > hi:
                hi = tout[i]
        total += hi - lo
    return total


@njit(cache=True)
def direct_crossings(pr, ax, ay, az, bx, by, bz, tin, tout):
    """Clip A → B against all prisms: (number crossed, length in the single/last crossed prism,
    union length inside prisms) [m]. ``tin`` / ``tout`` are (P,) scratch arrays."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    n = 0
    last = 0.0
    for k in range(pr.shape[0]):
        if aabb_miss(pr, k, ax, ay, bx, by):
            continue
        t0, t1 = clip_prism(pr, k, ax, ay, az, dx, dy, dz, 0.0, 1.0)
        if (t1 - t0) * seg > EPS_CROSS_M:
            last = (t1 - t0) * seg
            insert_interval(tin, tout, n, t0, t1)
            n += 1
    return n, last, union_length(tin, tout, n) * seg


@njit(cache=True)
def clear_span(pr, ax, ay, az, bx, by, bz, t0, t1):
    """True when the part t ∈ [t0, t1] of segment A → B crosses no prism."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    for k in range(pr.shape[0]):
        if aabb_miss(pr, k, ax, ay, bx, by):
            continue
        c0, c1 = clip_prism(pr, k, ax, ay, az, dx, dy, dz, t0, t1)
        if (c1 - c0) * seg > EPS_CROSS_M:
            return False
    return True


@njit(cache=True)
def clear_leg(pr, ax, ay, az, bx, by, bz, skip_start, skip_end):
    """True when the leg A → B crosses no prism, leaving out :data:`EPS_BOUNCE_M` next to A
    (``skip_start``) and next to B (``skip_end``), where the leg touches its own face or edge."""
    seg = math.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
    e = EPS_BOUNCE_M / seg if seg > EPS_BOUNCE_M else 1.0
    t0 = e if skip_start else 0.0
    t1 = 1.0 - e if skip_end else 1.0
    return clear_span(pr, ax, ay, az, bx, by, bz, t0, t1)
