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
   ranges left, the update is solved with all of them (cost Γ) and without each range l (Γ₋ₗ); the
   range whose exclusion reduces the minimum cost most is rejected if ``Γ − Γ₋ₗ > χ²₁⁻¹(loo_probability)``
   (for a linear model Γ − Γ₋ₗ is the squared deletion residual of range l, χ²(1) under the model);
4. **huber** / **cauchy** — M-estimation by iteratively reweighted least squares *inside* the
   Gauss-Newton iterations: at every iterate xᵢ each range's standardised residual
   ``e_l = (y_l − h_l(xᵢ)) / σ_l`` gives a weight ``w_l = ψ(e_l)/e_l`` and the step uses
   ``R_l / w_l``. Huber: ``w = min(1, k/|e|)``, default k = 2.0 (the textbook 1.345 gives 95 %
   efficiency at the Gaussian; the LOS-corrected ranges have heavier tails than σ = 0.1 m says,
   and k = 2.0 was chosen on scenario-a and -b together); Cauchy: ``w = 1 / (1 + (e/c)²)``,
   c = 2.385 (95 % efficiency). IRLS starts from the plain least-squares iterate. The line search works on the
   surrogate with the weights fixed, which majorises the robust cost
   ``Γ_ρ = Σ 2ρ(e_l) + (x − x⁻)ᵀP⁻⁻¹(x − x⁻)``, so every accepted step decreases Γ_ρ; the loop stops when
   Γ_ρ's relative decrease is below ``tol``. The posterior covariance (Joseph form) is linearised
   at the final iterate with the final weights.

Diagnostics: every range row gets a status (:class:`RangeStatus`) and an effective weight
``R_l / R_l,eff`` (1 = used as is, 0 = rejected); every update reports how many ranges it rejected
and down-weighted (weight < :data:`DOWNWEIGHT_LEVEL`).

The base configurations (no strategy) keep the plain kernel and loop untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit

from forktrack.errors import ForktrackError
from forktrack.estimation.iekf import (
    _cost,
    _ht_w,
    _joseph,
    _line_search,
    _start,
    _step,
    iekf_kernel,
    make_work,
)
from forktrack.estimation.motion import N_STATE, predict_inplace, wrap_angle
from forktrack.estimation.observations import obs_cols, obs_eval

#: a range whose effective weight is below this counts as down-weighted (IRLS, inflation).
DOWNWEIGHT_LEVEL = 0.5

IRLS_NONE, IRLS_HUBER, IRLS_CAUCHY = 0, 1, 2
_IRLS_CODES = {"none": IRLS_NONE, "huber": IRLS_HUBER, "cauchy": IRLS_CAUCHY}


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
        if self.irls not in _IRLS_CODES:
            raise ForktrackError(f"irls must be one of {tuple(_IRLS_CODES)}, got {self.irls!r}", field="irls")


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


@njit(cache=True, error_model="numpy", inline="always")
def irls_weight(mode, e, k):
    """IRLS weight ψ(e)/e of a standardised residual e: Huber (mode 1) or Cauchy (mode 2)."""
    if mode == 1:
        a = abs(e)
        return 1.0 if a <= k else k / a
    if mode == 2:
        q = e / k
        return 1.0 / (1.0 + q * q)
    return 1.0


@njit(cache=True, error_model="numpy", inline="always")
def irls_rho2(mode, e, k):
    """2ρ(e): the robust loss of a standardised residual (e² for least squares)."""
    if mode == 1:
        a = abs(e)
        return e * e if a <= k else 2.0 * k * a - k * k
    if mode == 2:
        return k * k * math.log1p((e / k) * (e / k))
    return e * e


@njit(cache=True, error_model="numpy", inline="always")
def _reweight(mode, kc, y, h, var, m, r_eff, wts):
    for j in range(m):
        e = (y[j] - h[j]) / math.sqrt(var[j])
        w = irls_weight(mode, e, kc)
        if w < 1e-12:
            w = 1e-12
        wts[j] = w
        r_eff[j] = var[j] / w


@njit(cache=True, error_model="numpy", inline="always")
def _robust_cost(mode, kc, y, h, var, m, g, xn, xp):
    c = 0.0
    for j in range(m):
        c += irls_rho2(mode, (y[j] - h[j]) / math.sqrt(var[j]), kc)
    for k in range(N_STATE):
        c += g[k] * (xn[k] - xp[k])
    return c


