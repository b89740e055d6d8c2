"""Robust UWB updates: NLOS screening and down-weighting of ranges inside the IEKF (issue 6).

A *robust strategy* is combined with any sensor configuration by name, ``<sensors>+<strategy>``
(:func:`forktrack.estimation.locator.parse_config`): ``uwb+gate``, ``uwb+imu+loo``,
``uwb+imu+flow+nlos`` … Only the UWB update changes; IMU and flow updates are the plain IEKF.
Building blocks of a strategy (:class:`RobustStrategy`), applied to each UWB cycle in this order:

1. **classifier** (``cls``; ``oracle`` when fed with the truth labels): per-range evidence
   (:class:`LinkEvidence`, probabilities of NLOS-soft / NLOS-hard from an external classifier)
   rejects a range with ``p_hard ≥ hard_reject_probability`` and otherwise inflates its variance,
   ``R_l ← R_l · (1 + p_soft (soft_var_scale − 1) + p_hard (hard_var_scale − 1))``. Bias correction
   of NLOS-soft ranges is the caller's (it needs the channel profile; the filter stays independent
   of it, as for the LOS correction);
2. **gate** — χ² innovation gating per range: with ``ν_l = y_l − h_l(x⁻)`` and
   ``S_ll = H_l P⁻ H_lᵀ + R_l`` (the single range's own innovation variance at the prior), the range
   is rejected if ``ν_l² / S_ll > χ²₁⁻¹(gate_probability)`` — one degree of freedom per scalar range;
3. **loo** — leave-one-anchor-out consistency (the GTEC group's 2020 filter): with ≥ ``loo_min_ranges``
   ranges left, the update is solved with all of them (x̂, P̂); the range whose exclusion would
   reduce the minimum cost most is rejected if its reduction exceeds ``χ²₁⁻¹(loo_probability)``.
   The reduction Γ − Γ₋ₗ is taken in closed form, the deletion statistic
   ``D_l = ê_l² / (R_l − H_l P̂ H_lᵀ)`` with ê_l = y_l − h_l(x̂) — exact for a linear model and
   χ²(1) under it; for ranges, whose model is nearly linear over the step of one update, it
   replaces m re-solves without range l by one pass over the ranges;
4. **huber** / **cauchy** — M-estimation by iteratively reweighted least squares *inside* the
   Gauss-Newton iterations: at every iterate xᵢ each range's standardised residual
   ``e_l = (y_l − h_l(xᵢ)) / σ_l`` gives a weight ``w_l = ψ(e_l)/e_l`` and the step uses
   ``R_l / w_l``. Huber: ``w = min(1, k/|e|)``, default k = 2.0 (the textbook 1.345 gives 95 %
   efficiency at the Gaussian; the LOS-corrected ranges have heavier tails than σ = 0.1 m says,
   and k = 2.0 was chosen on scenario-a and -b together); Cauchy: ``w = 1 / (1 + (e/c)²)``,
   c = 2.385 (95 % efficiency). IRLS starts from the plain least-squares iterate. The line search works on the
   surrogate with the weights fixed, which majorises the robust cost
   ``Γ_ρ = Σ 2ρ(e_l) + (x − x⁻)ᵀP⁻⁻¹(x − x⁻)``, so every accepted step decreases Γ_ρ; the loop stops when
   Γ_ρ's relative decrease is below ``tol``. The posterior covariance (the IEKF's, in information
   form) is linearised at the final iterate with the final weights.

Diagnostics: every range row gets a status (:class:`RangeStatus`) and an effective weight
``R_l / R_l,eff`` (1 = used as is, 0 = rejected); every update reports how many ranges it rejected
and down-weighted (weight < :data:`DOWNWEIGHT_LEVEL`).

The base configurations (no strategy) run the plain range update
(:func:`~forktrack.estimation.column_update.range_iekf`); both are called by the event step of
:mod:`forktrack.estimation.step`. The numerics of the blocks (IRLS weights and losses, the gate's
innovation variances, the deletion statistic, the IRLS IEKF) are in
:mod:`forktrack.estimation.range_robust`; this module is the strategies and their orchestration.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from forktrack.errors import ForktrackError
from forktrack.estimation.column_update import prior_rows
from forktrack.estimation.linalg import copy_matrix, copy_vector
from forktrack.estimation.models.builtin import ObsKind
from forktrack.estimation.motion import inflate_position
from forktrack.estimation.range_robust import (
    IRLS_CAUCHY,
    IRLS_HUBER,
    IRLS_NONE,
    range_irls,
    row_variance,
)

#: a range whose effective weight is below this counts as down-weighted (IRLS, inflation).
DOWNWEIGHT_LEVEL = 0.5

#: IRLS loss name → kernel code
IRLS_CODES = {"none": IRLS_NONE, "huber": IRLS_HUBER, "cauchy": IRLS_CAUCHY}

#: parameters of :func:`robust_range_update` as one record (built by :func:`robust_params`)
RobustParams = namedtuple(
    "RobustParams",
    "enabled use_cls use_gate use_loo irls_mode gate_thr loo_thr loo_min irls_k hard_p soft_scale hard_scale "
    "reopen",
)
#: scratch arrays of :func:`robust_range_update`
RobustScratch = namedtuple("RobustScratch", "idx ys vs auxs v_nom wts r_eff nu2 xs Ps Pi")


class RangeStatus(IntEnum):
    """What the locator did with a range row (``Estimate.range_status``)."""

    NOT_USED = -1  #: invalid, unknown anchor, or before the initialising cycle
    USED = 0  #: used by an update (its weight in ``Estimate.range_weight``)
    REJECTED_GATE = 1  #: failed the χ² innovation gate
    REJECTED_LOO = 2  #: rejected by the leave-one-out consistency test
    REJECTED_CLASSIFIER = 3  #: classified NLOS-hard (``p_hard ≥ hard_reject_probability``)
    INIT = 4  #: used by the initial multilateration fix


@dataclass(frozen=True)
class RobustStrategy:
    """Which robust blocks a strategy uses (see the module docstring for their order)."""

    name: str
    gate: bool = False
    loo: bool = False
    irls: str = "none"  #: "none", "huber" or "cauchy"
    classifier: bool = False  #: use per-range :class:`LinkEvidence` (required unless ``nlos``)
    evidence_required: bool = False
    truth_oracle: bool = False  #: campaign feeds the truth link classes as evidence (oracle)

    def __post_init__(self) -> None:
        if self.irls not in IRLS_CODES:
            raise ForktrackError(f"irls must be one of {tuple(IRLS_CODES)}, got {self.irls!r}", field="irls")


#: strategy name → blocks. Tokens may be combined: ``uwb+gate+cauchy``.
ROBUST_STRATEGIES: dict[str, RobustStrategy] = {
    "gate": RobustStrategy("gate", gate=True),
    "loo": RobustStrategy("loo", loo=True),
    "huber": RobustStrategy("huber", irls="huber"),
    "cauchy": RobustStrategy("cauchy", irls="cauchy"),
    "cls": RobustStrategy("cls", classifier=True, evidence_required=True),
    "oracle": RobustStrategy("oracle", classifier=True, evidence_required=True, truth_oracle=True),
    #: the default robust strategy: leave-one-out + Huber IRLS (the best of the measured
    #: combinations on scenario-a and -b together, docs/nlos.md); no classifier needed, uses
    #: classifier evidence when it is given.
    "nlos": RobustStrategy("nlos", loo=True, irls="huber", classifier=True),
}


def combine_strategies(tokens: list[str]) -> RobustStrategy:
    """The union of the named strategies' blocks (``["gate", "cauchy"]`` → gate + Cauchy IRLS)."""
    unknown = [t for t in tokens if t not in ROBUST_STRATEGIES]
    if unknown or not tokens:
        raise ForktrackError(
            f"unknown robust strategy {'+'.join(unknown) or '(empty)'!r}; "
            f"known: {', '.join(ROBUST_STRATEGIES)}",
            field="config",
        )
    parts = [ROBUST_STRATEGIES[t] for t in tokens]
    irls = {p.irls for p in parts} - {"none"}
    if len(irls) > 1:
        raise ForktrackError(f"strategy combines several IRLS losses: {sorted(irls)}", field="config")
    return RobustStrategy(
        "+".join(tokens),
        gate=any(p.gate for p in parts),
        loo=any(p.loo for p in parts),
        irls=irls.pop() if irls else "none",
        classifier=any(p.classifier for p in parts),
        evidence_required=any(p.evidence_required for p in parts),
        truth_oracle=any(p.truth_oracle for p in parts),
    )


