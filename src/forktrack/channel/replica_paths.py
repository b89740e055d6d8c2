"""NLOS-hard through the replica's geometry: traced path lengths for the no-direct-path rows, the
per-path-kind residuals, and the order-1 vs order-2 + diffraction comparison.

The Kolakowski data give, per placement, the direct distance d and the measured ranges r. In the
apartment replica (:mod:`.replica`) the tracer with second-order reflections and diffraction
(:data:`EXTENDED`) gives each NDP ("no direct path") placement its strongest path: length L [m],
kind (reflection, double reflection, diffraction) and interaction loss ℓ [dB]. For fitting
(`channel fit --nlos-hard-offset path`) the NLOS-hard rows' distance becomes L, so the fitted
offset is the residual r − L (the bounce excess L − d comes from the scene, the residual from the
data) and the RSS curve is a function of L; rows whose placement the tracer does not call NLOS-hard
keep L = d. :func:`path_kind_summary` reports, per path kind, the residual r − L and the RSS, and the
least-squares RSS model P = a + b·20 log₁₀(L / 1 m) + c·ℓ over the NLOS-hard placements'
means [dBm] (b ≈ −1 and c ≈ −1 would be free space plus the tracer's interaction loss).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..streams import LinkClass
from .datasets import MeasurementTable
from .replica import KOLAKOWSKI_PREFIX, class_confusion, replica_comparison
from .validate import ks_statistic, wasserstein1

#: the tracer settings of the extended model (``scene.max_bounces: 2``, ``scene.diffraction: true``)
EXTENDED = {"max_bounces": 2, "diffraction": True}
#: the paper's model (the defaults)
ORDER1 = {"max_bounces": 1, "diffraction": False}
#: path kind of an NLOS-hard link timed through the walls (:func:`through_wall`)
THROUGH_WALL = "through_wall"
_HARD = int(LinkClass.NLOS_HARD)


def kolakowski_root(paths: list[str | Path]) -> Path:
    """The one Kolakowski apartment folder among ``paths`` (its floor plan gives the geometry)."""
    roots = [Path(p) for p in paths if (Path(p) / "original" / "dataset_description.pdf").is_file()]
    if len(roots) != 1:
        raise DataError(
            f"--nlos-hard-offset path needs exactly one kolakowski-2018-apartment folder among the data, "
            f"got {len(roots)}",
            field="DATA",
        )
    return roots[0]


def traced_hard_paths(root: str | Path, trace: dict | None = None) -> dict[str, dict[str, Any]]:
    """Per placement group ``kolakowski:<file_id>`` the tracer's class, path kind, L and ℓ."""
    conf = class_confusion(root, **(trace or EXTENDED))
    return {f"{KOLAKOWSKI_PREFIX}{k['file_id']}": k for k in conf["links"]}


def with_traced_paths(
    table: MeasurementTable, root: str | Path, trace: dict | None = None
) -> tuple[MeasurementTable, dict]:
    """The table with every NLOS-hard Kolakowski row's distance replaced by its traced path L
    (``trace``, default :data:`EXTENDED`) when the tracer calls that placement NLOS-hard; and the
    traced links."""
    links = traced_hard_paths(root, trace)
    return over_paths(table, links), links


def over_paths(table: MeasurementTable, links: dict[str, dict]) -> MeasurementTable:
    """The table with every NLOS-hard row's distance replaced by the ``path_m`` of its placement's
    link (group → link) when that link is traced NLOS-hard."""
    dist = table.true_dist_m.copy()
    for g in np.unique(table.group[table.link_class == _HARD]):
        link = links.get(str(g))
        if link is not None and link["tracer"] == "nlos_hard":
            dist[(table.group == g) & (table.link_class == _HARD)] = link["path_m"]
    cols = {k: getattr(table, k) for k in ("range_m", "rss_dbm", "fp_dbm", "link_class", "group", "source")}
    return MeasurementTable(true_dist_m=dist, **cols, provenance=table.provenance)


def through_wall(links: list[dict], threshold_db: float | None,
                 permittivity: float | None = None) -> list[dict]:  # fmt: skip
    """Copies of the traced links in which every NLOS-hard link whose indirect path loses more than
    ``threshold_db`` [dB] is timed along the direct segment through the walls instead, delayed by
    the walls' refraction: path_m = d + (√ε_r − 1)·w, w the wall thickness the segment crosses
    [m] (group index √ε_r of a lossless dielectric slab), path_kind ``through_wall`` (its class,
    and its traced loss ℓ for the RSS, stay). None: no change; 0: every NLOS-hard link.
    ``permittivity``: ε_r of the walls, default the tracer's (concrete, 5.24)."""
    from ..scene.through_wall import through_wall_path_m
    from ..scene.tracer import CONCRETE_PERMITTIVITY

    eps = CONCRETE_PERMITTIVITY if permittivity is None else permittivity
    out = []
    for k in links:
        k = dict(k)
        if (threshold_db is not None and k["tracer"] == "nlos_hard" and k["loss_db"] is not None
                and k["loss_db"] > threshold_db):  # fmt: skip
            wall = float(through_wall_path_m(k["distance_m"], k["crossed_m"], eps))
            k |= {"path_m": wall, "path_kind": THROUGH_WALL, "detour_m": k["path_m"]}
        out.append(k)
    return out


