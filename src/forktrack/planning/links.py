"""Links from many tag positions to a few anchors, through the public link tracer.

:func:`trace_in_range` gives the same classes and path lengths as
:func:`forktrack.scene.trace_links` on the full (N, M) product, but traces only the pairs whose
direct 3-D distance is within the profile's maximum range: the tracer classes every longer link
OUT (a bounce path is never shorter than the direct one), so those pairs are filled in directly.
In a large hall most pairs are out of range, which makes a floor map several times faster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene import Scene, trace_links
from ..streams import LinkClass


@dataclass(frozen=True)
class FloorLinks:
    """(N, M) link class codes, direct 3-D distance d [m] and propagation path length L [m]
    (NaN for OUT), plus the 2-D range gradient ∂d/∂(x, y) = (p − a)_xy / d as ``ux``, ``uy``."""

    link_class: np.ndarray
    distance_m: np.ndarray
    path_m: np.ndarray
    ux: np.ndarray
    uy: np.ndarray

    def select(self, cols: np.ndarray) -> FloorLinks:
        """The links to the anchors ``cols`` only."""
        return FloorLinks(
            *(getattr(self, k)[:, cols] for k in ("link_class", "distance_m", "path_m", "ux", "uy"))
        )


def trace_in_range(
    scene: Scene,
    tag_xyz: np.ndarray,
    anchors_xyz: np.ndarray,
    *,
    soft_max_thickness_m: float,
    max_range_m: float,
) -> FloorLinks:
    """Classify every (tag, anchor) pair; pairs farther apart than ``max_range_m`` are OUT."""
    tags = np.asarray(tag_xyz, dtype=float).reshape(-1, 3)
    anchors = np.asarray(anchors_xyz, dtype=float).reshape(-1, 3)
    diff = tags[:, None, :] - anchors[None, :, :]
    dist = np.sqrt(np.einsum("nmk,nmk->nm", diff, diff))
    cls = np.full(dist.shape, np.int8(LinkClass.OUT), dtype=np.int8)
    path = np.full(dist.shape, np.nan)
    for j in range(anchors.shape[0]):
        rows = np.flatnonzero(dist[:, j] <= max_range_m)
        if rows.shape[0] == 0:
            continue
        tr = trace_links(
            scene,
            tags[rows],
            anchors[j : j + 1],
            soft_max_thickness_m=soft_max_thickness_m,
            max_range_m=max_range_m,
        )
        cls[rows, j] = tr.link_class[:, 0]
        path[rows, j] = tr.path_m[:, 0]
    safe = np.where(dist > 1e-9, dist, 1.0)
    return FloorLinks(cls, dist, path, diff[..., 0] / safe, diff[..., 1] / safe)