@dataclass(frozen=True)
class RobustConfig:
    """Parameters of the robust blocks (one set for every scenario; docs/nlos.md)."""

    gate_probability: float = 0.997  #: χ²₁ quantile of the innovation gate (≈ 2.97 σ)
    loo_probability: float = 0.999  #: χ²₁ quantile of the leave-one-out cost reduction (≈ 3.3 σ)
    loo_min_ranges: int = 4  #: leave-one-out only with at least this many ranges
    huber_k: float = 2.0  #: Huber threshold [σ] (textbook 1.345; see docs/nlos.md)
    cauchy_c: float = 2.385  #: Cauchy scale [σ]
    hard_reject_probability: float = 0.5  #: reject a range with P(NLOS-hard) ≥ this
    soft_var_scale: float = 4.0  #: variance factor of a certain NLOS-soft range (σ × 2)
    hard_var_scale: float = 100.0  #: variance factor of a certain, not rejected NLOS-hard range
    reopen_cycles: int = 5  #: after this many consecutive UWB cycles in which at least half of
    #: the ranges failed the χ² gate test at the prior, the prior is taken as lost: until a cycle
    #: passes, each cycle's position covariance is inflated by max(1, NIS/m) and the cycle used
    #: without gate, leave-one-out and IRLS (a lost track must be able to recover)

    def __post_init__(self) -> None:
        for name in ("gate_probability", "loo_probability", "hard_reject_probability"):
            v = getattr(self, name)
            if not 0 < v <= 1:
                raise ForktrackError(f"must be in (0, 1], got {v}", field=name)
        for name in ("huber_k", "cauchy_c"):
            if not getattr(self, name) > 0:
                raise ForktrackError(f"must be > 0, got {getattr(self, name)}", field=name)
        for name in ("soft_var_scale", "hard_var_scale"):
            if not getattr(self, name) >= 1:
                raise ForktrackError(f"must be >= 1, got {getattr(self, name)}", field=name)
        if self.loo_min_ranges < 3:
            raise ForktrackError(f"must be >= 3, got {self.loo_min_ranges}", field="loo_min_ranges")
        if self.reopen_cycles < 1:
            raise ForktrackError(f"must be >= 1, got {self.reopen_cycles}", field="reopen_cycles")

    def thresholds(self) -> tuple[float, float]:
        """(gate, leave-one-out) thresholds: χ²₁ quantiles of the configured probabilities."""
        from scipy.stats import chi2

        return float(chi2.ppf(self.gate_probability, 1)), float(chi2.ppf(self.loo_probability, 1))


