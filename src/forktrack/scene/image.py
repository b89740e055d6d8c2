"""The image method on one vertical face: the single specular bounce of a tag–anchor link.

Units metres, world frame (x, y floor, z up); faces are rows of
:attr:`~forktrack.scene.building.Scene.face_table` (p0x, p0y, p1x, p1y, nx, ny, h).

A face with line point p₀ and outward unit normal n reflects only when both δ_T = (T − p₀)·n > 0
and δ_A = (A − p₀)·n > 0 (2-D). The image anchor is A' = A − 2 δ_A n; the unfolded 2-D segment
T → A' crosses the face's line at s = δ_T / (δ_T + δ_A), giving the bounce point
Q = T + s (A' − T). Q must lie on the face segment, w = (Q − p₀)·(p₁ − p₀) / |p₁ − p₀|² ∈ [0, 1],
and its height z_Q = z_T + s (z_A − z_T) in [0, h]. Path length L = √(|A' − T|² + (z_A − z_T)²),
kept when L ≤ the maximum range. Its Fresnel loss (:func:`~forktrack.scene.paths.reflection_loss_db`)
takes the 3-D incidence cosine cos θ = (δ_T / |Q − T|₂) · (H / L), H = √(L² − (z_A − z_T)²).

Every tracer (brute force, grid) evaluates a face through :func:`face_bounce`, so their
candidates are the same floating-point numbers.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from forktrack.scene.paths import reflection_loss_db


@njit(cache=True, inline="always")
def face_bounce(fc, f, tx, ty, tz, ax, ay, az, max_range):
    """(L, qx, qy, qz) of the bounce T → face f → A [m]; L = inf when the face gives none or
    L > ``max_range``."""
    p0x, p0y, nx, ny = fc[f, 0], fc[f, 1], fc[f, 4], fc[f, 5]
    d_t = (tx - p0x) * nx + (ty - p0y) * ny
    d_a = (ax - p0x) * nx + (ay - p0y) * ny
    if d_t <= 0.0 or d_a <= 0.0:
        return np.inf, 0.0, 0.0, 0.0
    dz = az - tz
    s = d_t / (d_t + d_a)
    ix = ax - 2.0 * d_a * nx
    iy = ay - 2.0 * d_a * ny
    qx = tx + s * (ix - tx)
    qy = ty + s * (iy - ty)
    ex, ey = fc[f, 2] - p0x, fc[f, 3] - p0y
    w = ((qx - p0x) * ex + (qy - p0y) * ey) / (ex * ex + ey * ey)
    qz = tz + s * dz
    if w < 0.0 or w > 1.0 or qz < 0.0 or qz > fc[f, 6]:
        return np.inf, 0.0, 0.0, 0.0
    length = math.sqrt((ix - tx) ** 2 + (iy - ty) ** 2 + dz * dz)
    if length <= max_range:
        return length, qx, qy, qz
    return np.inf, 0.0, 0.0, 0.0


@njit(cache=True, inline="always")
def bounce_loss_db(fc, f, tx, ty, tz, az, length, qx, qy, permittivity):
    """Fresnel loss [dB] of the bounce on face f at (qx, qy) with path length ``length`` [m]."""
    d_t = (tx - fc[f, 0]) * fc[f, 4] + (ty - fc[f, 1]) * fc[f, 5]
    h1 = math.hypot(qx - tx, qy - ty)
    h_tot = math.sqrt(max(length * length - (az - tz) ** 2, 0.0))
    cos_t = d_t / h1 * h_tot / length if h1 > 0.0 else 1.0
    return reflection_loss_db(cos_t, permittivity)
