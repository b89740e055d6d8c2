"""`forktrack channel fit` and `forktrack channel validate` (docs/channel-learning.md)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, ProfileError
from ..io.atomic import atomic_write_text


def _atomic_json(doc: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def fit_to_file(data: Sequence[str | Path], out: Path, cfg, *, name: str | None = None,
                range_column: str = "dist_m", progress=None) -> dict[str, Any]:  # fmt: skip
    """Read the data sets, hold out groups, fit (:func:`forktrack.channel.fit.fit_profile`), write
    the profile YAML to ``out``; return a short report (rows, CV scores per class)."""
    from .. import channel
    from ..channel import fit as fitmod

    profile, table, held = fit_held_out(data, cfg, name=name or out.stem, range_column=range_column,
                                        progress=progress)  # fmt: skip
    out.parent.mkdir(parents=True, exist_ok=True)
    channel.save_profile(profile, out)
    report = {"profile": str(out), "rows": len(table), "held_out_rows": int(held.sum()), "classes": {}}
    for key, cls in profile.extras["classes"].items():
        if "range" not in cls:
            report["classes"][key] = {"from_base": cls["from_base"]}
            continue
        report["classes"][key] = {
            "rows": cls["rows"], "groups": cls["groups"],
            **{f"{q}_{s}": cls[q][s] for q in fitmod.QUANTITIES
               for s in ("cv_nll", "baseline_cv_nll", "holdout_nll")},
        }  # fmt: skip
    return report


def fit_held_out(data: Sequence[str | Path], cfg, *, name: str, range_column: str = "dist_m",
                 progress=None, held_groups: list[str] | None = None, table=None):  # fmt: skip
    """Fit a profile on the data sets' rows outside the held-out groups: ``held_groups`` when given
    (cross-validation folds), else the seeded ``cfg.holdout`` split. ``table``: the data, when
    already read. Everything learned (curves, power floor, the NLOS-hard geometry summary and loss
    slope) comes from the training rows only. Returns (profile, table, held-out row mask)."""
    try:
        from ..channel import fit as fitmod
        from ..channel.datasets import read_all
    except ImportError as e:  # pragma: no cover - only without the `fit` extra
        raise DataError(f"`channel fit` needs the fit extra (pip install 'forktrack[fit]'): {e}") from None
    for mod in ("sklearn", "optuna"):
        try:
            __import__(mod)
        except ImportError:
            raise DataError(f"`channel fit` needs {mod}: pip install 'forktrack[fit]'") from None
    table = table if table is not None else read_all(data, range_column=range_column)
    if held_groups is None:
        held_groups = fitmod.holdout_groups(table, cfg.holdout, cfg.seed)
    held = np.isin(table.group, held_groups)
    geometry, floor = None, None
    if cfg.nlos_hard_offset == "path":
        counts = np.bincount(table.link_class[~held], minlength=3)[:3]
        fitted = ~held & np.isin(table.link_class, np.flatnonzero(counts >= fitmod.MIN_CLASS_ROWS))
        floor = fitmod.power_floor(table.select(fitted), cfg)  # of the measured RSS, before any loss term
        table, geometry = _traced_nlos_hard(table, data, held, cfg.path_rule, cfg.link_offsets,
                                            cfg.through_wall)  # fmt: skip
    profile = fitmod.fit_profile(
        table.select(~held), cfg, name=name, held=table.select(held), held_groups=list(held_groups),
        progress=progress, nlos_hard_geometry=geometry, rss_floor_dbm=floor,
    )  # fmt: skip
    return profile, table, held


def _traced_nlos_hard(table, data, held: np.ndarray, path_rule: str, with_loss: bool = False,
                      with_through_wall: bool = False):  # fmt: skip
    """NLOS-hard distances → traced path lengths of the Kolakowski replica (order 2 + diffraction),
    and the geometry summary (per path kind, on the training rows) stored in the profile. With
    ``with_loss`` (the two-level model) the NLOS-hard RSS is fitted net of s·ℓ, s the training
    placements' RSS slope over the interaction loss ℓ (the sensor adds s·ℓ back). With
    ``with_through_wall`` the links losing more than a threshold learned from the training
    placements (:func:`~forktrack.channel.replica_paths.choose_through_wall`) are timed through
    the walls (L = d)."""
    from ..channel.replica_paths import (
        EXTENDED,
        choose_through_wall,
        kolakowski_root,
        net_of_loss,
        over_paths,
        path_kind_summary,
        through_wall,
        with_traced_paths,
    )
    from ..scene.tracer import PATH_RULES

    if path_rule not in PATH_RULES:
        raise DataError(f"must be one of {', '.join(PATH_RULES)}, got {path_rule!r}", field="--path-rule")
    trace = {**EXTENDED, "path_rule": path_rule}
    traced, links = with_traced_paths(table, kolakowski_root(list(data)), trace)
    choice = None
    if with_through_wall:
        choice = choose_through_wall(table.select(~held), links)
        links = dict(zip(links, through_wall(list(links.values()), choice["threshold_db"]), strict=True))
        traced = over_paths(table, links)
    summary = path_kind_summary(traced.select(~held), links)
    geometry = {"scene": "kolakowski-2018-apartment replica", "tracer": trace, **summary}
    if choice is not None:
        geometry["through_wall"] = choice
    if with_loss and summary["rss_model"] is not None:
        slope = summary["rss_model"]["c_per_db_of_interaction"]
        traced = net_of_loss(traced, links, slope)
        geometry["rss_loss_slope_db_per_db"] = slope
    return traced, geometry


def fit_with_progress(data, out: Path, cfg, **kw) -> dict[str, Any]:
    """:func:`fit_to_file` with a rich progress bar (trials done / all trials) on stderr."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    cols = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*cols, console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("channel fit", total=None)

        def progress(desc: str, done: int, total: int) -> None:
            bar.update(task, description=desc, completed=done, total=total)

        return fit_to_file(data, out, cfg, progress=progress, **kw)


