"""``forktrack plan``: accuracy maps of a scenario's anchor layout over its floor (docs/planning.md).

Writes into ``out``: ``plan.json`` (inputs, per-map summary statistics, the route comparison),
``maps.npz`` (every map as a (ny, nx) float array plus the cell centres ``x_m`` / ``y_m``),
one PNG + SVG per map under ``maps/`` and ``route_bound.png/.svg``. Every input is checked
before anything is written; files are written atomically.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np

from ..errors import ForktrackError
from ..io.atomic import atomic_write_bytes, atomic_write_text
from ..planning.figures import MAP_SCALES, make_route_figure, plot_maps, scale_text
from ..planning.grid import check_cell
from ..planning.route import route_comparison
from ..planning.site import MAP_FIELDS, LayoutMaps, Site, evaluate_layout, site_of, summarize_maps
from ..report.figures import save_figure
from ..report.floorplan import floorplan_of
from ..scenario import load_scenario
from ..simulation import anchors_of


def maps_npz_bytes(lm: LayoutMaps) -> bytes:
    """The maps as an uncompressed ``.npz`` (deterministic bytes for the same maps)."""
    arrays = {name: lm.map(name) for name in MAP_FIELDS}
    arrays |= {"x_m": lm.grid.x_m, "y_m": lm.grid.y_m, "free": lm.grid.free, "anchors_xyz": lm.anchors_xyz}
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def map_descriptions(kth: int) -> dict:
    return {
        name: {"unit": unit, "what": desc.replace("k-th", f"{kth}-th"), "colour_scale": scale_text(name)}
        for name, (_f, unit, desc) in MAP_FIELDS.items()
        if name in MAP_SCALES
    }


def plan_to_dir(
    scenario: str,
    out: Path,
    *,
    cell_m: float = 0.25,
    z_m: float | None = None,
    route_runs: int = 10,
    seed: int | None = None,
    figures: bool = True,
) -> dict:
    """Compute the maps and (with ``route_runs`` > 0) the route comparison; write them; return plan.json."""
    cell_m = check_cell(cell_m)
    if route_runs < 0:
        raise ForktrackError(f"must be >= 0, got {route_runs}", field="--runs")
    loaded = load_scenario(scenario, check_route=route_runs > 0)
    scn = loaded.scenario
    site = site_of(scn, z_m)
    t0 = time.perf_counter()
    lm = evaluate_layout(site, anchors_of(scn).positions(), cell_m)
    map_s = time.perf_counter() - t0
    doc: dict = {
        "scenario": scn.name,
        "profile": site.profile.name,
        "tag_z_m": site.tag_z_m,
        "max_range_m": site.profile.max_range_m,
        "summary": summarize_maps(site, lm),
        "maps": map_descriptions(4),
        "map_seconds": round(map_s, 3),
    }
    if route_runs > 0:
        seed = scn.campaign.seed if seed is None else seed
        route_site = Site(
            site.scenario, site.scene, site.profile, site.soft_max_thickness_m, scn.vehicle.tag_height_m
        )
        cmp = route_comparison(loaded, route_site, runs=route_runs, seed=seed)
        doc["route"] = {"config": "uwb", "seed": seed, **cmp.summary()}
    out = Path(out)
    atomic_write_bytes(out / "maps.npz", maps_npz_bytes(lm))
    if figures:
        floor = floorplan_of(scn)
        plot_maps(lm, floor, out / "maps")
        if route_runs > 0:
            t, err, crlb, tot = cmp.per_cycle()
            title = f"{scn.name}: bound vs filter ({route_runs} runs)"
            save_figure(make_route_figure(t, crlb, tot, err, title), out / "route_bound")
    atomic_write_text(out / "plan.json", json.dumps(doc, indent=2) + "\n")
    return doc