def for_profile(conf: dict[str, Any], profile) -> dict[str, Any]:
    """``conf`` (:func:`~.replica.class_confusion`) with the links as ``profile`` times them: the
    through-wall threshold its fit learned (``extras.nlos_hard_geometry.through_wall``) applied."""
    geometry = (profile.extras or {}).get("nlos_hard_geometry", {})
    t = (geometry.get("through_wall") or {}).get("threshold_db")
    return conf if t is None else conf | {"links": through_wall(conf["links"], t)}


def choose_through_wall(table: MeasurementTable, links: dict[str, dict]) -> dict[str, Any]:
    """The loss threshold of :func:`through_wall`, learned from ``table``'s (training) NLOS-hard
    placements traced NLOS-hard: per placement g its mean measured range r̄_g, direct distance
    d_g, traced path L_g and loss ℓ_g; for a threshold t the timed path is T_g = d_g if ℓ_g > t
    else L_g, and the score is the leave-one-placement-out mean absolute error of the residuals
    r̄_g − T_g about the median of the other placements' residuals [m] (T_g through the walls as
    :func:`through_wall` times it). Candidates: no threshold (∞, the geodesic always), the
    midpoints between consecutive sorted ℓ_g, and 0 (every link through the walls); the smallest
    score wins, ties to the larger t (the geodesic model)."""
    rows = []
    for g in np.unique(table.group[table.link_class == _HARD]):
        k = links.get(str(g))
        if k is None or k["tracer"] != "nlos_hard" or k["loss_db"] is None:
            continue
        sel = (table.group == g) & (table.link_class == _HARD)
        wall = through_wall([k], 0.0)[0]["path_m"]
        rows.append((float(table.range_m[sel].mean()), wall, k["path_m"], k["loss_db"]))
    if len(rows) < 3:
        return {"threshold_db": None, "candidates": [], "placements": len(rows)}
    r, wall, path, loss = (np.array(c) for c in zip(*rows, strict=True))
    ls = np.sort(loss)
    cands = [math.inf, *((0.5 * (ls[1:] + ls[:-1]))[::-1]), 0.0]
    scores = []
    for t in cands:
        res = r - np.where(loss > t, wall, path)
        loo = [abs(res[i] - np.median(np.delete(res, i))) for i in range(len(res))]
        scores.append(float(np.mean(loo)))
    best = int(np.argmin(scores))  # first minimum: candidates run from ∞ downwards
    t = cands[best]
    return {"threshold_db": None if math.isinf(t) else float(t), "placements": len(rows),
            "candidates": [[None if math.isinf(c) else float(c), v]
                           for c, v in zip(cands, scores, strict=True)],
            "criterion": "LOO mean |residual − median of the others| [m]"}  # fmt: skip


def net_of_loss(table: MeasurementTable, links: dict[str, dict], slope: float) -> MeasurementTable:
    """The table with the RSS of every traced-NLOS-hard Kolakowski row reduced by s·ℓ (``slope`` s
    [dB/dB], ℓ the placement's traced interaction loss [dB]): the RSS curve is then fitted net of
    the loss and the two-level sensor adds s·ℓ of each link back (:mod:`.link_offsets`)."""
    shift = np.zeros(len(table))
    for g in np.unique(table.group[table.link_class == _HARD]):
        link = links.get(str(g))
        if link is not None and link["tracer"] == "nlos_hard" and link["loss_db"] is not None:
            shift[(table.group == g) & (table.link_class == _HARD)] = slope * link["loss_db"]
    cols = {k: getattr(table, k) for k in ("true_dist_m", "range_m", "link_class", "group", "source")}
    # first-path power moves with the RSS: FP − RSS (the classifier's feature) is unchanged
    return MeasurementTable(rss_dbm=table.rss_dbm - shift, fp_dbm=table.fp_dbm - shift, **cols,
                            provenance=table.provenance)  # fmt: skip


def path_kind_summary(table: MeasurementTable, links: dict[str, dict]) -> dict[str, Any]:
    """Per path kind of the NLOS-hard rows: placements, rows, residual r − L mean / σ [m], RSS mean
    [dBm]; and the RSS model P = a + b·20 log₁₀ L + c·ℓ fitted to the placements' mean RSS."""
    hard = table.select(table.link_class == _HARD)
    kinds: dict[str, dict[str, Any]] = {}
    design, target = [], []
    for g in np.unique(hard.group):
        link = links.get(str(g))
        if link is None or link["tracer"] != "nlos_hard":
            continue
        rows = hard.group == g
        k = kinds.setdefault(link["path_kind"], {"placements": 0, "rows": 0, "_res": [], "_rss": []})
        k["placements"] += 1
        k["rows"] += int(rows.sum())
        k["_res"].append(hard.error_m[rows])
        k["_rss"].append(hard.rss_dbm[rows])
        design.append([1.0, 20.0 * np.log10(link["path_m"]), link["loss_db"]])
        target.append(float(np.nanmean(hard.rss_dbm[rows])))
    for k in kinds.values():
        res, rss = np.concatenate(k.pop("_res")), np.concatenate(k.pop("_rss"))
        k.update(residual_mean_m=float(res.mean()), residual_std_m=float(res.std()),
                 rss_mean_dbm=float(np.nanmean(rss)))  # fmt: skip
    out: dict[str, Any] = {"kinds": kinds, "rss_model": None}
    if len(target) >= 4:
        coef, *_ = np.linalg.lstsq(np.array(design), np.array(target), rcond=None)
        resid = np.array(target) - np.array(design) @ coef
        out["rss_model"] = {
            "a_dbm": float(coef[0]), "b_per_db_of_path": float(coef[1]),
            "c_per_db_of_interaction": float(coef[2]),
            "rms_residual_db": float(np.sqrt(np.mean(resid**2))), "placements": len(target),
        }  # fmt: skip
    return out


