"""Indirect propagation paths beyond one bounce: second-order specular reflections and diffraction
around vertical prism edges (wall ends, door jambs, rack corners), with their interaction losses.

Units metres and dB, world frame (x, y floor, z up); prisms and faces as in
:mod:`forktrack.scene.building`. Every path is a polyline T → X₁ → … → A whose 2-D unfolded
horizontal length is H; the height along it is linear in the unfolded horizontal distance (the
shortest path over vertical walls and edges), so the 3-D length is L = √(H² + (z_A − z_T)²). A
reflection point at unfolded distance h sits at z = z_T + (h / H)(z_A − z_T), which must lie in
[0, h_prism] of its face; vertical edges are taken to span the path's height.

**Second-order reflection** (image of an image) on faces f₁ (first) and f₂ (second) of different
prisms (a ray leaving a convex prism's face cannot reach another face of the same prism):
A must be in front of f₂ (δ = (A − p₀)·n > 0), A' = A − 2δ_A n₂; T and A' in front of f₁,
A'' = A' − 2δ_A' n₁. Q₁ = T + s₁(A'' − T), s₁ = δ_T / (δ_T + δ_A'), must lie on f₁; Q₁ in front of
f₂, Q₂ = Q₁ + s₂(A' − Q₁), s₂ = δ_Q₁ / (δ_Q₁ + δ_A), must lie on f₂. H = |A'' − T|.
The three legs T → Q₁ → Q₂ → A must cross no prism (1e-6 m next to each interaction point excluded).

**Reflection loss** (per bounce): Fresnel coefficient of a smooth dielectric half-space for the
TE (perpendicular) polarisation — vertical antennas and vertical walls put the E field normal to
the plane of incidence — with the relative permittivity ε_r (ITU-R P.2040-1, Table 3: concrete
5.24, plasterboard 2.73, wood 1.99, glass 6.31; conductivity neglected):

    Γ_TE = (cos θ − √(ε_r − sin² θ)) / (cos θ + √(ε_r − sin² θ)),   loss = −20 log₁₀ |Γ_TE| [dB]

θ is the 3-D angle of incidence from the face normal (concrete: 8.1 dB at normal incidence,
→ 0 dB at grazing).

**Diffraction** round vertical edges (prism corners: wall ends, door jambs, rack corners): the
shortest path over the edges, T → E₁ → … → Eₖ → A, found on the corner visibility graph
(:mod:`forktrack.scene.geodesic`); consecutive corners of one prism (both corners of a wall end or
door jamb of finite thickness) count as one thick edge. Loss per edge: the single knife-edge
approximation of ITU-R P.526-15 (eq. 31),

    J(ν) = 6.9 + 20 log₁₀(√((ν − 0.1)² + 1) + ν − 0.1) dB  for ν > −0.78 (else 0),
    ν = θ √(2 d₁ d₂ / (λ (d₁ + d₂)))                          (P.526 eq. 26)

with θ [rad] the total horizontal bend of the path at the edge (θ₁ + θ₂ for a thick edge),
d₁, d₂ the horizontal distances from T and A to the edge (to the middle of a thick edge's face)
and λ the carrier wavelength. A knife edge is the sharpest wedge, so J is an upper bound of the
loss of a right-angled wall corner (documented in docs/channel-paths.md).

Ranking: a path's strength metric is the free-space loss plus the interaction loss,
m = 20 log₁₀(L / 1 m) + w · loss_db; the smallest m wins: the strongest path (w = 1, the default)
or, with w = 0 (``path_rule="first"``), the shortest surviving path — the first to arrive, which
is what a leading-edge (first-path) ranging receiver times.
"""

from __future__ import annotations

import math

from numba import njit

from forktrack.scene.clip import clear_leg

SPEED_OF_LIGHT_MPS = 299_792_458.0


@njit(cache=True)
def reflection_loss_db(cos_theta, permittivity):
    """−20 log₁₀ |Γ_TE| [dB] for the incidence cosine ``cos_theta`` on a half-space of ε_r."""
    c = min(max(cos_theta, 0.0), 1.0)
    root = math.sqrt(permittivity - (1.0 - c * c))
    gamma = abs((c - root) / (c + root))
    if gamma <= 1e-12:
        return 240.0
    return -20.0 * math.log10(gamma)


@njit(cache=True)
def knife_edge_loss_db(nu):
    """ITU-R P.526 knife-edge loss J(ν) [dB] (0 for ν ≤ −0.78)."""
    if nu <= -0.78:
        return 0.0
    return 6.9 + 20.0 * math.log10(math.sqrt((nu - 0.1) ** 2 + 1.0) + nu - 0.1)


@njit(cache=True)
def edge_loss_db(bend_rad, d1, d2, wavelength_m):
    """Knife-edge loss of a horizontal bend ``bend_rad`` with horizontal distances d1, d2 [m]."""
    nu = bend_rad * math.sqrt(2.0 * d1 * d2 / (wavelength_m * (d1 + d2)))
    return knife_edge_loss_db(nu)


@njit(cache=True, inline="always")
def _on_face(fc, f, qx, qy):
    p0x, p0y = fc[f, 0], fc[f, 1]
    ex, ey = fc[f, 2] - p0x, fc[f, 3] - p0y
    w = ((qx - p0x) * ex + (qy - p0y) * ey) / (ex * ex + ey * ey)
    return 0.0 <= w <= 1.0


@njit(cache=True, inline="always")
def _front(fc, f, x, y):
    """Signed distance of (x, y) in front of face f's line [m]."""
    return (x - fc[f, 0]) * fc[f, 4] + (y - fc[f, 1]) * fc[f, 5]


