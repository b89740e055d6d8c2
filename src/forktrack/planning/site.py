"""A planning site: a scenario's building, channel profile and tag height, and a layout's maps.

:func:`site_of` reads what the planner needs from a scenario (the same scene, effective profile
and NLOS-soft threshold the simulator uses); :func:`evaluate_layout` traces every floor cell to
every anchor and returns the maps of :mod:`.bound` on the grid, with the summary statistics
:func:`summarize_maps` writes into ``plan.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ForktrackError
from ..scenario import Scenario
from ..scene import Scene
from ..simulation import effective_profile, scene_of
from .bound import CellMaps, cell_maps
from .grid import FloorGrid, floor_grid
from .links import trace_in_range

#: maps written by ``forktrack plan``: name → (CellMaps field, unit, description)
MAP_FIELDS: dict[str, tuple[str, str, str]] = {
    "anchors_los": ("n_los", "count", "anchors in LOS"),
    "anchors_nlos_soft": ("n_soft", "count", "anchors in NLOS-soft"),
    "anchors_nlos_hard": ("n_hard", "count", "anchors in NLOS-hard (one bounce)"),
    "anchors_usable": ("n_counted", "count", "anchors heard (any class, detection probability >= 0.5)"),
    "kth_best_rss": ("kth_best_rss_dbm", "dBm", "mean RSS of the k-th strongest anchor"),
    "hdop": ("hdop", "1", "horizontal dilution of precision (geometry only)"),
    "crlb": ("crlb_m", "m", "CRLB sqrt(tr J^-1) of one UWB cycle"),
    "bias": ("bias_m", "m", "position bias of the range residuals (all classes) through the LS gain"),
    "nlos_hard_bias": ("hard_bias_m", "m", "position bias of the NLOS-hard bounce excess alone"),
    "total_error": ("total_m", "m", "sqrt(CRLB^2 + bias^2)"),
}


@dataclass(frozen=True)
class Site:
    scenario: Scenario
    scene: Scene
    profile: object
    soft_max_thickness_m: float
    tag_z_m: float

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.scenario.building.bounds

    @property
    def floor_area_m2(self) -> float:
        xmin, ymin, xmax, ymax = self.bounds
        return (xmax - xmin) * (ymax - ymin)


def site_of(scn: Scenario, tag_z_m: float | None = None) -> Site:
    z = scn.vehicle.tag_height_m if tag_z_m is None else tag_z_m
    if not (isinstance(z, int | float) and math.isfinite(z) and z >= 0):
        raise ForktrackError(f"tag height must be a finite number >= 0 m, got {z!r}", field="--z")
    return Site(
        scn, scene_of(scn), effective_profile(scn), scn.sensors.uwb.nlos_soft_max_thickness_m, float(z)
    )


def tags_at(site: Site, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.full(xy.shape[0], site.tag_z_m)])


def maps_at(site: Site, xy: np.ndarray, anchors_xyz: np.ndarray, *, kth: int = 4) -> CellMaps:
    """The per-point maps of a layout at the 2-D points ``xy`` (N, 2) [m]."""
    links = trace_in_range(
        site.scene,
        tags_at(site, xy),
        anchors_xyz,
        soft_max_thickness_m=site.soft_max_thickness_m,
        max_range_m=site.profile.max_range_m,
    )
    return cell_maps(links, site.profile, kth=kth)


@dataclass(frozen=True)
class LayoutMaps:
    grid: FloorGrid
    cells: CellMaps
    anchors_xyz: np.ndarray

    def map(self, name: str) -> np.ndarray:
        """(ny, nx) float map ``name`` (a key of :data:`MAP_FIELDS`), NaN off the free cells."""
        return self.grid.to_map(np.asarray(getattr(self.cells, MAP_FIELDS[name][0]), dtype=float))


def evaluate_layout(site: Site, anchors_xyz: np.ndarray, cell_m: float, *, kth: int = 4) -> LayoutMaps:
    grid = floor_grid(site.scene, site.bounds, cell_m)
    return LayoutMaps(
        grid, maps_at(site, grid.free_xy(), anchors_xyz, kth=kth), np.asarray(anchors_xyz, float)
    )


def percentile(v: np.ndarray, q: float) -> float:
    """The q-th percentile as an order statistic (inverted CDF: no interpolation, so ±inf values
    stay exact)."""
    return float(np.percentile(v, q, method="inverted_cdf"))


def _stats(v: np.ndarray) -> dict:
    """p50 / p95 / mean over all free cells (+inf where uncovered: a percentile that falls on an
    uncovered cell is reported as null) and the same over the covered cells only."""

    def num(x: float) -> float | None:
        return round(float(x), 6) if math.isfinite(x) else None

    fin = v[np.isfinite(v)]
    out = {"p50": num(percentile(v, 50)), "p95": num(percentile(v, 95))} if v.size else {}
    if fin.size:
        out |= {
            "covered_p50": num(percentile(fin, 50)),
            "covered_p95": num(percentile(fin, 95)),
            "covered_mean": num(fin.mean()),
            "covered_max": num(fin.max()),
        }
    return out


def summarize_maps(site: Site, lm: LayoutMaps) -> dict:
    """``plan.json``'s summary of a layout (keys documented in docs/planning.md)."""
    c = lm.cells
    n = max(c.n_los.shape[0], 1)
    out = {
        "cells": int(c.n_los.shape[0]),
        "cell_m": lm.grid.cell_m,
        "free_area_m2": round(lm.grid.free_area_m2, 3),
        "anchors": int(lm.anchors_xyz.shape[0]),
        "anchors_per_1000_m2": round(1000.0 * lm.anchors_xyz.shape[0] / site.floor_area_m2, 4),
        "fraction_covered": round(float(np.count_nonzero(c.covered)) / n, 6),
        "fraction_los_ge_3": round(float(np.count_nonzero(c.n_los >= 3)) / n, 6),
        "fraction_los_ge_4": round(float(np.count_nonzero(c.n_los >= 4)) / n, 6),
        "maps": {},
    }
    for name, (fld, unit, _desc) in MAP_FIELDS.items():
        v = np.asarray(getattr(c, fld), dtype=float)
        if fld == "kth_best_rss_dbm":
            v = np.where(np.isnan(v), -np.inf, v)
        out["maps"][name] = {"unit": unit, **_stats(v)}
    return out
