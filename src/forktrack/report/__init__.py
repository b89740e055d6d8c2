"""Figures of simulations and campaigns (matplotlib, PNG + SVG, deterministic bytes).

Plain numpy data in, files out: the building (:class:`FloorPlan`), the anchor link states along a
route (paper Fig. 1), trajectories (Figs. 9, 12), MAE bars with 95 % CI (Figs. 10, 13) and the
ECDF of the position error (Figs. 11, 14). No pyplot: figures are ``matplotlib.figure.Figure``
objects rendered by the Agg / SVG backends, and no global rcParams are changed.
"""

from forktrack.report.figures import (
    config_colours,
    link_class_fractions,
    make_ecdf_figure,
    make_mae_bars_figure,
    make_scene_figure,
    make_trajectories_figure,
    plot_ecdf,
    plot_mae_bars,
    plot_scene,
    plot_trajectories,
    save_figure,
)
from forktrack.report.floorplan import FloorPlan, box_polygon, draw_floorplan, wall_polygon

__all__ = [
    "FloorPlan",
    "box_polygon",
    "config_colours",
    "draw_floorplan",
    "link_class_fractions",
    "make_ecdf_figure",
    "make_mae_bars_figure",
    "make_scene_figure",
    "make_trajectories_figure",
    "plot_ecdf",
    "plot_mae_bars",
    "plot_scene",
    "plot_trajectories",
    "save_figure",
    "wall_polygon",
]
