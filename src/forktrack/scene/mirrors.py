"""Mirror planes: the scene's faces grouped by the vertical plane they lie in (issue 13).

Units metres, world frame (x, y floor, z up); faces as in :mod:`forktrack.scene.building`.

In a rack hall most faces are coplanar (every rack front is one plane made of many pallet
faces), so the image method of :mod:`forktrack.scene.image` can be run per *plane* instead of
per face: the image of the anchor in plane p (unit normal n, offset c = p₀·n) is
A'ₚ = A − 2 δ_A n with δ_A = A·n − c, the specular point is Qₚ = T + s (A'ₚ − T) with
s = δ_T / (δ_T + δ_A), and only the faces of p whose extent along the tangent t = (−n_y, n_x)
contains t·Qₚ can give a bounce. Those faces are then evaluated exactly by
:func:`~forktrack.scene.image.face_bounce`, so the candidates are the brute-force tracer's own
numbers; the plane is only a filter, and every filter is conservative:

- faces are grouped when n agrees to 1e-12 and c to 1e-9 m (keys rounded to those steps), so a
  face's own δ differs from the plane's by ≲ 1e-9 m at hall scale;
- a plane is skipped when δ_T or δ_A ≤ −:data:`TOL_FRONT_M`, when δ_T + δ_A (a lower bound of
  the unfolded length) exceeds R + TOL_FRONT_M, or when √(|A'ₚ − T|² + Δz²) > R + TOL_FRONT_M;
- the faces whose tangent interval is within :data:`TOL_ALONG_M` of t·Qₚ are evaluated; when
  δ_T + δ_A < :data:`DEGENERATE_M` (tag and anchor both next to the plane, where s is
  ill-conditioned) every face of the plane is evaluated.

Per anchor (anchors are fixed, tags move) the planes that face the anchor within range R are
listed once with the anchor's image: δ_A > −TOL_FRONT_M, δ_A ≤ R + TOL_FRONT_M, and the 2-D distance
from A to the plane's extent ≤ R + TOL_FRONT_M (a bounce point lies within R of both ends).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from forktrack.scene.building import Scene
from forktrack.scene.image import face_bounce

TOL_FRONT_M = 1e-6  #: slack of the plane-level front and range tests [m]
TOL_ALONG_M = 1e-3  #: slack of the specular point along a plane [m] (error bound ≈ 1.3e-7·R)
DEGENERATE_M = 0.01  #: below this δ_T + δ_A [m] every face of the plane is evaluated


class MirrorPlanes(NamedTuple):
    """Faces grouped by plane: plane p holds entries start[p] : start[p+1], sorted by ``lo``."""

    normal: np.ndarray  #: (NP, 2) unit normal of the plane (its first face's)
    offset: np.ndarray  #: (NP,) c = p₀·n [m]
    span: np.ndarray  #: (NP, 2) tangent extent (min lo, max hi) of the plane's faces [m]
    start: np.ndarray  #: (NP + 1,) int64 CSR offsets
    face: np.ndarray  #: (K,) int64 face index of each entry
    lo: np.ndarray  #: (K,) tangent coordinate t·P of the face's lower end [m]
    hi: np.ndarray  #: (K,) upper end [m]
    reach: np.ndarray  #: (K,) running max of ``hi`` within the plane (for overlapping faces)


def mirror_planes(scene: Scene) -> MirrorPlanes:
    """Group the scene's faces into planes (module docstring)."""
    fc = scene.face_table
    n = fc[:, 4:6]
    c = fc[:, 0] * fc[:, 4] + fc[:, 1] * fc[:, 5]
    key = np.column_stack([np.round(n[:, 0] * 1e12), np.round(n[:, 1] * 1e12), np.round(c * 1e9)])
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    normal, offset = n[first], c[first]
    tx, ty = -normal[inv, 1], normal[inv, 0]  # tangent of each face's plane
    t0 = fc[:, 0] * tx + fc[:, 1] * ty
    t1 = fc[:, 2] * tx + fc[:, 3] * ty
    lo, hi = np.minimum(t0, t1), np.maximum(t0, t1)
    order = np.lexsort((lo, inv))
    counts = np.bincount(inv, minlength=first.shape[0])
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    lo_s, hi_s = lo[order], hi[order]
    reach = hi_s.copy()
    span = np.empty((first.shape[0], 2))
    for p in range(first.shape[0]):
        sl = slice(start[p], start[p + 1])
        reach[sl] = np.maximum.accumulate(hi_s[sl])
        span[p] = lo_s[sl].min(), hi_s[sl].max()
    return MirrorPlanes(
        np.ascontiguousarray(normal), np.ascontiguousarray(offset), span, start,
        order.astype(np.int64), np.ascontiguousarray(lo_s), np.ascontiguousarray(hi_s), reach,
    )  # fmt: skip


