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

from .link_offsets import CLASS_KEYS, ClassLinkOffsets, LinkOffsetModel, between_sigma, quantile_map
from .mlp import hetero_predict

MIN_PLACEMENTS = 3
#: default correlation length λ of the per-link field [m] (not fitted: docs/channel-paths.md)
DEFAULT_CORRELATION_M = 1.0


def placement_effects(d: np.ndarray, y: np.ndarray, groups: np.ndarray, params: dict, seed: int,
                      cfg, *, predictions: bool = False):  # fmt: skip
    """(b̂_g per group in ``np.unique(groups)`` order, σ_w) of rows (d, y, groups) for the mean
    network ``params["mean"]`` of :func:`.fit.fit_net` (module docstring for the equations); with
    ``predictions`` also every row's leave-one-group-out prediction μ₋g(d)."""
    from .fit import fit_net

    names = np.unique(groups)
    effects = np.empty(names.size)
    loo = np.empty(len(y))
    ss, dof = 0.0, 0
    for i, g in enumerate(names):
        te = groups == g
        tr = ~te
        x0, sx = float(np.mean(d[tr])), float(np.std(d[tr])) or 1.0
        y0, sy = float(np.mean(y[tr])), float(np.std(y[tr])) or 1.0
        net = fit_net(params["mean"], seed, cfg, (d[tr] - x0) / sx, (y[tr] - y0) / sy, groups[tr])
        pred = net.predict(((d[te] - x0) / sx)[:, None]) * sy + y0
        loo[te] = pred
        effects[i] = float(np.mean(y[te]) - np.mean(pred))
        ss += float(np.sum((y[te] - np.mean(y[te])) ** 2))
        dof += int(te.sum()) - 1
    within = float(np.sqrt(ss / max(dof, 1)))
    return (effects, within, loo) if predictions else (effects, within)


def loo_joint_nll(r: np.ndarray, groups: np.ndarray, sigma_t: np.ndarray, within: float, zeta: np.ndarray,
                  tau: np.ndarray, nodes: int = 400) -> tuple[float, float]:  # fmt: skip
    """Held-out check of the two models on the training placements: per-ranging NLL [nats] of each
    placement's residuals r (about the leave-one-out curve μ₋g) *jointly*,

        independent:  −Σ_j log N(r_j; 0, σ_t²)
        two-level:    −log ∫ Π_j N(r_j; τ_g q, σ_w²) dG₋g(q)      (``nodes`` quadrature points)

    G₋g the offset distribution without placement g (its ζ left out of the empirical quantile map);
    ``zeta``, ``tau`` per group in ``np.unique(groups)`` order, ``sigma_t`` per row. σ_t comes from
    the class's fitted σ curve (out-of-group residuals, but the curve saw g: mildly optimistic for
    the independent model)."""
    from scipy.special import logsumexp

    u = (np.arange(nodes) + 0.5) / nodes
    sw = max(float(within), 1e-6)
    total_i = total_2 = 0.0
    for i, g in enumerate(np.unique(groups)):
        rg, sg = r[groups == g], sigma_t[groups == g]
        total_i += float(np.sum(0.5 * np.log(2 * np.pi * sg**2) + rg**2 / (2 * sg**2)))
        b = tau[i] * quantile_map(np.delete(zeta, i), u)
        sq = np.sum(rg**2) - 2 * b * np.sum(rg) + rg.size * b**2  # Σ_j (r_j − b)² per node
        ll = -0.5 * rg.size * np.log(2 * np.pi * sw**2) - sq / (2 * sw**2)
        total_2 -= float(logsumexp(ll) - np.log(nodes))
    return total_i / len(r), total_2 / len(r)


