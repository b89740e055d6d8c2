"""`forktrack channel cv`: K-fold cross-validation of `channel fit` over the placements of the
Kolakowski apartment replica (docs/channel-paths.md, "Cross-validation over placements").

Every placement of the data set (57 file ids, 36 with rangings) is held out exactly once
(:func:`forktrack.channel.crossval.placement_folds`, strata: label × has rangings); fold k's
profile is fitted (:func:`.channel.fit_held_out`, the same fit as `channel fit` with the fold as
its held-out set) on the other folds and simulates fold k's placements in the replica
(:func:`forktrack.channel.replica.replica_comparison`, the tracer the profile was fitted for:
order 2 + diffraction with ``--nlos-hard-offset path``, the paper's order 1 otherwise). The
out-of-fold range errors r − d [m] are pooled per data-set label and compared with the measured
ones over R realisations, against the noise floor of the model vs itself
(:func:`forktrack.channel.crossval.pooled_statistics`). Other data sets given with the apartment
are in every training fold and never evaluated (they have no replica geometry).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..io.atomic import atomic_write_text
from ..streams import LINK_CLASS_NAMES


def _strata(root: Path, table) -> tuple[dict[int, tuple[int, int]], dict[int, str], dict[int, str]]:
    """Per file id: stratum (0 with rangings / 1 without, label class), group name, label name."""
    from ..channel.datasets import KOLAKOWSKI_LABELS
    from ..channel.replica import KOLAKOWSKI_PREFIX, placements

    _, labels = placements(root)
    ranged = set(np.unique(table.group).tolist())
    group = {fid: f"{KOLAKOWSKI_PREFIX}{fid}" for fid in labels}
    cls = {fid: int(KOLAKOWSKI_LABELS[labels[fid]]) for fid in labels}
    strata = {fid: (0 if group[fid] in ranged else 1, cls[fid]) for fid in labels}
    return strata, group, {fid: LINK_CLASS_NAMES[c] for fid, c in cls.items()}


def cross_validate(data: Sequence[str | Path], cfg, *, folds: int, seed: int, realisations: int,
                   out: Path | None = None, range_column: str = "dist_m",
                   progress: Callable[[str], None] | None = None) -> dict[str, Any]:  # fmt: skip
    """K-fold cross-validation of the fit ``cfg`` (a :class:`~forktrack.channel.fit.FitConfig`;
    its ``holdout`` is ignored) over the replica's placements; folds from ``seed``, realisations
    seed … seed + R (R ≥ 2). With ``out`` the fold profiles go to ``out/folds/``. JSON-ready."""
    from ..channel.crossval import fold_seed, placement_folds, run_folds
    from ..channel.datasets import read_all
    from ..channel.replica import class_confusion, replica_comparison
    from ..channel.replica_paths import EXTENDED, ORDER1, for_profile, kolakowski_root
    from .channel import fit_held_out

    if realisations < 2:
        raise DataError(f"need at least 2 realisations, got {realisations}", field="--realisations")
    root = kolakowski_root(list(data))
    table = read_all(data, range_column=range_column)
    strata, group, label = _strata(root, table)
    ranged = [fid for fid, s in strata.items() if s[0] == 0]
    if folds > len(ranged):
        raise DataError(f"{folds} folds for {len(ranged)} placements with rangings", field="--folds")
    fold_list = placement_folds(strata, folds, seed)
    trace = {**EXTENDED, "path_rule": cfg.path_rule} if cfg.nlos_hard_offset == "path" else dict(ORDER1)
    conf = class_confusion(root, **trace)
    fit_cfg = dataclasses.replace(cfg, holdout=0.0)

    def fit(train: list, test: list):
        k = next(i for i, f in enumerate(fold_list) if list(f) == test)
        profile, _, _ = fit_held_out(data, fit_cfg, name=f"cv-fold-{k}", table=table,
                                     held_groups=sorted(group[f] for f in test))  # fmt: skip
        if out is not None:
            from ..channel import save_profile

            (out / "folds").mkdir(parents=True, exist_ok=True)
            save_profile(profile, out / "folds" / f"fold-{k}.yaml")
        if progress:
            progress(f"fold {k + 1}/{folds} fitted ({len(test)} placements held out)")
        return profile

    def simulate(profile, test: list, s: int, k: int) -> dict[int, np.ndarray]:
        r = replica_comparison(root, profile, seed=fold_seed(s, k), groups=[group[f] for f in test],
                               conf=for_profile(conf, profile), table=table, **trace)  # fmt: skip
        return {fid: es for fid, (_, es) in r["_by_link"].items() if es is not None}

    seeds = list(range(seed, seed + realisations + 1))
    models, sims = run_folds(fold_list, fit, simulate, seeds)
    measured = {fid: table.error_m[table.group == group[fid]] for fid in ranged}
    oof = {}  # every placement's link as the model of its fold times it
    for model, test in zip(models, fold_list, strict=True):
        oof |= {k["file_id"]: k for k in for_profile(conf, model)["links"] if k["file_id"] in test}
    thresholds = [(m.extras.get("nlos_hard_geometry", {}).get("through_wall") or {}).get("threshold_db")
                  for m in models]  # fmt: skip
    return summarise(measured, sims, conf | {"links": list(oof.values())}, fold_list, label) | {
        "fold_through_wall_db": thresholds if cfg.through_wall else None,
        "folds": folds, "seed": seed, "seeds": [seeds[0], seeds[-1]], "tracer": trace,
        "fit": {"nlos_hard_offset": cfg.nlos_hard_offset, "path_rule": cfg.path_rule,
                "link_offsets": cfg.link_offsets, "trials": cfg.trials, "seed": cfg.seed},
        "fold_placements": [sorted(int(f) for f in fold) for fold in fold_list],
        "confusion": {"rows": conf["rows"], "columns": conf["columns"], "matrix": conf["matrix"]},
    }  # fmt: skip


def summarise(measured: dict, sims: list[dict], conf: dict, fold_list: list, label: dict) -> dict[str, Any]:
    """Pooled statistics per label, the per-placement diagnosis, and per (label, tracer class,
    path kind) the placements' misfit (measured mean − median simulated mean) [m] and PITs."""
    from ..channel.crossval import placement_diagnosis, pooled_statistics

    links = {k["file_id"]: k for k in conf["links"]}
    fold_of = {fid: k for k, f in enumerate(fold_list) for fid in f}
    labels, places, kinds = {}, {}, {}
    for name in LINK_CLASS_NAMES[:3]:
        keys = sorted(fid for fid in measured if label[fid] == name)
        labels[name] = pooled_statistics(measured, sims, keys)
        for fid, d in placement_diagnosis(measured, sims, keys).items():
            lk = links[fid]
            places[str(fid)] = {"label": name, "fold": fold_of[fid], "tracer": lk["tracer"],
                                "path_kind": lk["path_kind"], "distance_m": lk["distance_m"],
                                "path_m": lk["path_m"], "loss_db": lk["loss_db"], **d}  # fmt: skip
    for p in places.values():
        if "pit" not in p:
            continue
        k = kinds.setdefault(f"{p['label']}/{p['tracer']}/{p['path_kind']}", {"_m": [], "pit": []})
        k["_m"].append(p["measured_mean"] - p["simulated_mean"]["median"])
        k["pit"].append(p["pit"])
    for k in kinds.values():
        m = np.array(k.pop("_m"))
        k |= {"placements": len(m), "misfit_mean_m": float(m.mean()),
              "misfit_rms_m": float(np.sqrt(np.mean(m**2)))}  # fmt: skip
    return {"labels": labels, "placements": places, "path_kinds": kinds}


