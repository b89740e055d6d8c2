"""Pictures of the planner: one map per figure over the floor plan, and the route comparison.

Every map is drawn with a *fixed*, stated colour scale (:data:`MAP_SCALES`: limits, unit,
colormap), so the figures of two layouts compare by eye; values beyond the scale take the end
colour (the colour bar shows an arrow), cells that are not covered (fewer than 3 anchors heard)
are drawn grey, cells inside walls and racks are blank. Figures are built on
:class:`matplotlib.figure.Figure` and saved with :func:`forktrack.report.figures.save_figure`
(PNG + SVG, deterministic bytes).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.colors import BoundaryNorm, Normalize
from matplotlib.figure import Figure

from ..report.figures import DPI, STYLE, save_figure
from ..report.floorplan import FloorPlan, draw_floorplan, extent
from .site import MAP_FIELDS, LayoutMaps

#: name → (vmin, vmax, colormap, discrete?) — the colour scale of each map
MAP_SCALES: dict[str, tuple[float, float, str, bool]] = {
    "anchors_los": (0, 8, "viridis", True),
    "anchors_nlos_soft": (0, 8, "viridis", True),
    "anchors_nlos_hard": (0, 8, "viridis", True),
    "anchors_usable": (0, 8, "viridis", True),
    "kth_best_rss": (-95.0, -75.0, "viridis", False),
    "hdop": (1.0, 3.0, "magma_r", False),
    "crlb": (0.0, 0.1, "magma_r", False),
    "bias": (0.0, 0.5, "magma_r", False),
    "nlos_hard_bias": (0.0, 0.5, "magma_r", False),
    "total_error": (0.0, 0.5, "magma_r", False),
}
UNCOVERED_COLOUR = "#d9d9d9"


def scale_text(name: str) -> str:
    lo, hi, cmap, discrete = MAP_SCALES[name]
    unit = MAP_FIELDS[name][1]
    kind = "integer steps" if discrete else "linear"
    return f"{lo:g} to {hi:g} {unit if unit != '1' else ''}".strip() + f", {kind}, {cmap}"


def make_map_figure(lm: LayoutMaps, name: str, floor: FloorPlan, title: str = "", kth: int = 4) -> Figure:
    """The map ``name`` of a layout over the floor plan, with its colour bar."""
    lo, hi, cmap_name, discrete = MAP_SCALES[name]
    values = lm.map(name)
    covered = lm.grid.to_map(lm.cells.covered.astype(float))
    with matplotlib.rc_context(STYLE):
        xmin, xmax, ymin, ymax = extent(floor)
        w = 7.0
        h = min(max(w * (ymax - ymin) / (xmax - xmin), 3.0), 9.0) + 0.6
        fig = Figure(figsize=(w + 1.3, h), dpi=DPI, layout="constrained")
        ax = fig.subplots()
        cmap = matplotlib.colormaps[cmap_name].with_extremes(bad=(1, 1, 1, 0))
        if discrete:
            norm = BoundaryNorm(np.arange(lo - 0.5, hi + 1.5), cmap.N, extend="max")
        else:
            norm = Normalize(lo, hi)
        shown = np.where(np.isfinite(values), values, np.nan)
        img = ax.imshow(
            shown,
            origin="lower",
            extent=lm.grid.extent,
            cmap=cmap,
            norm=norm,
            interpolation="nearest",
            zorder=0,
        )
        unc = np.where(covered == 0.0, 1.0, np.nan)
        if name not in ("anchors_los", "anchors_nlos_soft", "anchors_nlos_hard", "anchors_usable"):
            ax.imshow(
                unc,
                origin="lower",
                extent=lm.grid.extent,
                cmap=matplotlib.colors.ListedColormap([UNCOVERED_COLOUR]),
                interpolation="nearest",
                zorder=0.5,
            )
        draw_floorplan(ax, floor)
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        unit = MAP_FIELDS[name][1]
        label = MAP_FIELDS[name][2].replace("k-th", f"{kth}-th") + (
            "" if unit in ("1", "count") else f" [{unit}]"
        )
        fig.colorbar(img, ax=ax, label=label, extend="neither" if discrete else "max", shrink=0.85)
        ax.set_title(title or name.replace("_", " "))
        if name not in ("anchors_los", "anchors_nlos_soft", "anchors_nlos_hard", "anchors_usable"):
            ax.text(
                0.0,
                -0.12,
                "grey: fewer than 3 anchors heard (not covered)",
                transform=ax.transAxes,
                fontsize=8,
                color="#555555",
            )
    return fig


def plot_maps(lm: LayoutMaps, floor: FloorPlan, out_dir: Path, prefix: str = "", kth: int = 4) -> list[Path]:
    """Every map of :data:`MAP_SCALES` as ``<out_dir>/<prefix><name>.png/.svg``."""
    written: list[Path] = []
    for name in MAP_SCALES:
        fig = make_map_figure(lm, name, floor, kth=kth)
        written += save_figure(fig, Path(out_dir) / f"{prefix}{name}")
    return written


def make_route_figure(
    t_s: np.ndarray, bound_m: np.ndarray, total_m: np.ndarray, measured_m: np.ndarray, title: str = ""
) -> Figure:
    """Along the route: CRLB, √(CRLB² + bias²) and the campaign's mean error per UWB cycle [m]
    (log scale; gaps where the bound is infinite)."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(8.0, 3.6), dpi=DPI, layout="constrained")
        ax = fig.subplots()
        ax.plot(t_s, measured_m, color="#8b0000", lw=1.2, label="campaign mean error (uwb)")
        ax.plot(
            t_s,
            np.where(np.isfinite(total_m), total_m, np.nan),
            color="#1f77b4",
            lw=1.2,
            label="bound with range bias",
        )
        ax.plot(
            t_s,
            np.where(np.isfinite(bound_m), bound_m, np.nan),
            color="#555555",
            lw=1.0,
            ls="--",
            label="CRLB (one cycle)",
        )
        ax.set_yscale("log")
        ax.set_xlabel("route time [s]")
        ax.set_ylabel("position error [m]")
        ax.legend(loc="upper left", ncols=3, frameon=False, fontsize=9)
        ax.set_title(title or "bound vs filter along the route")
    return fig