@njit(cache=True, error_model="numpy")
def irls_range_kernel(xp, P, y, var, m, anchors, rows, tag_z, lever, lin_H, max_iter, tol, mode, kc,
                      x_out, P_out, nu_out, w_out, r_eff, work):  # fmt: skip
    """IEKF update of ranges with IRLS weights (Huber mode 1, Cauchy mode 2, plain 0).

    Returns ``(iterations, converged, nis, cost)``: NIS at the prior with the nominal variances,
    ``cost`` the final Γ (plain) or Γ_ρ (IRLS). ``w_out`` receives the final weights. Mode 0 gives
    exactly :func:`~forktrack.estimation.iekf.iekf_kernel`'s result. IRLS starts from the plain
    (least-squares) solution, not from the prior, so a prior far off does not make every range an
    outlier of the redescending Cauchy loss."""
    h, H, hn, Hn, HP, S, L, w, g, gn, xc, xn, htw, K, A, B, cols = work
    nc = obs_cols(0, cols)
    obs_eval(0, xp, m, anchors, rows, tag_z, lever, 1.0, lin_H, h, H)
    for j in range(m):
        r_eff[j] = var[j]
        w_out[j] = 1.0
    gam = _start(0, xp, y, var, m, h, g, xc, nu_out)
    nis = np.nan
    rob = gam
    # phase 0: the plain IEKF (weights 1) to its minimum; phase 1 (IRLS modes): reweight from there
    phase = 0
    it, converged, last_in_n = 0, False, False
    while it < max_iter:
        if not _step(0, y, h, H, cols, nc, P, r_eff, m, g, HP, S, L, w):
            it = 0
            break
        it += 1
        last_in_n = False
        if it == 1:
            nis = 0.0
            for j in range(m):
                nis += nu_out[j] * w[j]
        done = gam <= 1e-300
        if not done:
            _ht_w(H, cols, nc, w, m, htw)
            accepted, gam_n = _line_search(0, y, xp, P, r_eff, m, g, htw, gam, tol, anchors, rows, tag_z,
                                           lever, 1.0, lin_H, gn, xn, hn, Hn)  # fmt: skip
            if accepted:
                g, gn, xc, xn, h, hn, H, Hn = gn, g, xn, xc, hn, h, Hn, H
                last_in_n = True
                if phase == 1:
                    rob_n = _robust_cost(mode, kc, y, h, var, m, g, xc, xp)
                    rel = (rob - rob_n) / rob if rob > 0.0 else 0.0
                    rob = rob_n
                    _reweight(mode, kc, y, h, var, m, r_eff, w_out)
                    gam = _cost(0, y, h, r_eff, m, g, xc, xp)
                else:
                    rel = (gam - gam_n) / gam
                    gam = gam_n
                    rob = gam
                done = rel < tol
            else:
                done = True
        if done:
            if mode != 0 and phase == 0:
                phase = 1  # start IRLS at the least-squares solution (h, H are at xc)
                _reweight(mode, kc, y, h, var, m, r_eff, w_out)
                gam = _cost(0, y, h, r_eff, m, g, xc, xp)
                rob = _robust_cost(mode, kc, y, h, var, m, g, xc, xp)
                continue
            converged = True
            break
    if it == 0:
        x_out[:] = xp
        P_out[:, :] = P
        return 0, False, nis, rob
    if mode != 0:
        # covariance at the final iterate with the final weights (h, H are at xc)
        if not _step(0, y, h, H, cols, nc, P, r_eff, m, g, HP, S, L, w):
            x_out[:] = xp
            P_out[:, :] = P
            return 0, False, nis, rob
        _joseph(P, H, cols, nc, HP, L, r_eff, m, K, A, B, P_out)
    else:
        _joseph(P, Hn if last_in_n else H, cols, nc, HP, L, r_eff, m, K, A, B, P_out)
    x_out[:] = xc
    x_out[6] = wrap_angle(x_out[6])
    return it, converged, nis, rob


@njit(cache=True, error_model="numpy", inline="always")
def _gather(idx, k, rng, var, rows, ys, vs, rs):
    for j in range(k):
        ys[j] = rng[idx[j]]
        vs[j] = var[idx[j]]
        rs[j] = rows[idx[j]]