@dataclass(frozen=True)
class LinkEvidence:
    """Per-range-row NLOS evidence from a classifier: P(NLOS-soft), P(NLOS-hard) (the rest is
    LOS). Rows align with the :class:`~forktrack.streams.RangeStream` given to the locator."""

    p_soft: np.ndarray
    p_hard: np.ndarray

    def __post_init__(self) -> None:
        ps, ph = np.asarray(self.p_soft, float), np.asarray(self.p_hard, float)
        if ps.ndim != 1 or ps.shape != ph.shape:
            raise ForktrackError("p_soft and p_hard must be equally long 1-D arrays", field="evidence")
        ok = np.isfinite(ps) & np.isfinite(ph)
        if np.any(ps[ok] < 0) or np.any(ph[ok] < 0) or np.any(ps[ok] + ph[ok] > 1 + 1e-9):
            raise ForktrackError("probabilities must be >= 0 and sum to <= 1", field="evidence")

    @classmethod
    def from_classes(cls, link_class: np.ndarray) -> LinkEvidence:
        """Certain evidence from predicted classes (LinkClass codes; unknown codes → LOS)."""
        c = np.asarray(link_class)
        return cls((c == 1).astype(float), (c == 2).astype(float))

    @classmethod
    def from_probabilities(cls, proba: np.ndarray) -> LinkEvidence:
        """From an (n, 3) array of class probabilities (LOS, NLOS-soft, NLOS-hard)."""
        p = np.asarray(proba, float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ForktrackError("class probabilities must have shape (n, 3)", field="evidence")
        return cls(p[:, 1].copy(), p[:, 2].copy())

    def __len__(self) -> int:
        return int(np.asarray(self.p_soft).shape[0])


# ---------------------------------------------------------------- numba kernels

RANGE_CODE = int(ObsKind.RANGE)
#: RangeStatus codes inside the kernels
ST_USED, ST_GATE, ST_LOO, ST_CLASSIFIER = 0, 1, 2, 3


def robust_params(strategy: RobustStrategy | None, rc: RobustConfig, use_cls: bool) -> RobustParams | None:
    """The kernel record of a strategy; None for the plain configurations, so that the event step
    compiled for them has no robust code (the robust range update was half of the locator's
    compile time)."""
    if strategy is None:
        return None
    gate_thr, loo_thr = rc.thresholds()
    kc = rc.huber_k if strategy.irls == "huber" else rc.cauchy_c
    return RobustParams(
        True,
        bool(use_cls),
        strategy.gate,
        strategy.loo,
        IRLS_CODES[strategy.irls],
        gate_thr,
        loo_thr,
        int(rc.loo_min_ranges),
        float(kc),
        float(rc.hard_reject_probability),
        float(rc.soft_var_scale),
        float(rc.hard_var_scale),
        int(rc.reopen_cycles),
    )


@njit(cache=True, error_model="numpy")
def gate_and_classify(
    xp, P, meas, s, m, consts, cols, p_soft, p_hard, rp, force_open, status, weight, v_nom, w, ext
):
    """Blocks 1 and 2 over ranges s … s+m−1 of the table ``meas`` = (y, var, aux): the classifier's
    rejections and variance inflation (into ``v_nom``), then the χ² gate per range at the prior
    with ``S_ll = H_l P⁻ H_lᵀ + R_l``. Returns the number of ranges failing the gate (applied only
    by strategies with it, and while the track is not lost)."""
    y, var, aux = meas
    for j in range(m):
        status[s + j] = ST_USED
        weight[s + j] = 1.0
        v_nom[j] = var[s + j]
    if rp.use_cls:
        for j in range(m):
            ph = p_hard[s + j]
            ps = p_soft[s + j]
            if ph >= rp.hard_p:
                status[s + j] = ST_CLASSIFIER
                weight[s + j] = 0.0
            elif ph == ph and ps == ps:
                f = 1.0 + ps * (rp.soft_scale - 1.0) + ph * (rp.hard_scale - 1.0)
                v_nom[j] = var[s + j] * f
                weight[s + j] = 1.0 / f
    oh, oH = prior_rows(xp, P, aux, s, m, consts, cols, w, ext)
    n_gated = 0
    for j in range(m):
        if status[s + j] != ST_USED:
            continue
        v = y[s + j] - w[oh + j]
        if v * v / row_variance(w, oH, j, len(cols), None, cols, v_nom[j]) > rp.gate_thr:
            n_gated += 1
            if rp.use_gate and not force_open:
                status[s + j] = ST_GATE
                weight[s + j] = 0.0
    return n_gated


@njit(cache=True, error_model="numpy")
def gather(idx, k, meas, s, v_nom, sc):
    """Ranges s + idx[:k] of the table ``meas`` with the variances ``v_nom[idx]`` into the scratch's
    contiguous (ys, vs, auxs)."""
    y, _, aux = meas
    for q in range(k):
        j = idx[q]
        sc.ys[q] = y[s + j]
        sc.vs[q] = v_nom[j]
        for c in range(aux.shape[1]):
            sc.auxs[q, c] = aux[s + j, c]


@njit(cache=True, error_model="numpy")
def inflate_lost_prior(xp, P, k, consts, cols, settings, sc, w, ext):
    """The prior of a lost track (``RobustConfig.reopen_cycles``): P⁻ ← D P⁻ D with D = diag(√α,
    √α, 1, …), α = NIS / k of a plain update with the k used ranges (when > 1), into sc.Pi;
    returns (sc.Pi, α) with α = 1 when nothing was inflated."""
    res = range_irls(xp, P, sc.ys, sc.vs, sc.auxs, k, consts, cols, settings, np.int64(IRLS_NONE), 1.0,
                     -1.0, (sc.xs, sc.Ps, sc.nu2), sc.wts, sc.r_eff, w, ext)  # fmt: skip
    alpha = res[2] / k if res[2] == res[2] else 1.0
    Pi = sc.Pi
    if not alpha > 1.0:
        copy_matrix(P, Pi)
        return Pi, 1.0
    inflate_position(P, alpha, Pi)
    return Pi, alpha


@njit(cache=True, error_model="numpy")
def robust_range_update(
    xp, P, meas, s, m, consts, cols, settings, evidence, rp, force_open, out, diag, sc, w, ext
):
    """One robust UWB update over ranges s … s+m−1 of the table ``meas`` = (y, var, aux)
    (classifier → gate → LOO → IRLS) with the :class:`RobustParams` ``rp`` on the range model's
    columns ``cols``; ``evidence`` = (p_soft, p_hard) table columns, ``out`` = (x_out, P_out, ν),
    ``diag`` = (status, weight) table columns, which receive per-range ST_* codes and R/R_eff.

    ``force_open``: the prior is taken as lost: P⁻ inflated, no gate, no IRLS. Returns
    ``(iterations, converged, nis, n_fail, α)`` with n_fail the ranges (not rejected by the
    classifier) failing the χ² gate at the prior — whether or not the strategy applies the gate
    (the lost-track monitor) — and α the factor the position variances of P⁻ were inflated by
    (1: none; the smoother needs it); iterations 0 with every range rejected. ``ext``: None, or
    for one range (m = 1) its anchor offset's state index, the last of ``cols``
    (estimation/anchor_offsets.py)."""
    x_out, P_out, nu = out
    status, weight = diag
    var = meas[1]
    n_gated = gate_and_classify(xp, P, meas, s, m, consts, cols, evidence[0], evidence[1], rp, force_open,
                                status, weight, sc.v_nom, w, ext)  # fmt: skip
    idx = sc.idx
    k = 0
    for j in range(m):
        if status[s + j] == ST_USED:
            idx[k] = j
            k += 1
    if k == 0:
        copy_vector(xp, x_out)
        copy_matrix(P, P_out)
        return 0, False, np.nan, n_gated, 1.0
    # IRLS_NONE as a run-time integer: the literal would type as Literal[int](0) and compile the
    # kernel a second time
    mode = np.int64(IRLS_NONE) if force_open else np.int64(rp.irls_mode)
    gather(idx, k, meas, s, sc.v_nom, sc)
    Pu, alpha = inflate_lost_prior(xp, P, k, consts, cols, settings, sc, w, ext) if force_open else (P, 1.0)
    # 3. + 4. one solve: the least-squares phase, the leave-one-out test at its solution, then IRLS
    # (unless IRLS_NONE); a range rejected by leave-one-out is dropped and the update solved again
    # without the test (at most one range per cycle)
    loo_thr = rp.loo_thr if rp.use_loo else -1.0
    while True:
        it, conv, nis, _, out_l = range_irls(
            xp, Pu, sc.ys, sc.vs, sc.auxs, k, consts, cols, settings, mode, rp.irls_k,
            loo_thr if k >= rp.loo_min else -1.0, (x_out, P_out, sc.nu2), sc.wts, sc.r_eff, w, ext,
        )  # fmt: skip
        if out_l < 0:
            break
        j = idx[out_l]
        status[s + j] = ST_LOO
        weight[s + j] = 0.0
        for q in range(out_l, k - 1):
            idx[q] = idx[q + 1]
        k -= 1
        gather(idx, k, meas, s, sc.v_nom, sc)
        loo_thr = -1.0
    for q in range(k):
        j = idx[q]
        weight[s + j] = var[s + j] / sc.r_eff[q]
        nu[j] = sc.nu2[q]
    return it, conv, nis, n_gated, alpha


def make_scratch(max_m, aux_width, n):
    """:class:`RobustScratch` arrays of :func:`robust_range_update` (allocated in Python: a
    compiled allocator of a record of arrays costs about half a second of compile)."""
    return RobustScratch(
        np.zeros(max_m, np.int64),
        np.zeros(max_m),
        np.zeros(max_m),
        np.zeros((max_m, aux_width)),
        np.zeros(max_m),
        np.zeros(max_m),
        np.zeros(max_m),
        np.zeros(max_m),
        np.zeros(n),
        np.zeros((n, n)),
        np.zeros((n, n)),
    )