@njit(cache=True, inline="always")
def _bounce_points(fc, f1, f2, tx, ty, d_t, d_i, iix, iiy, ipx, ipy, d_a):
    """Reflection points Q₁ on f₁ and Q₂ on f₂ of the unfolded segment T → A'' (module docstring):
    (q1x, q1y, q2x, q2y, δ_Q₁); δ_Q₁ = −1 when a point is off its face or Q₁ behind f₂."""
    s1 = d_t / (d_t + d_i)
    q1x, q1y = tx + s1 * (iix - tx), ty + s1 * (iiy - ty)
    if not _on_face(fc, f1, q1x, q1y):
        return 0.0, 0.0, 0.0, 0.0, -1.0
    d_q = _front(fc, f2, q1x, q1y)
    if d_q <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, -1.0
    s2 = d_q / (d_q + d_a)
    q2x, q2y = q1x + s2 * (ipx - q1x), q1y + s2 * (ipy - q1y)
    if not _on_face(fc, f2, q2x, q2y):
        return 0.0, 0.0, 0.0, 0.0, -1.0
    return q1x, q1y, q2x, q2y, d_q


@njit(cache=True, inline="always")
def _three_legs_clear(pr, tx, ty, tz, q1x, q1y, z1, q2x, q2y, z2, ax, ay, az):
    """T → Q₁ → Q₂ → A crosses no prism (1e-6 m next to each reflection point left out)."""
    if not clear_leg(pr, tx, ty, tz, q1x, q1y, z1, False, True):
        return False
    return clear_leg(pr, q1x, q1y, z1, q2x, q2y, z2, True, True) and clear_leg(
        pr, q2x, q2y, z2, ax, ay, az, True, False
    )


@njit(cache=True)
def best_double_reflection(pr, fc, fprism, tag, anc, opts, best_m, out, front_t, front_a, faces_t):
    """Strongest clear second-order reflection whose metric beats ``best_m``; writes
    (metric, length, loss, q1x, q1y, q2x, q2y) to ``out`` and returns the new best metric.
    ``front_t`` / ``front_a`` are the tag's and the anchor's :func:`front_distances`; ``faces_t``
    (F,) int64 scratch."""
    tx, ty, tz = tag[0], tag[1], tag[2]
    ax, ay, az = anc[0], anc[1], anc[2]
    dz = az - tz
    nf = fc.shape[0]
    n_t = 0
    for f in range(nf):  # the faces T is in front of
        if front_t[f] > 0.0:
            faces_t[n_t] = f
            n_t += 1
    bound = min(10.0 ** (best_m / 20.0), opts.max_range_m) if best_m < 400.0 else opts.max_range_m
    for f2 in range(nf):
        d_a = front_a[f2]
        if d_a <= 0.0:
            continue
        ipx, ipy = ax - 2.0 * d_a * fc[f2, 4], ay - 2.0 * d_a * fc[f2, 5]
        for m in range(n_t):
            f1 = faces_t[m]
            d_t = front_t[f1]
            if fprism[f1] == fprism[f2]:
                continue
            d_i = _front(fc, f1, ipx, ipy)
            if d_i <= 0.0:
                continue
            iix, iiy = ipx - 2.0 * d_i * fc[f1, 4], ipy - 2.0 * d_i * fc[f1, 5]
            h_sq = (iix - tx) ** 2 + (iiy - ty) ** 2
            if h_sq + dz * dz >= bound * bound:
                continue
            q1x, q1y, q2x, q2y, d_q = _bounce_points(fc, f1, f2, tx, ty, d_t, d_i, iix, iiy, ipx, ipy, d_a)
            if d_q <= 0.0:
                continue
            h_tot = math.sqrt(h_sq)
            length = math.sqrt(h_sq + dz * dz)
            h1 = math.hypot(q1x - tx, q1y - ty)
            h2 = math.hypot(q2x - q1x, q2y - q1y)
            z1 = tz + dz * h1 / h_tot
            z2 = tz + dz * (h1 + h2) / h_tot
            if z1 < 0.0 or z1 > fc[f1, 6] or z2 < 0.0 or z2 > fc[f2, 6]:
                continue
            k = h_tot / length
            loss = reflection_loss_db(d_t / h1 * k, opts.permittivity)
            loss += reflection_loss_db(d_q / h2 * k, opts.permittivity)
            metric = 20.0 * math.log10(length) + opts.loss_weight * loss
            if metric >= best_m:
                continue
            if not _three_legs_clear(pr, tx, ty, tz, q1x, q1y, z1, q2x, q2y, z2, ax, ay, az):
                continue
            best_m = metric
            bound = min(10.0 ** (best_m / 20.0), opts.max_range_m)
            out[0], out[1], out[2] = metric, length, loss
            out[3], out[4], out[5], out[6] = q1x, q1y, q2x, q2y
    return best_m


@njit(cache=True)
def front_distances(fc, x, y, front):
    """δ = (p − p₀)·n of the point (x, y) for every face, into ``front`` (F,)."""
    for f in range(fc.shape[0]):
        front[f] = _front(fc, f, x, y)


def wavelength_m(frequency_hz: float) -> float:
    """Carrier wavelength λ = c / f [m]."""
    return SPEED_OF_LIGHT_MPS / float(frequency_hz)


__all__ = [
    "SPEED_OF_LIGHT_MPS",
    "best_double_reflection",
    "edge_loss_db",
    "front_distances",
    "knife_edge_loss_db",
    "reflection_loss_db",
    "wavelength_m",
]