@njit(cache=True, error_model="numpy")
def robust_range_update(xp, P, rng, var, rows, m, anchors, tag_z, lever, lin_H, max_iter, tol, p_soft, p_hard,
                        use_cls, use_gate, use_loo, mode, params, force_open, x_out, P_out, nu, status,
                        weight, scratch, work):  # fmt: skip
    """One robust UWB update over the m ranges of a cycle (classifier → gate → LOO → IRLS).

    ``params`` = (gate threshold, LOO threshold, LOO min ranges, IRLS constant, hard-reject
    probability, soft variance factor, hard variance factor). Writes per-range ``status``
    (:class:`RangeStatus` codes) and ``weight`` (R/R_eff).

    ``force_open``: the prior is taken as lost (see ``RobustConfig.reopen_cycles``): P⁻ is inflated
    and the plain update used. Returns ``(iterations, converged, nis, n_fail)`` with n_fail the
    ranges (not rejected by the classifier) that fail the χ² gate at the prior — whether or not the
    strategy applies the gate (the lost-track monitor); iterations 0 with every range rejected."""
    idx, ys, vs, rs, v_nom, wts, r_eff, nu2, xs, Ps, Pi = scratch
    gate_thr, loo_thr, loo_min, kc, hard_p, soft_s, hard_s = (
        params[0], params[1], int(params[2]), params[3], params[4], params[5], params[6])  # fmt: skip
    h, H = work[0], work[1]
    for j in range(m):
        status[j] = 0
        weight[j] = 1.0
        v_nom[j] = var[j]
    # 1. classifier evidence
    if use_cls:
        for j in range(m):
            ph = p_hard[j]
            ps = p_soft[j]
            if ph >= hard_p:
                status[j] = 3
                weight[j] = 0.0
            elif ph == ph and ps == ps:
                f = 1.0 + ps * (soft_s - 1.0) + ph * (hard_s - 1.0)
                v_nom[j] = var[j] * f
                weight[j] = 1.0 / f
    # 2. χ² gate per range at the prior. Always evaluated: the count of failing ranges is the
    # lost-track monitor; applied only by strategies with the gate and while the prior is not lost
    n_gated = 0
    if True:
        obs_eval(0, xp, m, anchors, rows, tag_z, lever, 1.0, lin_H, h, H)
        for j in range(m):
            if status[j] != 0:
                continue
            s = v_nom[j]
            for a in range(2):
                for b in range(2):
                    s += H[j, a] * P[a, b] * H[j, b]
            v = rng[j] - h[j]
            if v * v / s > gate_thr:
                n_gated += 1
                if use_gate and not force_open:
                    status[j] = 1
                    weight[j] = 0.0
    k = 0
    for j in range(m):
        if status[j] == 0:
            idx[k] = j
            k += 1
    if k == 0:
        x_out[:] = xp
        P_out[:, :] = P
        return 0, False, np.nan, n_gated
    Pu = P
    if force_open:
        # the prior is lost: inflate the position block of P⁻ to the innovations' size; no gate, no IRLS
        _gather(idx, k, rng, v_nom, rows, ys, vs, rs)
        res = irls_range_kernel(xp, P, ys, vs, k, anchors, rs, tag_z, lever, lin_H, max_iter, tol, 0, kc,
                                xs, Ps, nu2, wts, r_eff, work)  # fmt: skip
        alpha = res[2] / k if res[2] == res[2] else 1.0
        Pi[:, :] = P
        if alpha > 1.0:  # P⁻ ← D P⁻ D, D = diag(√α, √α, 1, …): position σ × √α, correlations kept
            d = math.sqrt(alpha)
            for a in range(N_STATE):
                for b in range(N_STATE):
                    Pi[a, b] = P[a, b] * (d if a < 2 else 1.0) * (d if b < 2 else 1.0)
        Pu = Pi
        mode = 0
    # 3. leave one out
    if use_loo and k >= loo_min:
        _gather(idx, k, rng, v_nom, rows, ys, vs, rs)
        res = irls_range_kernel(xp, Pu, ys, vs, k, anchors, rs, tag_z, lever, lin_H, max_iter, tol, 0, kc,
                                xs, Ps, nu2, wts, r_eff, work)  # fmt: skip
        if res[0] > 0:
            full = res[3]
            best, best_l = -1.0, -1
            for l_out in range(k):
                q = 0
                for j in range(k):
                    if j != l_out:
                        ys[q] = rng[idx[j]]
                        vs[q] = v_nom[idx[j]]
                        rs[q] = rows[idx[j]]
                        q += 1
                r2 = irls_range_kernel(xp, Pu, ys, vs, k - 1, anchors, rs, tag_z, lever, lin_H, max_iter, tol,
                                       0, kc, xs, Ps, nu2, wts, r_eff, work)  # fmt: skip
                if r2[0] > 0 and full - r2[3] > best:
                    best = full - r2[3]
                    best_l = l_out
            if best_l >= 0 and best > loo_thr:
                j = idx[best_l]
                status[j] = 2
                weight[j] = 0.0
                for q in range(best_l, k - 1):
                    idx[q] = idx[q + 1]
                k -= 1
    # 4. final update (IRLS if mode != 0)
    _gather(idx, k, rng, v_nom, rows, ys, vs, rs)
    it, conv, nis, _ = irls_range_kernel(xp, Pu, ys, vs, k, anchors, rs, tag_z, lever, lin_H, max_iter, tol,
                                         mode, kc, x_out, P_out, nu2, wts, r_eff, work)  # fmt: skip
    for q in range(k):
        j = idx[q]
        weight[j] = var[j] / r_eff[q]
        nu[j] = nu2[q]
    return it, conv, nis, n_gated


