"""Per-anchor range offsets: the range error that is a function of the tag–anchor distance.

A UWB range's error is not white. The channel's offset curve (the gtec tables: offset_c(L) per
0.1 m row, jumping by up to ~0.2 m between rows) makes the bias-corrected range err by a
deterministic function of the distance (channel/correction_error.py measures it on gtec-2020 LOS
over 4–12 m: σ 0.056 m with a correlation length of 0.053 m, against a white part of 0.040 m), and real
anchors add their own antenna delays and multipath, slowly varying with the geometry. Along a route
the distance to an anchor changes slowly — not at all while the truck waits — so a filter that
takes these errors as white believes its position, and through it the heading and the IMU biases,
far more than it should (docs/anchor-offsets.md, "Why").

The model (``LocatorConfig.estimate_anchor_offsets``): one state o_k [m] per anchor k, after
every other block of the state (motion.StateLayout.offset_base), with

    r_j = ‖(p_tag, z̄) − a_k‖ + b + o_k + v_j,     v_j ~ N(0, σ_w²) white
    (σ_w = ``anchor_offset_white_sigma_m``),

and o_k a first-order Gauss–Markov process *in the distance* d_k = ‖(p_tag, z̄) − a_k‖ rather than
in time: between two observations of anchor k at distances d and d′,

    o_k′ = φ o_k + w,   φ = exp(−|d′ − d| / ℓ),   w ~ N(0, σ_o² (1 − φ²)),

so o_k is stationary with variance σ_o² and correlation exp(−|Δd|/ℓ) over a distance change Δd
(σ_o = ``anchor_offset_sigma_m``, ℓ = ``anchor_offset_length_m``). Prior o_k ~ N(0, σ_o²),
independent. The transition of o_k is applied when anchor k is observed (its F is the identity in
the prediction, motion.py): the offsets evolve with their anchors' distances, which only the range
update knows. |Δd| is taken at the filter's estimates (the prior at the new observation, the
posterior at the last), a known input of the transition as dt is of the prediction.

A batch's ranges are applied one after the other (:func:`offset_range_update`), each by the IEKF
on the range model's columns plus its anchor's o_k (column_update.column_iekf, one component):
every range observes a different offset state, so a batch's column set would be as long as the
batch; one range at a time keeps the compile-time column count fixed. For independent ranges the
sequential and the joint update have the same MAP cost; the IEKF relinearises per range. The
batch NIS reported is the sum of the ranges' NIS (χ² with m degrees of freedom, as the joint
one). Under a robust strategy each range goes through the robust update alone
(:func:`offset_robust_update`), with leave-one-out replaced by the per-range gate
(:func:`per_range_strategy`). The RTS smoother does not carry the block (smoother.smooth refuses
it with a clear error).

Frames and units: world-frame metres; ``aux`` range rows (b_x, b_y, b_z, k) — the anchor [m] and
its slot k in the run's anchors (column 3, read by :func:`offset_range_update` and
:func:`offset_robust_update` only).
"""

from __future__ import annotations

import dataclasses
import math
from collections import namedtuple

import numpy as np
from numba import njit

from forktrack.estimation.column_update import column_iekf, tag_anchor_distance
from forktrack.estimation.linalg import copy_matrix, copy_vector
from forktrack.estimation.robust import ST_USED, robust_range_update

#: the block's parameters in the compiled loop: first index o_0, correlation length ℓ [m],
#: stationary variance σ_o² [m²], and the distance [m] at each anchor's last observation (K,)
#: (NaN: not yet observed; updated in place)
AnchorOffsets = namedtuple("AnchorOffsets", "base length var d_last")


def per_range_strategy(strategy):
    """The robust strategy as the block runs it. Ranges are applied one at a time, so the
    leave-one-out test — which compares the ranges of a batch — has nothing to compare; its
    per-range counterpart, the χ² innovation gate (``robust.gate_probability``), takes its place
    (``nlos`` = leave-one-out + Huber + classifier becomes gate + Huber + classifier). None and
    strategies without leave-one-out are returned unchanged."""
    if strategy is None or not strategy.loo:
        return strategy
    return dataclasses.replace(strategy, loo=False, gate=True)


def anchor_offsets(base: int, k: int, sigma_m: float, length_m: float) -> AnchorOffsets:
    """The :class:`AnchorOffsets` record of a run with ``k`` anchors, none observed yet."""
    return AnchorOffsets(int(base), float(length_m), float(sigma_m) ** 2, np.full(int(k), np.nan))


def range_levels(cfg) -> tuple[float, float]:
    """(a range's σ in the updates [m], the variance [m²] the initial fix adds to each range) of
    ``cfg``: (``range_sigma_m``, 0) without the block; with it (``anchor_offset_white_sigma_m``,
    σ_o²) — the updates see the white part, the fix, which has no offset states, the whole
    error."""
    if not cfg.estimate_anchor_offsets:
        return cfg.range_sigma_m, 0.0
    return cfg.anchor_offset_white_sigma_m, cfg.anchor_offset_sigma_m**2


