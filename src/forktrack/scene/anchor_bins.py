"""Per-anchor angular bins of prisms: which prisms a segment ending at a fixed anchor can cross.

Units metres and radians, world frame (x, y floor, z up); prisms as in
:mod:`forktrack.scene.building`.

Anchors are fixed while tags move, so for every anchor A the directions around it are cut into
B equal bins, bin(θ) = ⌊(θ + π) B / 2π⌋ with θ = atan2(y − y_A, x − x_A). A prism within range R
of A (2-D distance ρ_k from A to its footprint ≤ R) is listed in every bin that its angular extent
overlaps: the extent of its four corners around the direction of its centre, widened by
:data:`WIDEN_RAD` (the whole circle when A is within 1e-6 m of the footprint). The entries of a
bin are sorted by ρ_k.

A segment from A to a point X at 2-D distance ρ in direction θ lies on the ray of direction θ,
so only prisms of bin(θ) can cross it, and only those with ρ_k ≤ ρ (+1e-9 m): the scan stops at
the first farther entry. The prisms found are then clipped with the brute-force arithmetic, so
this is a filter only; for ρ < :data:`MIN_RHO_M` (X straight below or above A, where θ is
meaningless) the caller uses another walk.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

WIDEN_RAD = 1e-9  #: widening of a prism's angular extent [rad]
MIN_RHO_M = 1e-6  #: below this 2-D distance from the anchor the bins are not used [m]
N_BINS = 2048  #: angular bins per anchor


class AnchorBins(NamedTuple):
    """Anchor j's bin b holds entries start[j B + b] : start[j B + b + 1] (prism, ρ_k)."""

    n_bins: int
    start: np.ndarray  #: (M B + 1,) int64 CSR offsets
    prism: np.ndarray  #: (E,) int64 prism index
    rho: np.ndarray  #: (E,) 2-D distance from the anchor to the prism's footprint [m]


@njit(cache=True, inline="always")
def bin_of(theta, n_bins):
    """Bin index of direction θ ∈ [−π, π] (unwrapped angles map modulo B)."""
    return math.floor((theta + math.pi) * (n_bins / (2.0 * math.pi)))


@njit(cache=True)
def _extent(pr, k, ax, ay):
    """(ρ_k, θ_lo, θ_hi) of prism k seen from (ax, ay); θ_lo = −inf for the whole circle."""
    rx, ry = ax - pr[k, 0], ay - pr[k, 1]
    s = rx * pr[k, 2] + ry * pr[k, 3]
    r = rx * pr[k, 4] + ry * pr[k, 5]
    rho = math.hypot(max(abs(s) - pr[k, 6], 0.0), max(abs(r) - pr[k, 7], 0.0))
    if rho < 1e-6:
        return rho, -np.inf, np.inf
    tc = math.atan2(pr[k, 1] - ay, pr[k, 0] - ax)
    lo, hi = np.inf, -np.inf
    for cs in (-1.0, 1.0):
        for cr in (-1.0, 1.0):
            x = pr[k, 0] + cs * pr[k, 6] * pr[k, 2] + cr * pr[k, 7] * pr[k, 4]
            y = pr[k, 1] + cs * pr[k, 6] * pr[k, 3] + cr * pr[k, 7] * pr[k, 5]
            d = math.atan2(y - ay, x - ax) - tc
            if d > math.pi:
                d -= 2.0 * math.pi
            elif d < -math.pi:
                d += 2.0 * math.pi
            lo, hi = min(lo, d), max(hi, d)
    return rho, tc + lo - WIDEN_RAD, tc + hi + WIDEN_RAD


@njit(cache=True)
def _bins_range(lo, hi, n_bins):
    if lo == -np.inf:
        return 0, n_bins - 1
    return bin_of(lo, n_bins), bin_of(hi, n_bins)


@njit(cache=True)
def build_anchor_bins(pr, anchors, max_range, n_bins):
    """:class:`AnchorBins` fields (start, prism, rho) for the (M, 3) anchors."""
    m, p = anchors.shape[0], pr.shape[0]
    counts = np.zeros(m * n_bins + 1, np.int64)
    ext = np.empty((m, p, 3))
    for j in range(m):
        for k in range(p):
            rho, lo, hi = _extent(pr, k, anchors[j, 0], anchors[j, 1])
            ext[j, k, 0], ext[j, k, 1], ext[j, k, 2] = rho, lo, hi
            if rho > max_range + 1e-9:
                continue
            b0, b1 = _bins_range(lo, hi, n_bins)
            for b in range(b0, min(b1, b0 + n_bins - 1) + 1):
                counts[j * n_bins + (b % n_bins) + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    prism = np.empty(start[-1], np.int64)
    dist = np.empty(start[-1])
    for j in range(m):
        for k in range(p):
            if ext[j, k, 0] > max_range + 1e-9:
                continue
            b0, b1 = _bins_range(ext[j, k, 1], ext[j, k, 2], n_bins)
            for b in range(b0, min(b1, b0 + n_bins - 1) + 1):
                c = j * n_bins + (b % n_bins)
                e = fill[c]
                while e > start[c] and dist[e - 1] > ext[j, k, 0]:  # insertion by ρ
                    prism[e], dist[e] = prism[e - 1], dist[e - 1]
                    e -= 1
                prism[e], dist[e] = k, ext[j, k, 0]
                fill[c] += 1
    return start, prism, dist


def anchor_bins(pr: np.ndarray, anchors: np.ndarray, max_range_m: float, n_bins: int = N_BINS) -> AnchorBins:
    """Angular bins of the prisms ``pr`` (prism table) within ``max_range_m`` of each anchor."""
    start, prism, rho = build_anchor_bins(pr, anchors, float(max_range_m), int(n_bins))
    return AnchorBins(int(n_bins), start, prism, rho)


@njit(cache=True, inline="always")
def bin_span(ab, j, ax, ay, x, y):
    """(first, last) entries of anchor j's bin towards (x, y) (at least :data:`MIN_RHO_M` away)."""
    c = j * ab.n_bins + bin_of(math.atan2(y - ay, x - ax), ab.n_bins) % ab.n_bins
    return ab.start[c], ab.start[c + 1]
