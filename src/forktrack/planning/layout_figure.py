"""The before/after layout picture of ``forktrack place``: candidates, kept, removed and new anchors."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from ..report.figures import DPI, STYLE
from ..report.floorplan import FloorPlan, draw_floorplan, extent


def make_layout_figure(
    floor: FloorPlan,
    candidates: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    route_xy: np.ndarray | None,
    title: str,
) -> Figure:
    """Candidates (small grey dots), the original anchors (open triangles), the proposed ones
    (filled red triangles) and the route (thin line), over the floor plan."""
    with matplotlib.rc_context(STYLE):
        xmin, xmax, ymin, ymax = extent(floor, candidates[:, :2], after[:, :2])
        w = 7.0
        h = min(max(w * (ymax - ymin) / (xmax - xmin), 3.0), 9.0) + 0.8
        fig = Figure(figsize=(w, h), dpi=DPI, layout="constrained")
        ax = fig.subplots()
        draw_floorplan(ax, floor, anchors=False, muted=True)
        ax.scatter(candidates[:, 0], candidates[:, 1], s=3, c="#9e9e9e", zorder=3, label="candidate mounts")
        if route_xy is not None:
            ax.plot(route_xy[:, 0], route_xy[:, 1], color="#2ca02c", lw=0.9, zorder=4, label="route")
        ax.scatter(
            before[:, 0],
            before[:, 1],
            s=70,
            marker="^",
            facecolors="none",
            edgecolors="black",
            linewidths=1.2,
            zorder=5,
            label="original anchors",
        )
        ax.scatter(
            after[:, 0],
            after[:, 1],
            s=70,
            marker="^",
            c="#d62728",
            edgecolors="white",
            linewidths=0.8,
            zorder=6,
            label="proposed anchors",
        )
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        fig.legend(loc="outside lower center", ncols=2, frameon=False, fontsize=9)
        ax.set_title(title)
    return fig
