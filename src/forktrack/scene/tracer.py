"""UWB link tracer: classify every tag–anchor link as LOS / NLOS-soft / NLOS-hard / out (paper §3).

Units metres, frames world (x, y floor, z up); obstacles are the vertical prisms of a
:class:`~forktrack.scene.building.Scene`.

**Direct path.** The segment P(t) = T + t (A − T), t ∈ [0, 1], from tag T to anchor A is clipped
against every prism (Liang–Barsky): in the prism's local frame s(t) = (P(t) − c)·u, r(t) = (P(t) − c)·v
are linear in t, so |s| ≤ a, |r| ≤ b and 0 ≤ z(t) ≤ h each give a t-interval; their intersection
[t_in, t_out] gives the traversed length ℓ = (t_out − t_in)·|A − T|. A prism is *crossed* when
ℓ > 1e-9 m. ``crossed_m`` is the length of the union of the crossed intervals (overlapping
prisms are not double-counted).

- no prism crossed → LOS, path = d = |A − T|;
- exactly one crossed with ℓ ≤ ``soft_max_thickness_m`` → NLOS-soft, path = d;
- otherwise → single specular bounce search (below); none valid → OUT.

**Bounce (image method).** A vertical face with line point p₀, outward unit normal n reflects only
when both δ_T = (T − p₀)·n > 0 and δ_A = (A − p₀)·n > 0 (2-D). The image anchor is
A' = A − 2 δ_A n; the unfolded 2-D segment T → A' crosses the line at s = δ_T / (δ_T + δ_A), giving
the bounce point Q = T + s (A' − T), which must lie on the face segment. Its height
z_Q = z_T + s (z_A − z_T) must lie in [0, h_prism]. Path length L = √(|A' − T|² + (z_A − z_T)²).
Both legs T → Q and Q → A must cross no prism (the 1e-6 m next to Q is excluded so a leg never
hits its own face). Candidates are visited in increasing L; the first with both legs clear wins
→ NLOS-hard.

**Range.** Any link whose path length exceeds ``max_range_m`` is OUT (path NaN). Since a bounce
path is never shorter than d, a link with d > max_range_m is OUT without a bounce search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from forktrack.scene.building import Scene
from forktrack.streams import LinkClass

EPS_CROSS_M = 1e-9  #: a prism counts as crossed above this traversed length [m]
EPS_BOUNCE_M = 1e-6  #: length of each leg next to the bounce point left out of the leg check [m]

_LOS = np.int8(LinkClass.LOS)
_SOFT = np.int8(LinkClass.NLOS_SOFT)
_HARD = np.int8(LinkClass.NLOS_HARD)
_OUT = np.int8(LinkClass.OUT)


@dataclass(frozen=True, eq=False)
class LinkTrace:
    """Result of :func:`trace_links` for N tag positions × M anchors."""

    link_class: np.ndarray  #: (N, M) int8 :class:`LinkClass` codes
    distance_m: np.ndarray  #: (N, M) direct 3-D tag–anchor distance [m]
    path_m: np.ndarray  #: (N, M) propagation path length [m]; NaN for OUT
    crossed_m: np.ndarray  #: (N, M) 3-D length of the direct segment inside obstacles [m]
    bounce_xy: np.ndarray  #: (N, M, 2) 2-D reflection point [m] for NLOS-hard, NaN otherwise

    @property
    def shape(self) -> tuple[int, int]:
        return self.link_class.shape  # type: ignore[return-value]

    def class_counts(self) -> np.ndarray:
        """(4,) int64 number of links per :class:`LinkClass` code."""
        return np.bincount(self.link_class.ravel().astype(np.int64), minlength=4)[:4]


@njit(cache=True, inline="always")
def _slab(p, d, lo, hi, t0, t1):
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
def _clip(pr, k, ax, ay, az, dx, dy, dz, t0, t1):
    """Parameter interval of segment A + t d, t ∈ [t0, t1], inside prism k (empty if t1 ≤ t0)."""
    rx = ax - pr[k, 0]
    ry = ay - pr[k, 1]
    ux, uy, vx, vy = pr[k, 2], pr[k, 3], pr[k, 4], pr[k, 5]
    t0, t1 = _slab(rx * ux + ry * uy, dx * ux + dy * uy, -pr[k, 6], pr[k, 6], t0, t1)
    if t1 <= t0:
        return t0, t1
    t0, t1 = _slab(rx * vx + ry * vy, dx * vx + dy * vy, -pr[k, 7], pr[k, 7], t0, t1)
    if t1 <= t0:
        return t0, t1
    return _slab(az, dz, 0.0, pr[k, 8], t0, t1)


@njit(cache=True, inline="always")
def _aabb_miss(pr, k, ax, ay, bx, by):
    """True when the 2-D bounds of segment A–B and prism k's footprint do not overlap."""
    miss_x = max(ax, bx) < pr[k, 9] or min(ax, bx) > pr[k, 11]
    return miss_x or max(ay, by) < pr[k, 10] or min(ay, by) > pr[k, 12]