def start_offsets(
    x0: np.ndarray, P0: np.ndarray, layout, cfg
) -> tuple[np.ndarray, np.ndarray, AnchorOffsets]:
    """The prior (x0, P0) extended by the block of ``layout`` (:func:`with_anchor_offsets`) and its
    :class:`AnchorOffsets` record, none observed yet, with ``cfg``'s levels."""
    k = layout.anchor_offsets
    x, P = with_anchor_offsets(x0, P0, k, cfg.anchor_offset_sigma_m)
    return x, P, anchor_offsets(layout.offset_base, k, cfg.anchor_offset_sigma_m, cfg.anchor_offset_length_m)


def with_anchor_offsets(
    x0: np.ndarray, P0: np.ndarray, k: int, sigma_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The prior extended by ``k`` offsets o ~ N(0, σ_o² I), uncorrelated with the rest."""
    n = x0.shape[0]
    x = np.zeros(n + k)
    x[:n] = x0
    P = np.zeros((n + k, n + k))
    P[:n, :n] = P0
    P[n:, n:] = np.eye(k) * float(sigma_m) ** 2
    return x, P


@njit(cache=True, error_model="numpy")
def decay_offset(x, P, i, phi, var):
    """o_i's transition in place: x_i ← φ x_i; P's row and column i × φ (P_ii × φ²), then
    P_ii += σ_o² (1 − φ²)."""
    x[i] *= phi
    for j in range(P.shape[0]):
        P[i, j] *= phi
    for j in range(P.shape[0]):
        P[j, i] *= phi
    P[i, i] += var * (1.0 - phi * phi)


@njit(cache=True, error_model="numpy")
def observe_offset(x, P, aux, j, consts, off):
    """Before range row j's update: its anchor's slot k and offset state i = o_0 + k, with o_k's
    transition applied (:func:`decay_offset`, φ = exp(−|d − d_last|/ℓ) at the prior distance d;
    none at the anchor's first observation). After the update the caller sets
    ``off.d_last[k]`` to the posterior distance (:func:`tag_anchor_distance`)."""
    k = int(aux[j, 3])
    i = off.base + k
    last = off.d_last[k]
    if last == last:  # observed before: the distance since then decorrelates o_k
        d = tag_anchor_distance(x, aux, j, consts)
        decay_offset(x, P, i, math.exp(-abs(d - last) / off.length), off.var)
    return k, i


@njit(cache=True, error_model="numpy")
def offset_range_update(x, P, y, var, aux, s, m, consts, cols, angle, off, max_iter, tol, xo, Po, nu, w):
    """Ranges s … s+m−1 one after the other: for each, its anchor's offset transition
    (:func:`observe_offset`), then the IEKF on ``cols`` + (o_k,), (x, P) ← its posterior, and
    d_last ← the posterior distance. (x, P) are advanced in place; (xo, Po, nu, w) are the
    column kernel's outputs and scratch. Returns (iterations, converged, nis) summed over the
    ranges (converged: all of them)."""
    it_all = 0
    conv_all = True
    nis_all = 0.0
    for j in range(s, s + m):
        k, i = observe_offset(x, P, aux, j, consts, off)
        oc = cols + (i,)  # noqa: RUF005 (a tuple concatenation numba types; no starred build)
        # ext = i: the range's rows with x_i added to h (column_update.extension_rows)
        it, conv, nis = column_iekf(
            x, P, y, var, aux, j, 1, consts, oc, i, angle, max_iter, tol, xo, Po, nu, w
        )
        copy_vector(xo, x)
        copy_matrix(Po, P)
        off.d_last[k] = tag_anchor_distance(x, aux, j, consts)
        it_all += it
        conv_all = conv_all and conv
        nis_all += nis
    return it_all, conv_all, nis_all


@njit(cache=True, error_model="numpy")
def offset_robust_update(
    x, P, meas, s, m, consts, cols, settings, evidence, rp, force_open, out, diag, sc, w, off
):
    """:func:`offset_range_update` under a robust strategy: for each range its anchor's offset
    transition, then :func:`~forktrack.estimation.robust.robust_range_update` of that range alone
    (classifier, gate, IRLS; leave-one-out needs a batch, so it does not act) on ``cols`` +
    (o_k,), (x, P) ← its posterior. A lost track (``force_open``) inflates the prior of the
    batch's first range only. Returns (iterations, converged, nis, n_fail, α) as the batch
    update does: iterations and NIS summed over the ranges used (NIS NaN if none), converged
    over them, n_fail summed, α the first range's."""
    aux = meas[2]
    x_out, P_out, _ = out
    status = diag[0]
    it_all = 0
    conv_all = True
    nis_all = 0.0
    used = 0
    n_fail = 0
    alpha = 1.0
    for j in range(s, s + m):
        k, i = observe_offset(x, P, aux, j, consts, off)
        oc = cols + (i,)  # noqa: RUF005 (a tuple concatenation numba types; no starred build)
        it, conv, nis, nf, a = robust_range_update(x, P, meas, j, 1, consts, oc, settings, evidence, rp,
                                                   force_open and j == s, out, diag, sc, w, i)  # fmt: skip
        copy_vector(x_out, x)
        copy_matrix(P_out, P)
        off.d_last[k] = tag_anchor_distance(x, aux, j, consts)
        n_fail += nf
        if j == s:
            alpha = a
        if status[j] == ST_USED and it > 0:
            it_all += it
            conv_all = conv_all and conv
            nis_all += nis
            used += 1
    if used == 0:
        return 0, False, np.nan, n_fail, alpha
    return it_all, conv_all, nis_all, n_fail, alpha