def fit_report_lines(report: dict[str, Any]) -> list[str]:
    """Summary lines of a fit: per class rows, set-ups and the CV / held-out NLL [nats/sample]."""

    def f(v) -> str:
        return "-" if v is None else f"{v:.3f}"

    lines = [f"wrote {report['profile']}: {report['rows']} rows, {report['held_out_rows']} held out"]
    for key, c in report["classes"].items():
        if "from_base" in c:
            lines.append(f"  {key:<9} no data: curves of {c['from_base']}")
            continue
        lines.append(
            f"  {key:<9} {c['rows']} rows/{c['groups']} set-ups  NLL range CV {f(c['range_cv_nll'])} "
            f"(const {f(c['range_baseline_cv_nll'])}) held-out {f(c['range_holdout_nll'])} | "
            f"rss CV {f(c['rss_cv_nll'])} (const {f(c['rss_baseline_cv_nll'])}) "
            f"held-out {f(c['rss_holdout_nll'])}"
        )
    return lines


def _holdout_rows(table, profile) -> np.ndarray | None:
    extras = profile.extras
    groups = list(extras["fit"]["holdout_groups"]) if "fit" in extras else []
    return np.isin(table.group, groups) if groups else None


def validate_to_dir(profile_name: str, data: Sequence[str | Path], out: Path, *, seed: int = 0,
                    bin_m: float = 1.0, split: str = "auto", holdout_of: str | None = None,
                    range_column: str = "dist_m") -> dict[str, Any]:  # fmt: skip
    """Compare ``profile_name`` with the measurements; write summary.json and figures to ``out``.

    ``split``: ``holdout`` (only the groups the fitted profile — or ``holdout_of`` — held out),
    ``all`` (every row), ``auto`` (holdout when the profile lists held-out groups, else all)."""
    from ..channel import get_profile
    from ..channel.datasets import read_all
    from ..channel.validate import validate_profile, write_figures

    if split not in ("auto", "holdout", "all"):
        raise DataError(f"must be auto, holdout or all, got {split!r}", field="--split")
    if bin_m <= 0:
        raise DataError(f"must be > 0, got {bin_m}", field="--bin")
    profile = get_profile(profile_name)
    table = read_all(data, range_column=range_column)
    used = "all"
    if split != "all":
        ref = get_profile(holdout_of) if holdout_of else profile
        mask = _holdout_rows(table, ref)
        if mask is None and (split == "holdout" or holdout_of):
            raise ProfileError(
                "lists no held-out groups (fit with --holdout > 0)", file=holdout_of or profile_name
            )
        if mask is not None:
            if not mask.any():
                raise DataError("none of the profile's held-out groups is in the data given", field="--split")
            table, used = table.select(mask), "holdout"
    summary = validate_profile(profile, table, seed=seed, bin_m=bin_m)
    out.mkdir(parents=True, exist_ok=True)
    figures = write_figures(summary, table, out)
    summary.pop("_sim")
    summary |= {
        "split": used,
        "data": [dict(p) for p in table.provenance],
        "figures": [p.name for p in figures],
    }
    _atomic_json(summary, out / "summary.json")
    return summary


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """One line per class: KS and W₁ of the range error and of the RSS."""
    lines = [f"{summary['profile']} vs {summary['rows']} measured rows ({summary['split']}):"]
    for name, c in summary["classes"].items():
        r, p = c["range_error_m"], c["rss_dbm"]

        def f(v, fmt):
            return "-" if v is None else format(v, fmt)

        lines.append(
            f"  {name:<9} range error KS {f(r['ks'], '.3f')} W1 {f(r['wasserstein'], '.3f')} m | "
            f"RSS KS {f(p['ks'], '.3f')} W1 {f(p['wasserstein'], '.2f')} dB | "
            f"dropped {c['dropped_fraction']:.1%}"
        )
    return lines