@njit(cache=True)
def _direct(pr, ax, ay, az, bx, by, bz, tin, tout):
    """Clip A → B against all prisms: (number crossed, length in the single/last crossed prism,
    union length inside prisms) [m]. ``tin`` / ``tout`` are (P,) scratch arrays."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    n = 0
    last = 0.0
    for k in range(pr.shape[0]):
        if _aabb_miss(pr, k, ax, ay, bx, by):
            continue
        t0, t1 = _clip(pr, k, ax, ay, az, dx, dy, dz, 0.0, 1.0)
        if (t1 - t0) * seg > EPS_CROSS_M:
            last = (t1 - t0) * seg
            i = n  # insertion sort by entry parameter
            while i > 0 and tin[i - 1] > t0:
                tin[i] = tin[i - 1]
                tout[i] = tout[i - 1]
                i -= 1
            tin[i] = t0
            tout[i] = t1
            n += 1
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
    return n, last, total * seg


@njit(cache=True)
def _clear(pr, ax, ay, az, bx, by, bz, t0, t1):
    """True when the part t ∈ [t0, t1] of segment A → B crosses no prism."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    seg = math.sqrt(dx * dx + dy * dy + dz * dz)
    for k in range(pr.shape[0]):
        if _aabb_miss(pr, k, ax, ay, bx, by):
            continue
        c0, c1 = _clip(pr, k, ax, ay, az, dx, dy, dz, t0, t1)
        if (c1 - c0) * seg > EPS_CROSS_M:
            return False
    return True


@njit(cache=True)
def _candidates(fc, tx, ty, tz, ax, ay, az, max_range, cl, cq):
    """Image-method bounce candidates on every face: writes path lengths to ``cl`` (inf when the
    face gives none or the path exceeds ``max_range``) and bounce points (x, y, z) to ``cq``."""
    dz = az - tz
    for f in range(fc.shape[0]):
        cl[f] = np.inf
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
            cl[f] = length
            cq[f, 0], cq[f, 1], cq[f, 2] = qx, qy, qz


@njit(cache=True)
def _best_bounce(pr, fc, tx, ty, tz, ax, ay, az, max_range, cl, cq):
    """Index of the shortest candidate face with both legs clear, or −1."""
    _candidates(fc, tx, ty, tz, ax, ay, az, max_range, cl, cq)
    while True:
        best = -1
        best_len = np.inf
        for f in range(fc.shape[0]):
            if cl[f] < best_len:
                best_len = cl[f]
                best = f
        if best < 0:
            return -1
        qx, qy, qz = cq[best, 0], cq[best, 1], cq[best, 2]
        l1 = math.sqrt((qx - tx) ** 2 + (qy - ty) ** 2 + (qz - tz) ** 2)
        l2 = math.sqrt((ax - qx) ** 2 + (ay - qy) ** 2 + (az - qz) ** 2)
        e1 = EPS_BOUNCE_M / l1 if l1 > EPS_BOUNCE_M else 1.0
        e2 = EPS_BOUNCE_M / l2 if l2 > EPS_BOUNCE_M else 1.0
        if _clear(pr, tx, ty, tz, qx, qy, qz, 0.0, 1.0 - e1) and _clear(pr, qx, qy, qz, ax, ay, az, e2, 1.0):
            return best
        cl[best] = np.inf


