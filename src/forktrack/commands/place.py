"""``forktrack place``: propose an anchor layout, write it as a scenario, and let a campaign judge it.

Outputs next to ``out`` (a ``.yaml`` path): the scenario ``out`` with the proposed anchors,
``<stem>.report.json`` and ``<stem>.report.md`` (before/after objective, maps summary and the
validation campaign), and the pictures under ``<stem>-figures/``. Every option and input is checked
before anything is written.

Selection (:mod:`.place_select`): with ``select_runs`` > 0 the optimiser's best layout and up
to ``select_top − 1`` distinct runners-up are replayed ``select_runs`` times (seed
``select_seed``, by default the campaign seed + 2) and the lowest MAE is proposed.

Validation (issue 12, step 3): the scenario's route is replayed ``validate_runs`` times on the
original and on the proposed layout (configuration ``uwb``, the same seed tree and scenario name,
so replay r of both layouts shares its actuation noise), with ``validate_seed`` — by default the
scenario's campaign seed + 1, never the seed a reported campaign figure uses. The proposal is
called *better* only when the paired per-run MAE difference has a 95 % Student-t interval below
zero, *worse* when above, otherwise *not distinguishable*.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import yaml
from scipy import stats

from ..errors import ForktrackError
from ..io.atomic import atomic_write_text
from ..planning.figures import make_map_figure
from ..planning.layout_figure import make_layout_figure
from ..planning.placement import Placement, PlacementRequest, place
from ..planning.site import evaluate_layout, site_of, summarize_maps
from ..report.figures import save_figure
from ..report.floorplan import floorplan_of
from ..scenario import load_scenario, parse_scenario, read_yaml
from .place_report import report_markdown
from .place_select import campaign_maes, select_layout

PLAN_CELL_M = 0.25  #: cell of the before/after maps in the report [m]


def _new_anchor_rows(scn, pl: Placement) -> list[dict]:
    """Kept anchors (with ``--add``) plus the new ones. Anchor ids are strings: new anchors continue
    the numbering when every kept id is an integer, and are named ``P1``, ``P2``, … otherwise."""
    rows = [a.model_dump() for a in scn.anchors] if pl.fixed_xyz.shape[0] else []
    kept = [str(r["id"]) for r in rows]
    numeric = all(k.lstrip("-").isdigit() for k in kept)
    next_id = max((int(k) for k in kept), default=0) + 1 if numeric else 1
    for i, (x, y, z) in enumerate(pl.new_xyz):
        new_id = str(next_id + i) if numeric else f"P{next_id + i}"
        while new_id in kept:  # a kept anchor already named P<k>
            next_id += 1
            new_id = f"P{next_id + i}"
        rows.append({"id": new_id, "x": round(float(x), 4), "y": round(float(y), 4), "z": round(float(z), 4)})
    return rows


def placed_scenario(loaded, pl: Placement, out: Path, name: str) -> dict:
    """The scenario's YAML data with the proposed anchors (route logs re-pointed from ``out``)."""
    data = read_yaml(loaded.path)
    data["anchors"] = _new_anchor_rows(loaded.scenario, pl)
    data["name"] = name
    data["description"] = f"{loaded.scenario.name} with anchors proposed by forktrack place"
    log = loaded.scenario.route.log
    if log is not None:
        target = loaded.resolve(log).resolve()
        data["route"]["log"] = os.path.relpath(target, out.parent.resolve())
    parse_scenario(data, out)  # must validate as a scenario
    return data


def _paired(orig: list[float], new: list[float]) -> dict:
    d = np.asarray(new) - np.asarray(orig)
    mean = float(d.mean())
    if d.shape[0] < 2 or float(d.std(ddof=1)) == 0.0:
        lo = hi = mean
    else:
        half = float(stats.t.ppf(0.975, d.shape[0] - 1) * d.std(ddof=1) / math.sqrt(d.shape[0]))
        lo, hi = mean - half, mean + half
    verdict = "better" if hi < 0 else "worse" if lo > 0 else "not distinguishable"
    return {
        "mae_difference_m": round(mean, 6),
        "difference_ci95_m": [round(lo, 6), round(hi, 6)],
        "verdict": verdict,
    }


def validate(loaded, data: dict, runs: int, seed: int) -> dict:
    """Paired ``uwb`` campaigns of the original and the proposed layout (module docstring)."""
    res = {
        "original": campaign_maes(loaded, None, runs, seed),
        "proposed": campaign_maes(loaded, data, runs, seed),
    }
    out = {"config": "uwb", "runs": runs, "seed": seed}
    for key, (summ, _) in res.items():
        out[key] = {
            "mae_m": round(summ["mae_m"], 6),
            "mae_ci95_m": [round(v, 6) for v in summ["mae_ci95_m"]],
            "p95_m": round(summ["p95_m"], 6),
        }
    out["mae_ratio"] = round(out["proposed"]["mae_m"] / out["original"]["mae_m"], 4)
    return out | _paired(res["original"][1], res["proposed"][1])