@njit(cache=True)
def anchor_planes(mp, ax, ay, max_range, out):
    """Planes facing the anchor (ax, ay) within range → rows of ``out`` (NP, 8): n_x, n_y, c, δ_A,
    image x, image y, first and end entry; returns the row count."""
    n = 0
    reach = max_range + TOL_FRONT_M
    for p in range(mp.offset.shape[0]):
        nx, ny = mp.normal[p, 0], mp.normal[p, 1]
        d_a = ax * nx + ay * ny - mp.offset[p]
        if d_a <= -TOL_FRONT_M or d_a > reach:
            continue
        ta = -ny * ax + nx * ay
        gap = max(0.0, mp.span[p, 0] - ta, ta - mp.span[p, 1])
        if d_a * d_a + gap * gap > reach * reach:
            continue
        out[n, 0], out[n, 1], out[n, 2], out[n, 3] = nx, ny, mp.offset[p], d_a
        out[n, 4], out[n, 5] = ax - 2.0 * d_a * nx, ay - 2.0 * d_a * ny
        out[n, 6], out[n, 7] = mp.start[p], mp.start[p + 1]
        n += 1
    return n


@njit(cache=True)
def plane_bounces(mp, fc, planes, n_planes, tx, ty, tz, ax, ay, az, max_range, cand):
    """Exact bounce candidates (:func:`~forktrack.scene.image.face_bounce`) on the faces that the
    anchor's planes (rows of :func:`anchor_planes`) can reflect on → rows of ``cand``
    (length, face, qx, qy, qz), in no particular order; returns the row count."""
    k = 0
    reach = max_range + TOL_FRONT_M
    dz = az - tz
    for r in range(n_planes):
        nx, ny, d_a = planes[r, 0], planes[r, 1], planes[r, 3]
        d_t = tx * nx + ty * ny - planes[r, 2]
        if d_t <= -TOL_FRONT_M or d_t + d_a > reach:
            continue
        ix, iy = planes[r, 4], planes[r, 5]
        if (ix - tx) ** 2 + (iy - ty) ** 2 + dz * dz > reach * reach:
            continue
        e0, e1 = int(planes[r, 6]), int(planes[r, 7])
        tq = 0.0
        wide = d_t + d_a < DEGENERATE_M
        if not wide:
            s = d_t / (d_t + d_a)
            tq = -ny * (tx + s * (ix - tx)) + nx * (ty + s * (iy - ty))
            e1 = _upper(mp.lo, e0, e1, tq + TOL_ALONG_M)
        for e in range(e1 - 1, e0 - 1, -1):
            if not wide and mp.reach[e] < tq - TOL_ALONG_M:
                break
            f = mp.face[e]
            length, qx, qy, qz = face_bounce(fc, f, tx, ty, tz, ax, ay, az, max_range)
            if length < np.inf:
                cand[k, 0], cand[k, 1], cand[k, 2], cand[k, 3], cand[k, 4] = length, f, qx, qy, qz
                k += 1
    return k


@njit(cache=True, inline="always")
def _upper(lo, e0, e1, x):
    """First entry in [e0, e1) with lo > x (binary search; ``lo`` sorted there)."""
    while e0 < e1:
        mid = (e0 + e1) // 2
        if lo[mid] <= x:
            e0 = mid + 1
        else:
            e1 = mid
    return e0