@njit(cache=True)
def _trace_kernel(pr, fc, tags, anchors, soft_max, max_range, cls, dist, path, crossed, bounce):
    """Fill the (N, M) outputs for every tag row × anchor row (see module docstring)."""
    tin = np.empty(pr.shape[0])
    tout = np.empty(pr.shape[0])
    cl = np.empty(fc.shape[0])
    cq = np.empty((fc.shape[0], 3))
    for i in range(tags.shape[0]):
        tx, ty, tz = tags[i, 0], tags[i, 1], tags[i, 2]
        for j in range(anchors.shape[0]):
            ax, ay, az = anchors[j, 0], anchors[j, 1], anchors[j, 2]
            d = math.sqrt((ax - tx) ** 2 + (ay - ty) ** 2 + (az - tz) ** 2)
            n, last, total = _direct(pr, tx, ty, tz, ax, ay, az, tin, tout)
            dist[i, j] = d
            crossed[i, j] = total
            path[i, j] = np.nan
            bounce[i, j, 0] = np.nan
            bounce[i, j, 1] = np.nan
            cls[i, j] = _OUT
            if d > max_range:
                continue
            if n == 0 or (n == 1 and last <= soft_max):
                cls[i, j] = _LOS if n == 0 else _SOFT
                path[i, j] = d
                continue
            f = _best_bounce(pr, fc, tx, ty, tz, ax, ay, az, max_range, cl, cq)
            if f >= 0:
                cls[i, j] = _HARD
                path[i, j] = cl[f]
                bounce[i, j, 0] = cq[f, 0]
                bounce[i, j, 1] = cq[f, 1]


def _as_points(a: np.ndarray, name: str, allow_single: bool) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if allow_single and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        shapes = "(3,) or (N, 3)" if allow_single else "(M, 3)"
        raise ValueError(f"{name} must have shape {shapes}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return np.ascontiguousarray(arr)


def trace_links(
    scene: Scene,
    tag_xyz: np.ndarray,
    anchors_xyz: np.ndarray,
    *,
    soft_max_thickness_m: float = 0.25,
    max_range_m: float = 14.0,
) -> LinkTrace:
    """Classify every (tag position, anchor) link and compute its path length.

    ``tag_xyz`` is (N, 3) world positions [m] (a single (3,) position is treated as N = 1, so the
    outputs are (1, M)); ``anchors_xyz`` is (M, 3) [m]. ``soft_max_thickness_m`` [m] is the
    largest single-obstacle traversal still classed NLOS-soft, ``max_range_m`` [m] the longest
    path that is not OUT. Rules and equations: module docstring.
    """
    tags = _as_points(tag_xyz, "tag_xyz", allow_single=True)
    anchors = _as_points(anchors_xyz, "anchors_xyz", allow_single=False)
    if not soft_max_thickness_m >= 0.0:
        raise ValueError(f"soft_max_thickness_m must be >= 0, got {soft_max_thickness_m}")
    if not max_range_m > 0.0:
        raise ValueError(f"max_range_m must be > 0, got {max_range_m}")
    n, m = tags.shape[0], anchors.shape[0]
    cls = np.empty((n, m), dtype=np.int8)
    dist = np.empty((n, m))
    path = np.empty((n, m))
    crossed = np.empty((n, m))
    bounce = np.empty((n, m, 2))
    _trace_kernel(
        scene.prism_table,
        scene.face_table,
        tags,
        anchors,
        float(soft_max_thickness_m),
        float(max_range_m),
        cls,
        dist,
        path,
        crossed,
        bounce,
    )
    return LinkTrace(link_class=cls, distance_m=dist, path_m=path, crossed_m=crossed, bounce_xy=bounce)
