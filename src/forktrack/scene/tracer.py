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
Both legs T → Q and Q → A must cross no prism (:mod:`forktrack.scene.clip`; the 1e-6 m next to Q
is excluded so a leg never hits its own face). Candidates are visited in increasing L; the first
with both legs clear wins → NLOS-hard.

**Beyond one bounce** (``max_bounces=2`` and/or ``diffraction=True``, :mod:`forktrack.scene.paths`):
when the direct path is neither LOS nor NLOS-soft, the candidates are the single bounces above,
the second-order reflections (``max_bounces=2``) and the diffraction paths around vertical prism
edges (``diffraction=True``), each with its interaction loss [dB] (Fresnel reflection loss per
bounce, knife-edge loss per edge). The *strongest* clear candidate — smallest
20 log₁₀(L / 1 m) + loss — wins → NLOS-hard with its length L (``path_rule="first"``: the
shortest clear candidate, the first to arrive). With ``max_bounces=1`` and no
diffraction the rule above (shortest clear single bounce) is kept unchanged; its loss is
reported but does not rank.

**Range.** Any link whose path length exceeds ``max_range_m`` is OUT (path NaN). Since a bounce
path is never shorter than d, a link with d > max_range_m is OUT and not traced at all: its
``crossed_m`` is NaN too (in a large hall most links are beyond range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from forktrack.scene.building import Scene
from forktrack.scene.clip import EPS_BOUNCE_M, clear_span, direct_crossings
from forktrack.scene.geodesic import anchor_tail, best_geodesic, visible_corners
from forktrack.scene.image import bounce_loss_db
from forktrack.scene.paths import best_double_reflection, front_distances, wavelength_m
from forktrack.streams import LinkClass

#: DW1000 channel 5 centre frequency [Hz] (the Pozyx default, as the paper's set-up)
DEFAULT_FREQUENCY_HZ = 6.4896e9
#: relative permittivity of concrete, ITU-R P.2040-1 Table 3 (1–100 GHz)
CONCRETE_PERMITTIVITY = 5.24
#: which path of the extended search decides: the strongest, or the first to arrive (shortest)
PATH_RULES = ("strongest", "first")
#: which kernel traces: chosen by scene size, every face and prism per link, or the grid tracer
TRACERS = ("auto", "brute_force", "grid")
#: ``tracer="auto"`` uses the grid tracer from this many faces on (the paper's halls: 36 and 16)
GRID_MIN_FACES = 100

_LOS = np.int8(LinkClass.LOS)
_SOFT = np.int8(LinkClass.NLOS_SOFT)
_HARD = np.int8(LinkClass.NLOS_HARD)
_OUT = np.int8(LinkClass.OUT)


class PathKind(IntEnum):
    """Which propagation path a link's class and range come from."""

    NONE = 0  #: no path (OUT)
    DIRECT = 1  #: the direct segment (LOS, NLOS-soft)
    REFLECTION = 2  #: one specular wall bounce
    DOUBLE_REFLECTION = 3  #: two specular bounces (image of an image)
    DIFFRACTION = 4  #: around one vertical edge (or both corners of one wall end)
    #: the direct segment through the walls, delayed by their refraction (``through_wall_db``)
    THROUGH_WALL = 5


_K_NONE, _K_DIRECT, _K_R1, _K_R2, _K_DIFF = (np.int8(k) for k in list(PathKind)[:5])


class TraceOptions(NamedTuple):
    """Scalar tracer settings handed to the kernels as one record (see :func:`trace_links`)."""

    soft_max_thickness_m: float
    max_range_m: float
    max_bounces: int
    diffraction: bool
    wavelength_m: float
    permittivity: float
    loss_weight: float  #: 1: the strongest path wins; 0: the shortest (first-arriving) one


class Scratch(NamedTuple):
    """Per-kernel work arrays of the extended search (F faces = C corners, M anchors): δ of the tag
    and of the anchor per face (F,); per anchor the shortest corner-to-anchor tails and their last
    corners (M, F) (:func:`~forktrack.scene.geodesic.anchor_tail`); the corner keys (F,) and the
    points of a diffraction chain (F + 2, 2); an (F,) int64 list of faces."""

    front_t: np.ndarray
    front_a: np.ndarray
    tail: np.ndarray
    last: np.ndarray
    key: np.ndarray
    chain: np.ndarray
    faces: np.ndarray


class CornerTables(NamedTuple):
    """Shortest corner-to-corner lengths and next hops (:class:`~forktrack.scene.geodesic.CornerGraph`)."""

    length_m: np.ndarray
    next_hop: np.ndarray


@dataclass(frozen=True, eq=False)
class LinkTrace:
    """Result of :func:`trace_links` for N tag positions × M anchors."""

    link_class: np.ndarray  #: (N, M) int8 :class:`LinkClass` codes
    distance_m: np.ndarray  #: (N, M) direct 3-D tag–anchor distance [m]
    path_m: np.ndarray  #: (N, M) propagation path length [m]; NaN for OUT
    crossed_m: np.ndarray  #: (N, M) 3-D length of the direct segment inside obstacles [m]; NaN beyond range
    bounce_xy: np.ndarray  #: (N, M, 2) first interaction point [m] for NLOS-hard, NaN otherwise
    path_kind: np.ndarray | None = None  #: (N, M) int8 :class:`PathKind` codes
    loss_db: np.ndarray | None = None  #: (N, M) interaction loss of the path [dB]; NaN for OUT
    second_xy: np.ndarray | None = None  #: (N, M, 2) second interaction point [m] or NaN

    @property
    def shape(self) -> tuple[int, int]:
        return self.link_class.shape  # type: ignore[return-value]

    def class_counts(self) -> np.ndarray:
        """(4,) int64 number of links per :class:`LinkClass` code."""
        return np.bincount(self.link_class.ravel().astype(np.int64), minlength=4)[:4]

    def kind_counts(self) -> np.ndarray:
        """(6,) int64 number of links per :class:`PathKind` code."""
        return np.bincount(self.path_kind.ravel().astype(np.int64), minlength=6)[:6]


@njit(cache=True)
def _candidates(fc, tx, ty, tz, ax, ay, az, max_range, cl, cq):
    """Image-method bounce candidates on every face: writes path lengths to ``cl`` (inf when the
    face gives none or the path exceeds ``max_range``) and bounce points (x, y, z) to ``cq``.

    The same operations as :func:`~forktrack.scene.image.face_bounce` (the grid tracer's), written
    out: calling the inlined function here made this loop 35 % slower (scenario A, 2026-12-16).
    Keep both in step; ``tests/test_grid.py`` checks that the tracers agree bit for bit."""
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
        if _legs_clear(pr, tx, ty, tz, cq[best, 0], cq[best, 1], cq[best, 2], ax, ay, az):
            return best
        cl[best] = np.inf


@njit(cache=True)
def _legs_clear(pr, tx, ty, tz, qx, qy, qz, ax, ay, az):
    l1 = math.sqrt((qx - tx) ** 2 + (qy - ty) ** 2 + (qz - tz) ** 2)
    l2 = math.sqrt((ax - qx) ** 2 + (ay - qy) ** 2 + (az - qz) ** 2)
    e1 = EPS_BOUNCE_M / l1 if l1 > EPS_BOUNCE_M else 1.0
    e2 = EPS_BOUNCE_M / l2 if l2 > EPS_BOUNCE_M else 1.0
    leg1 = clear_span(pr, tx, ty, tz, qx, qy, qz, 0.0, 1.0 - e1)
    return leg1 and clear_span(pr, qx, qy, qz, ax, ay, az, e2, 1.0)


@njit(cache=True)
def _strongest(pr, fc, fprism, graph, tag, anc, i, j, opts, cl, cq, best, scratch):
    """Strongest clear indirect path of tag i → anchor j (module docstring): fills ``best`` =
    (metric, length, loss, x1, y1, x2, y2) and returns its :class:`PathKind` code (NONE when there
    is none)."""
    tx, ty, tz, ax, ay, az = tag[0], tag[1], tag[2], anc[0], anc[1], anc[2]
    _candidates(fc, tx, ty, tz, ax, ay, az, opts.max_range_m, cl, cq)
    best[:] = np.nan
    best_m = np.inf
    kind = _K_NONE
    for f in range(fc.shape[0]):
        if not cl[f] < np.inf:
            continue
        loss = bounce_loss_db(fc, f, tx, ty, tz, az, cl[f], cq[f, 0], cq[f, 1], opts.permittivity)
        metric = 20.0 * math.log10(cl[f]) + opts.loss_weight * loss
        if metric < best_m and _legs_clear(pr, tx, ty, tz, cq[f, 0], cq[f, 1], cq[f, 2], ax, ay, az):
            best_m, kind = metric, _K_R1
            best[0], best[1], best[2], best[3], best[4] = metric, cl[f], loss, cq[f, 0], cq[f, 1]
    if opts.diffraction or opts.max_bounces >= 2:
        front_distances(fc, tx, ty, scratch.front_t)
        front_distances(fc, ax, ay, scratch.front_a)
    if opts.diffraction:
        m = best_geodesic(
            pr, fc, graph.next_hop, tag, anc, opts, best_m, best, scratch.front_t,
            scratch.tail[j], scratch.last[j], scratch.key, scratch.chain,
        )  # fmt: skip
        if m < best_m:
            best_m, kind = m, _K_DIFF
    if opts.max_bounces >= 2:
        m = best_double_reflection(
            pr, fc, fprism, tag, anc, opts, best_m, best, scratch.front_t, scratch.front_a, scratch.faces
        )
        if m < best_m:
            best_m, kind = m, _K_R2
    if kind == _K_R1:
        best[5], best[6] = np.nan, np.nan
    return kind


@njit(cache=True)
def _indirect(pr, fc, fprism, graph, tag, anc, i, j, opts, cl, cq, best, scratch):
    """NLOS-hard path of a blocked link: the paper's shortest single bounce, or the strongest
    path of the extended search; returns its :class:`PathKind` (``best`` as in :func:`_strongest`).
    ``graph`` None: the single bounce only (numba prunes the branch, see :func:`_trace_kernel`)."""
    if graph is not None:
        if opts.max_bounces >= 2 or opts.diffraction:
            return _strongest(pr, fc, fprism, graph, tag, anc, i, j, opts, cl, cq, best, scratch)
    best[:] = np.nan
    f = _best_bounce(pr, fc, tag[0], tag[1], tag[2], anc[0], anc[1], anc[2], opts.max_range_m, cl, cq)
    if f < 0:
        return _K_NONE
    best[1], best[3], best[4] = cl[f], cq[f, 0], cq[f, 1]
    tx, ty, tz = tag[0], tag[1], tag[2]
    best[2] = bounce_loss_db(fc, f, tx, ty, tz, anc[2], cl[f], cq[f, 0], cq[f, 1], opts.permittivity)
    return _K_R1


@njit(cache=True)
def _trace_kernel(pr, fc, fprism, graph, tags, anchors, opts, cls, dist, path, crossed, kind, loss, pts):
    """Fill the (N, M) outputs for every tag row × anchor row (see module docstring); ``pts`` is
    (N, M, 4): first and second interaction point (x, y). ``graph`` None means the paper's
    single-bounce search: numba prunes every ``graph is not None`` branch of that specialisation, so
    the extended search (second-order reflections, diffraction) is not compiled for it — half the
    tracer's compile time on an empty cache."""
    tin = np.empty(pr.shape[0])
    tout = np.empty(pr.shape[0])
    cl = np.empty(fc.shape[0])
    cq = np.empty((fc.shape[0], 3))
    best = np.empty(7)
    nf = fc.shape[0]
    m = anchors.shape[0]
    tail, last = np.full((m, nf), np.inf), np.full((m, nf), -1, dtype=np.int64)
    scratch = Scratch(np.empty(nf), np.empty(nf), tail, last, np.empty(nf), np.empty((nf + 2, 2)),
                      np.empty(nf, dtype=np.int64))  # fmt: skip
    if graph is not None:
        if opts.diffraction:
            seen = np.empty(nf, dtype=np.bool_)
            for j in range(m):
                ax, ay = anchors[j, 0], anchors[j, 1]
                front_distances(fc, ax, ay, scratch.front_a)
                visible_corners(pr, fc, scratch.front_a, ax, ay, seen)
                anchor_tail(fc, graph.length_m, seen, ax, ay, scratch.tail[j], scratch.last[j])
    for i in range(tags.shape[0]):
        tx, ty, tz = tags[i, 0], tags[i, 1], tags[i, 2]
        for j in range(anchors.shape[0]):
            ax, ay, az = anchors[j, 0], anchors[j, 1], anchors[j, 2]
            d = math.sqrt((ax - tx) ** 2 + (ay - ty) ** 2 + (az - tz) ** 2)
            dist[i, j] = d
            crossed[i, j] = np.nan
            path[i, j] = np.nan
            loss[i, j] = np.nan
            pts[i, j, :] = np.nan
            cls[i, j] = _OUT
            kind[i, j] = _K_NONE
            if d > opts.max_range_m:
                continue
            n, last, total = direct_crossings(pr, tx, ty, tz, ax, ay, az, tin, tout)
            crossed[i, j] = total
            if n == 0 or (n == 1 and last <= opts.soft_max_thickness_m):
                cls[i, j] = _LOS if n == 0 else _SOFT
                kind[i, j] = _K_DIRECT
                path[i, j] = d
                loss[i, j] = 0.0
                continue
            k = _indirect(pr, fc, fprism, graph, tags[i], anchors[j], i, j, opts, cl, cq, best, scratch)
            if k != _K_NONE:
                cls[i, j] = _HARD
                kind[i, j] = k
                path[i, j] = best[1]
                loss[i, j] = best[2]
                pts[i, j, 0], pts[i, j, 1], pts[i, j, 2], pts[i, j, 3] = best[3], best[4], best[5], best[6]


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


def _options(soft, max_range, max_bounces, diffraction, frequency_hz, permittivity, rule) -> TraceOptions:
    if not soft >= 0.0:
        raise ValueError(f"soft_max_thickness_m must be >= 0, got {soft}")
    if not max_range > 0.0:
        raise ValueError(f"max_range_m must be > 0, got {max_range}")
    if max_bounces not in (1, 2):
        raise ValueError(f"max_bounces must be 1 or 2, got {max_bounces}")
    if not (math.isfinite(frequency_hz) and frequency_hz > 0.0):
        raise ValueError(f"frequency_hz must be finite and > 0, got {frequency_hz}")
    if not (math.isfinite(permittivity) and permittivity >= 1.0):
        raise ValueError(f"permittivity must be finite and >= 1, got {permittivity}")
    if rule not in PATH_RULES:
        raise ValueError(f"path_rule must be one of {PATH_RULES}, got {rule!r}")
    weight = 1.0 if rule == "strongest" else 0.0
    return TraceOptions(float(soft), float(max_range), int(max_bounces), bool(diffraction),
                        wavelength_m(frequency_hz), float(permittivity), weight)  # fmt: skip


def _use_grid(scene: Scene, tracer: str, max_bounces: int, diffraction: bool) -> bool:
    if tracer not in TRACERS:
        raise ValueError(f"tracer must be one of {TRACERS}, got {tracer!r}")
    paper_model = max_bounces == 1 and not diffraction
    if tracer == "grid" and not paper_model:
        raise ValueError("tracer 'grid' supports max_bounces=1 without diffraction only")
    if tracer == "grid" and scene.n_prisms == 0:
        return False  # nothing to index: every link is LOS or out of range either way
    return tracer == "grid" or (tracer == "auto" and paper_model and scene.n_faces >= GRID_MIN_FACES)


def trace_links(
    scene: Scene,
    tag_xyz: np.ndarray,
    anchors_xyz: np.ndarray,
    *,
    soft_max_thickness_m: float = 0.25,
    max_range_m: float = 14.0,
    max_bounces: int = 1,
    diffraction: bool = False,
    frequency_hz: float = DEFAULT_FREQUENCY_HZ,
    permittivity: float = CONCRETE_PERMITTIVITY,
    path_rule: str = "strongest",
    tracer: str = "auto",
    through_wall_db: float | None = None,
) -> LinkTrace:
    """Classify every (tag position, anchor) link and compute its path length.

    ``tag_xyz`` is (N, 3) world positions [m] (a single (3,) position is treated as N = 1, so the
    outputs are (1, M)); ``anchors_xyz`` is (M, 3) [m]. ``soft_max_thickness_m`` [m] is the
    largest single-obstacle traversal still classed NLOS-soft, ``max_range_m`` [m] the longest
    path that is not OUT. ``max_bounces`` (1 or 2) and ``diffraction`` choose the indirect paths
    searched; ``frequency_hz`` (carrier, for the knife-edge loss) and ``permittivity`` (ε_r of
    every face, for the Fresnel loss) set the interaction losses; ``path_rule`` ("strongest" or
    "first") says which path of the extended search wins. Rules and equations: module docstring.
    ``through_wall_db`` (None: off): an NLOS-hard link whose indirect path loses more than this
    [dB] is timed along the direct segment through the walls instead
    (:func:`forktrack.scene.through_wall.time_through_walls`).

    ``tracer`` picks the kernel; both give bit-identical results. "brute_force" visits every
    prism and face per link; "grid" (:mod:`forktrack.scene.grid_tracer`) visits only those near
    the link and supports the paper's model only (``max_bounces=1``, no diffraction);
    "auto" takes the grid from :data:`GRID_MIN_FACES` faces on when the options allow it.
    """
    tags = _as_points(tag_xyz, "tag_xyz", allow_single=True)
    anchors = _as_points(anchors_xyz, "anchors_xyz", allow_single=False)
    opts = _options(soft_max_thickness_m, max_range_m, max_bounces, diffraction, frequency_hz, permittivity,
                    path_rule)  # fmt: skip
    if through_wall_db is not None and not (math.isfinite(through_wall_db) and through_wall_db >= 0.0):
        raise ValueError(f"through_wall_db must be None or finite and >= 0, got {through_wall_db}")
    trace = _trace(scene, tags, anchors, opts, tracer, max_bounces, diffraction)
    if through_wall_db is None:
        return trace
    from forktrack.scene.through_wall import time_through_walls

    return time_through_walls(trace, through_wall_db, permittivity)


def _trace(scene: Scene, tags, anchors, opts: TraceOptions, tracer: str, max_bounces: int,
           diffraction: bool) -> LinkTrace:  # fmt: skip
    if _use_grid(scene, tracer, max_bounces, diffraction):
        from forktrack.scene.grid_tracer import grid_trace

        cls, dist, path, crossed, kind, loss, pts = grid_trace(
            scene, tags, anchors, opts.soft_max_thickness_m, opts.max_range_m, opts.permittivity
        )
        return LinkTrace(
            link_class=cls, distance_m=dist, path_m=path, crossed_m=crossed, bounce_xy=pts[..., 0:2],
            path_kind=kind, loss_db=loss, second_xy=pts[..., 2:4],
        )  # fmt: skip
    n, m = tags.shape[0], anchors.shape[0]
    cls = np.empty((n, m), dtype=np.int8)
    kind = np.empty((n, m), dtype=np.int8)
    dist, path, crossed, loss = (np.empty((n, m)) for _ in range(4))
    pts = np.empty((n, m, 4))
    graph = None  # the single-bounce search: its own, smaller compiled kernel (_trace_kernel)
    if diffraction:
        graph = CornerTables(scene.corner_graph.length_m, scene.corner_graph.next_hop)
    elif max_bounces >= 2:
        graph = CornerTables(np.zeros((0, 0)), np.zeros((0, 0), dtype=np.int64))
    _trace_kernel(scene.prism_table, scene.face_table, scene.face_prism, graph, tags, anchors, opts,
                  cls, dist, path, crossed, kind, loss, pts)  # fmt: skip
    return LinkTrace(
        link_class=cls, distance_m=dist, path_m=path, crossed_m=crossed, bounce_xy=pts[..., 0:2],
        path_kind=kind, loss_db=loss, second_xy=pts[..., 2:4],
    )  # fmt: skip