def held_out_groups(profile) -> list[str] | None:
    """The Kolakowski groups a fitted profile held out of its fit (None when it lists none)."""
    groups = profile.extras.get("fit", {}).get("holdout_groups", []) if profile.extras else []
    groups = [g for g in groups if str(g).startswith(KOLAKOWSKI_PREFIX)]
    return groups or None


def side_by_side(root: str | Path, profile, extended_profile, *, seed: int, split: str,
                 realisations: int = 0) -> dict[str, Any]:  # fmt: skip
    """The replica for the paper's order 1 (``profile``) and for order 2 + diffraction
    (``extended_profile``, traced with the settings it was fitted with, default :data:`EXTENDED`), on
    the same placements: those ``extended_profile`` held out of its fit
    (``split="holdout"``, or ``"auto"`` when it lists some), or all (``"all"``). With
    ``realisations`` R > 0 each order also gets the spread of KS / W₁ over seeds seed … seed+R−1
    (:func:`over_realisations`)."""
    from .datasets import read_kolakowski

    if split not in ("auto", "holdout", "all"):
        raise DataError(f"must be auto, holdout or all, got {split!r}", field="--split")
    groups = None if split == "all" else held_out_groups(extended_profile)
    if split == "holdout" and groups is None:
        raise DataError("the profile lists no held-out Kolakowski set-ups (fit with --holdout > 0)",
                        field="--profile-extended")  # fmt: skip
    geometry = (extended_profile.extras or {}).get("nlos_hard_geometry", {})
    table = read_kolakowski(root)
    out: dict[str, Any] = {"split": "all" if groups is None else "holdout"}
    extended = dict(geometry.get("tracer", EXTENDED))
    for key, prof, trace in (("order1", profile, ORDER1), ("order2_diffraction", extended_profile, extended)):
        conf = for_profile(class_confusion(root, **trace), prof)
        out[key] = replica_comparison(root, prof, seed=seed, groups=groups, conf=conf, table=table, **trace)
        if realisations > 0:
            out[key]["realisations"] = over_realisations(root, prof, conf, table, groups, trace,
                                                         range(seed, seed + realisations))  # fmt: skip
    return out


def over_realisations(root, profile, conf: dict, table, groups, trace: dict, seeds) -> dict[str, Any]:
    """Per label, over the seeds in ``seeds`` (new ranging noise and, with ``link_offsets``, new
    per-link offsets): the measured-vs-simulated KS and W₁ (median, 5 / 95 % quantiles, fraction of
    seeds with KS ≤ 0.30); the same KS between two independent simulations (seed s vs s + 1: what a
    model that *is* the truth scores on these placements); and the KS of the measured errors
    against the predictive distribution (the simulations of all seeds pooled). A statistic of one
    realisation of a few placements is itself random; this is its distribution under the model."""
    seeds = list(seeds)
    runs = [replica_comparison(root, profile, seed=s, groups=groups, conf=conf, table=table, **trace)
            for s in [*seeds, seeds[-1] + 1]]  # fmt: skip
    meas = runs[0]["_samples"][0]
    labels: dict[str, Any] = {}
    for k in meas:
        sims = [r["_samples"][1][k] for r in runs]
        if meas[k].size == 0 or any(a.size == 0 for a in sims):
            continue
        ks = np.array([ks_statistic(meas[k], a) for a in sims[:-1]])
        w1 = np.array([wasserstein1(meas[k], a) for a in sims[:-1]])
        null = np.array([ks_statistic(a, b) for a, b in itertools.pairwise(sims)])
        labels[k] = {
            "ks": _quantiles(ks), "wasserstein_m": _quantiles(w1),
            "ks_at_most_0_30": float(np.mean(ks <= 0.30)),
            "ks_model_vs_model": _quantiles(null),
            "ks_predictive": ks_statistic(meas[k], np.concatenate(sims[:-1])),
            "wasserstein_predictive_m": wasserstein1(meas[k], np.concatenate(sims[:-1])),
        }  # fmt: skip
    return {"seeds": [seeds[0], seeds[-1]], "count": len(seeds), "labels": labels}


def _quantiles(a: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(a)), "p05": float(np.quantile(a, 0.05)),
            "p95": float(np.quantile(a, 0.95))}  # fmt: skip