def cv_to_dir(data: Sequence[str | Path], cfg, out: Path, **kw) -> dict[str, Any]:
    """:func:`cross_validate`, written to ``out/cv.json`` (fold profiles in ``out/folds/``)."""
    summary = cross_validate(data, cfg, out=out, **kw)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "cv.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary


def cv_lines(s: dict[str, Any]) -> list[str]:
    """Per label the pooled out-of-fold KS / W₁ with their noise floor, then the NLOS-hard
    placements (fold, path kind, measured mean, simulated mean band, PIT)."""
    lines = [f"{s['folds']}-fold CV over placements (fold seed {s['seed']}), tracer {s['tracer']}, "
             f"realisations {s['seeds'][0]}..{s['seeds'][1] - 1}: out-of-fold range error r − d, "
             "median [5 %, 95 %]"]  # fmt: skip
    for name, v in s["labels"].items():
        if v is None:
            lines.append(f"  {name:<9} no simulated out-of-fold ranges")
            continue
        k, f, pf = v["ks"], v["ks_noise_floor"], v["ks_predictive_noise_floor"]
        lines.append(
            f"  {name:<9} {v['placements']} placements, n={v['n_measured']}: KS {k['median']:.3f} "
            f"[{k['p05']:.3f}, {k['p95']:.3f}] (≤ {v['target']:.2f} in {v['ks_at_most_target']:.0%}); "
            f"model vs itself {f['median']:.3f} [{f['p05']:.3f}, {f['p95']:.3f}]; predictive "
            f"{v['ks_predictive']:.3f} (floor {pf['median']:.3f} [{pf['p05']:.3f}, {pf['p95']:.3f}], "
            f"p = {v['ks_predictive_p_value']:.3f}); W1 {v['wasserstein_m']['median']:.3f} m "
            f"(floor {v['wasserstein_noise_floor_m']['median']:.3f})"
        )
    lines.append("  nlos_hard placements: file fold tracer/kind  measured mean  simulated mean [5 %, 95 %]"
                 "  PIT")  # fmt: skip
    for fid, p in s["placements"].items():
        if p["label"] != "nlos_hard":
            continue
        sim = p.get("simulated_mean")
        band = "-" if sim is None else f"{sim['median']:+.2f} [{sim['p05']:+.2f}, {sim['p95']:+.2f}]"
        pit = "-" if "pit" not in p else f"{p['pit']:.2f}"
        lines.append(f"    {fid:>4} {p['fold']:>4} {p['tracer']}/{p['path_kind']:<18} "
                     f"{p['measured_mean']:+.2f}  {band}  {pit}")  # fmt: skip
    return lines