def standardised(effects: np.ndarray, total_sigma: np.ndarray, within_sigma: float,
                 *, sort: bool = True) -> tuple[float, ...]:  # fmt: skip
    """ζ_g = b̂_g / τ(d_g), τ = √max(σ_t² − σ_w², (σ_t / 10)²) (floored: a σ curve at or below the
    within-placement σ would blow ζ up), rescaled to unit RMS so that the two-level marginal spread
    is the σ curve's; sorted (or in the order given)."""
    zeta = np.asarray(effects, float) / between_tau(total_sigma, within_sigma)
    rms = float(np.sqrt(np.mean(zeta**2)))
    zeta = zeta / rms if rms > 0 else zeta
    return tuple(np.sort(zeta) if sort else zeta)


def between_tau(total_sigma: np.ndarray, within_sigma: float) -> np.ndarray:
    """The floored between-placement σ of :func:`standardised`."""
    return np.maximum(between_sigma(total_sigma, within_sigma), 0.1 * np.asarray(total_sigma, float))


def class_link_offsets(t, fit: dict, seed: int, cfg, loss_slope: float = 0.0):
    """The two-level model of one class's training rows ``t`` (a MeasurementTable) from its range
    and RSS studies ``fit["range"]``, ``fit["rss"]`` (their chosen networks; σ_t(d) of the stored
    model standardises the offsets), and the range check of :func:`loo_joint_nll`
    ({"independent", "two_level"} [nats/ranging]); (None, None) with < :data:`MIN_PLACEMENTS`
    placements."""
    out, check = {}, None
    for q, y_all in (("range", t.error_m), ("rss", t.rss_dbm)):
        ok = np.isfinite(y_all)
        d, y, g = t.true_dist_m[ok], y_all[ok], t.group[ok]
        names = np.unique(g)
        if names.size < MIN_PLACEMENTS:
            return None, None
        effects, within, loo = placement_effects(d, y, g, fit[q]["params"], seed, cfg, predictions=True)
        d_g = np.array([np.mean(d[g == n]) for n in names])
        sig_g = hetero_predict(fit[q]["model"], d_g)[1]
        out[q] = (standardised(effects, sig_g, within), within)
        if q == "range":
            zeta = np.array(standardised(effects, sig_g, within, sort=False))
            # τ as the sensor applies it: √max(σ_t² − σ_w², 0) at the placement's distance
            sig_rows = hetero_predict(fit[q]["model"], d)[1]
            nll = loo_joint_nll(y - loo, g, sig_rows, within, zeta, between_sigma(sig_g, within))
            check = {"loo_joint_nll_independent": nll[0], "loo_joint_nll_two_level": nll[1]}
    model = ClassLinkOffsets(
        effects=out["range"][0], within_sigma_m=out["range"][1],
        rss_effects=out["rss"][0], rss_within_sigma_db=out["rss"][1], rss_loss_slope=loss_slope,
    )  # fmt: skip
    return model, check


def link_offset_model(
    classes: dict[str, ClassLinkOffsets | None], correlation_m: float
) -> LinkOffsetModel | None:
    """The profile's block from the per-class models (None entries dropped; None if none is left)."""
    kept = tuple((k, m) for k, m in classes.items() if m is not None)
    return LinkOffsetModel(correlation_m=correlation_m, classes=kept) if kept else None


def profile_link_offsets(
    train, fits: dict, present: list[int], cfg, geometry: dict | None
) -> LinkOffsetModel | None:
    """The profile's block for the fitted classes ``present`` of ``train`` (``fits[c]``: the class's
    studies; its ``link_offsets`` entry receives the :func:`loo_joint_nll` check). NLOS-hard takes
    the RSS slope over the interaction loss from the traced geometry (0 without one)."""
    slope = float((geometry or {}).get("rss_loss_slope_db_per_db", 0.0))
    models = {}
    for c in present:
        seed = int(np.random.SeedSequence([cfg.seed, 4, c]).generate_state(1)[0] % (2**31 - 1))
        models[CLASS_KEYS[c]], check = class_link_offsets(train.of_class(c), fits[c], seed, cfg,
                                                          slope if c == 2 else 0.0)  # fmt: skip
        if check is not None:
            fits[c]["link_offsets"] = check
    return link_offset_model(models, cfg.link_correlation_m)