def _check_out(out: Path) -> Path:
    out = Path(out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise ForktrackError(f"the output must be a .yaml file, got {str(out)!r}", field="--out")
    if out.exists() and out.is_dir():
        raise ForktrackError("is a directory", file=out, field="--out")
    return out


def _report(scn, req: PlacementRequest, pl: Placement, data: dict, out: Path) -> dict:
    return {
        "scenario": scn.name,
        "output": out.name,
        "request": req.__dict__ | {"height_m": pl.height_m},
        "candidates": int(pl.candidates.shape[0]),
        "evaluations": pl.evaluations,
        "objective": {
            "name": req.objective,
            "area": req.area,
            "original": round(pl.original_score, 6),
            "greedy": round(pl.greedy_score, 6),
            "best": round(pl.best_score, 6),
            "proposed": round(pl.score, 6),
            "original_parts": pl.original,
            "proposed_parts": pl.after,
        },
        "anchors": data["anchors"],
    }


def _write_figures(scn, pl: Placement, data: dict, out: Path, before, after, fig_dir: Path) -> None:
    """layout.png/svg and the original / proposed total-error and LOS-count maps."""
    floor = floorplan_of(scn)
    new_floor = floorplan_of(parse_scenario(data, out))
    title = f"{scn.name}: proposed layout"
    fig = make_layout_figure(floor, pl.candidates, before.anchors_xyz, after.anchors_xyz, pl.route_xy, title)
    save_figure(fig, fig_dir / "layout")
    for name in ("total_error", "anchors_los"):
        label = name.replace("_", " ")
        save_figure(make_map_figure(before, name, floor, f"original: {label}"), fig_dir / f"original_{name}")
        save_figure(
            make_map_figure(after, name, new_floor, f"proposed: {label}"), fig_dir / f"proposed_{name}"
        )


def place_to_file(
    scenario: str,
    out: Path,
    *,
    validate_runs: int = 20,
    validate_seed: int | None = None,
    select_top: int = 6,
    select_runs: int = 10,
    select_seed: int | None = None,
    figures: bool = True,
    **request,
) -> dict:
    """Run ``place`` (keywords of :class:`PlacementRequest`), select among the best layouts by a
    campaign, validate, write; return the report."""
    out = _check_out(out)
    PlacementRequest(**request, alternatives=select_top).check()
    req = PlacementRequest(**request, alternatives=select_top if select_runs > 0 else 1)
    for value, opt in ((validate_runs, "--validate-runs"), (select_runs, "--select-runs")):
        if value < 0:
            raise ForktrackError(f"must be >= 0, got {value}", field=opt)
    loaded = load_scenario(scenario)
    scn = loaded.scenario
    pl = place(loaded, req)
    name = f"{scn.name}-placed"
    selection = None
    if select_runs > 0 and len(pl.alternatives) > 1:
        seed = scn.campaign.seed + 2 if select_seed is None else select_seed
        layout_data = lambda p: placed_scenario(loaded, p, out, name)  # noqa: E731
        pl, selection = select_layout(loaded, pl, layout_data, select_runs, seed)
    data = placed_scenario(loaded, pl, out, name)
    report = _report(scn, req, pl, data, out)
    if selection is not None:
        report["selection"] = selection
    site = site_of(scn)
    before = evaluate_layout(site, np.array([[a.x, a.y, a.z] for a in scn.anchors]), PLAN_CELL_M)
    after = evaluate_layout(site, np.array([[a["x"], a["y"], a["z"]] for a in data["anchors"]]), PLAN_CELL_M)
    report["maps"] = {"original": summarize_maps(site, before), "proposed": summarize_maps(site, after)}
    if validate_runs > 0:
        seed = scn.campaign.seed + 1 if validate_seed is None else validate_seed
        report["validation"] = validate(loaded, data, validate_runs, seed)
    stem = out.with_suffix("")
    if figures:
        _write_figures(scn, pl, data, out, before, after, stem.parent / f"{stem.name}-figures")
    header = f"# {scn.name} with anchors proposed by `forktrack place` (report: {stem.name}.report.md)\n"
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True, default_flow_style=None, width=100)
    atomic_write_text(out, header + text)
    atomic_write_text(stem.parent / f"{stem.name}.report.json", json.dumps(report, indent=2) + "\n")
    atomic_write_text(stem.parent / f"{stem.name}.report.md", report_markdown(report, f"{stem.name}-figures"))
    return report
