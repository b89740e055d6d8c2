"""Scene geometry (walls, box obstacles) and the UWB link tracer (paper §3).

Frames and units: world x, y on the floor, z up, metres (docs/conventions.md). See
:mod:`forktrack.scene.building` for the prism geometry and :mod:`forktrack.scene.tracer` for the
link classification rules and equations, :mod:`forktrack.scene.paths` for the paths beyond one
bounce (second-order reflections, edge diffraction) and their losses, and
:mod:`forktrack.scene.grid_tracer` for the same rules at warehouse scale (``trace_links(...,
tracer="auto" | "brute_force" | "grid")``, docs/tracer-grid.md).
"""

from forktrack.scene.building import BOX, FACE_COLUMNS, PRISM_COLUMNS, WALL, Scene, build_scene
from forktrack.scene.clip import EPS_BOUNCE_M, EPS_CROSS_M
from forktrack.scene.tracer import LinkTrace, PathKind, TraceOptions, trace_links

__all__ = [
    "BOX",
    "EPS_BOUNCE_M",
    "EPS_CROSS_M",
    "FACE_COLUMNS",
    "PRISM_COLUMNS",
    "WALL",
    "LinkTrace",
    "PathKind",
    "Scene",
    "TraceOptions",
    "build_scene",
    "trace_links",
]