def replica_to_dir(data: str | Path, profile_name: str, out: Path, *, seed: int = 0,
                   extended_profile: str | None = None, split: str = "auto",
                   realisations: int = 0) -> dict[str, Any]:  # fmt: skip
    """Kolakowski apartment replica, order 1 (``profile_name``) and order 2 + diffraction
    (``extended_profile``, default the same): confusion of tracer class vs label, range errors on
    the placements the extended profile held out; writes replica.json (order 1 at the top level
    as before, both under ``orders``) and replica_range_error.png to ``out``."""
    from ..channel import get_profile
    from ..channel.replica import write_replica_figure
    from ..channel.replica_paths import side_by_side

    profile = get_profile(profile_name)
    ext = get_profile(extended_profile) if extended_profile else profile
    both = side_by_side(data, profile, ext, seed=seed, split=split, realisations=realisations)
    out.mkdir(parents=True, exist_ok=True)
    runs = {"order 1": both["order1"], "order 2 + diffraction": both["order2_diffraction"]}
    fig = write_replica_figure(runs, out)
    orders = {}
    for key in ("order1", "order2_diffraction"):
        both[key].pop("_samples")
        both[key].pop("_by_link")
        orders[key] = both[key]
    summary = dict(orders["order1"]) | {"orders": orders, "split": both["split"], "figures": [fig.name]}
    _atomic_json(summary, out / "replica.json")
    return summary


def realisation_lines(order: dict[str, Any]) -> list[str]:
    """Lines of the KS / W₁ spread over realisations of one order of the replica (none if not run)."""
    r = order.get("realisations")
    if not r:
        return []
    lines = [f"  over {r['count']} seeds ({r['seeds'][0]}..{r['seeds'][1]}): KS median [5 %, 95 %], "
             "model vs model, predictive; W1 median [m]"]  # fmt: skip
    for name, v in r["labels"].items():
        k, n = v["ks"], v["ks_model_vs_model"]
        lines.append(
            f"  {name:<9} KS {k['median']:.3f} [{k['p05']:.3f}, {k['p95']:.3f}] (≤ 0.30 in "
            f"{v['ks_at_most_0_30']:.0%}), model vs model {n['median']:.3f} "
            f"[{n['p05']:.3f}, {n['p95']:.3f}], "
            f"predictive {v['ks_predictive']:.3f}; W1 {v['wasserstein_m']['median']:.3f}"
        )
    return lines
