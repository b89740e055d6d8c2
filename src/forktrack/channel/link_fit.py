"""Fit the two-level channel model (:mod:`.link_offsets`): per class, the placements' persistent
offsets about the class curve and the within-placement noise (a variance-components fit).

For class c with training rows y_gj (range error r − L [m], or RSS [dBm]) of placements g at
distance d_g, and the chosen mean network μ(d) of :mod:`.fit`:

    b̂_g   = mean_j y_gj − mean_j μ₋g(d_gj)                       out-of-group offset
    σ_w²  = Σ_g Σ_j (y_gj − ȳ_g)² / (N − G)                      pooled within-placement variance

μ₋g is the mean network (same hyper-parameters) refitted without placement g (leave one group
out), so b̂_g is the offset a *new* placement shows about the curve — an in-sample curve would
absorb part of it. Var(b̂_g) = τ² + σ_w²/n_g with n_g ≈ 100–200 rangings per placement, so b̂_g is
used as a draw of the random effect itself (its noise share σ_w²/n_g is < 1 % of τ² here). The
between-placement scale follows the class's fitted σ curve σ_t(d) (itself fitted on out-of-group
residuals, :mod:`.fit`): τ(d)² = σ_t(d)² − σ_w², and the model keeps the standardised offsets
ζ_g = b̂_g / τ(d_g), rescaled to unit RMS, as an empirical distribution
(:func:`.link_offsets.quantile_map`). Classes with fewer than :data:`MIN_PLACEMENTS` training
placements keep independent draws.
"""

from __future__ import annotations

import numpy as np

from .link_offsets import ClassLinkOffsets, LinkOffsetModel, between_sigma
from .mlp import hetero_predict

MIN_PLACEMENTS = 3
#: default correlation length λ of the per-link field [m] (not fitted: docs/channel-paths.md)
DEFAULT_CORRELATION_M = 1.0


def placement_effects(d: np.ndarray, y: np.ndarray, groups: np.ndarray, params: dict, seed: int,
                      cfg) -> tuple[np.ndarray, float]:  # fmt: skip
    """(b̂_g per group in ``np.unique(groups)`` order, σ_w) of rows (d, y, groups) for the mean
    network ``params["mean"]`` of :func:`.fit.fit_net` (module docstring for the equations)."""
    from .fit import fit_net

    names = np.unique(groups)
    effects = np.empty(names.size)
    ss, dof = 0.0, 0
    for i, g in enumerate(names):
        te = groups == g
        tr = ~te
        x0, sx = float(np.mean(d[tr])), float(np.std(d[tr])) or 1.0
        y0, sy = float(np.mean(y[tr])), float(np.std(y[tr])) or 1.0
        net = fit_net(params["mean"], seed, cfg, (d[tr] - x0) / sx, (y[tr] - y0) / sy, groups[tr])
        pred = net.predict(((d[te] - x0) / sx)[:, None]) * sy + y0
        effects[i] = float(np.mean(y[te]) - np.mean(pred))
        ss += float(np.sum((y[te] - np.mean(y[te])) ** 2))
        dof += int(te.sum()) - 1
    return effects, float(np.sqrt(ss / max(dof, 1)))


def standardised(effects: np.ndarray, total_sigma: np.ndarray, within_sigma: float) -> tuple[float, ...]:
    """ζ_g = b̂_g / τ(d_g), τ = √max(σ_t² − σ_w², (σ_t / 10)²) (floored: a σ curve at or below the
    within-placement σ would blow ζ up), rescaled to unit RMS so that the two-level marginal spread
    is the σ curve's; sorted."""
    tau = np.maximum(between_sigma(total_sigma, within_sigma), 0.1 * np.asarray(total_sigma, float))
    zeta = np.asarray(effects, float) / tau
    rms = float(np.sqrt(np.mean(zeta**2)))
    return tuple(np.sort(zeta / rms if rms > 0 else zeta))


def class_link_offsets(t, fit: dict, seed: int, cfg, loss_slope: float = 0.0) -> ClassLinkOffsets | None:
    """The two-level model of one class's training rows ``t`` (a MeasurementTable) from its range
    and RSS studies ``fit["range"]``, ``fit["rss"]`` (their chosen networks; σ_t(d) of the stored
    model standardises the offsets); None with < :data:`MIN_PLACEMENTS` placements."""
    out = {}
    for q, y_all in (("range", t.error_m), ("rss", t.rss_dbm)):
        ok = np.isfinite(y_all)
        d, y, g = t.true_dist_m[ok], y_all[ok], t.group[ok]
        names = np.unique(g)
        if names.size < MIN_PLACEMENTS:
            return None
        effects, within = placement_effects(d, y, g, fit[q]["params"], seed, cfg)
        d_g = np.array([np.mean(d[g == n]) for n in names])
        out[q] = (standardised(effects, hetero_predict(fit[q]["model"], d_g)[1], within), within)
    return ClassLinkOffsets(
        effects=out["range"][0], within_sigma_m=out["range"][1],
        rss_effects=out["rss"][0], rss_within_sigma_db=out["rss"][1], rss_loss_slope=loss_slope,
    )  # fmt: skip


def link_offset_model(
    classes: dict[str, ClassLinkOffsets | None], correlation_m: float
) -> LinkOffsetModel | None:
    """The profile's block from the per-class models (None entries dropped; None if none is left)."""
    kept = tuple((k, m) for k, m in classes.items() if m is not None)
    return LinkOffsetModel(correlation_m=correlation_m, classes=kept) if kept else None