@njit(cache=True)
def make_scratch(max_m):
    """Work arrays of :func:`robust_range_update`."""
    return (np.zeros(max_m, np.int64), np.zeros(max_m), np.zeros(max_m), np.zeros(max_m, np.int64),
            np.zeros(max_m), np.zeros(max_m), np.zeros(max_m), np.zeros(max_m), np.zeros(N_STATE),
            np.zeros((N_STATE, N_STATE)), np.zeros((N_STATE, N_STATE)))  # fmt: skip


@njit(cache=True, error_model="numpy")
def run_events_robust(x, P, t, codes, idx, ev_t, bounds, rows, rng, var, p_soft, p_hard, anchors, imu_y,
                      imu_var, flow_y, flow_dt, flow_var, tag_z, lever, q_lin, q_ang, max_iter, tol, max_m,
                      use_cls, use_gate, use_loo, mode, params, reopen, out_state, out_cov, out_t, out_code,
                      out_it, out_conv, out_nis, out_rej, out_down, status, weight):  # fmt: skip
    """:func:`forktrack.estimation.locator._run_events` with :func:`robust_range_update` for UWB
    batches; also writes per-range ``status``/``weight`` and per-update rejected / down-weighted
    counts."""
    work = make_work(max_m)
    scratch = make_scratch(max_m)
    xo = np.zeros(N_STATE)
    Po = np.zeros((N_STATE, N_STATE))
    nu = np.zeros(max_m)
    lin = np.zeros((1, N_STATE))
    bad_streak = 0
    for e in range(codes.shape[0]):
        dt = ev_t[e] - t
        if dt > 0.0:
            predict_inplace(x, P, dt, q_lin, q_ang)
            t = ev_t[e]
        c = codes[e]
        b = idx[e]
        r = e + 1
        if c == 0:
            s = bounds[b]
            m = bounds[b + 1] - s
            it, conv, nis, nbad = robust_range_update(
                x, P, rng[s : s + m], var[s : s + m], rows[s : s + m], m, anchors, tag_z, lever, lin,
                max_iter, tol, p_soft[s : s + m], p_hard[s : s + m], use_cls, use_gate, use_loo, mode, params,
                bad_streak >= reopen, xo, Po, nu, status[s : s + m], weight[s : s + m], scratch, work,
            )  # fmt: skip
            nrej = 0
            ndown = 0
            for j in range(s, s + m):
                if status[j] != 0:
                    nrej += 1
                elif weight[j] < DOWNWEIGHT_LEVEL:
                    ndown += 1
            if 2 * nbad >= m and nbad > 0:
                bad_streak += 1
            else:
                bad_streak = 0
            out_rej[r] = nrej
            out_down[r] = ndown
            res = (it, conv, nis)
        elif c == 1:
            res = iekf_kernel(x, P, imu_y[b], imu_var, 4, 1, anchors, rows, tag_z, lever, 1.0, lin,
                              max_iter, tol, xo, Po, nu, work)  # fmt: skip
        else:
            res = iekf_kernel(x, P, flow_y[b], flow_var, 3, 2, anchors, rows, tag_z, lever, flow_dt[b], lin,
                              max_iter, tol, xo, Po, nu, work)  # fmt: skip
        x[:] = xo
        P[:, :] = Po
        out_state[r, :] = x
        out_cov[r, 0] = P[0, 0]
        out_cov[r, 1] = P[0, 1]
        out_cov[r, 2] = P[1, 1]
        out_t[r] = t
        out_code[r] = c
        out_it[r], out_conv[r], out_nis[r] = res
