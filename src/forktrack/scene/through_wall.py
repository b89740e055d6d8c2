"""Through-wall timing of NLOS-hard links: the direct segment through the obstacles, delayed by
their refraction.

A lossless dielectric slab of relative permittivity ε_r has group index n = √ε_r, so a pulse
crossing a total thickness w [m] of walls arrives as if it had travelled

    T = d + (√ε_r − 1)·w        [m]

(d the direct 3-D distance [m]; w the tracer's ``crossed_m``, the 3-D length of the direct
segment inside obstacles). When a detour round the walls is weak (its interaction loss above a
threshold ℓ* [dB]), the receiver's leading-edge detector times this penetrating path instead
(the Kolakowski apartment's no-direct-path placements, docs/channel-paths.md,
"Cross-validation over placements"; ℓ* learned by `channel fit --through-wall`). Only the timing
changes: the class stays NLOS-hard and the loss (the link's strength for the RSS) stays.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from forktrack.scene.tracer import LinkTrace, PathKind
from forktrack.streams import LinkClass


def through_wall_path_m(distance_m, crossed_m, permittivity: float):
    """T = d + (√ε_r − 1)·w [m] (scalars or arrays)."""
    return distance_m + (math.sqrt(permittivity) - 1.0) * crossed_m


def time_through_walls(trace: LinkTrace, threshold_db: float, permittivity: float) -> LinkTrace:
    """``trace`` with every NLOS-hard link whose path loses more than ``threshold_db`` [dB] timed
    through the walls (:func:`through_wall_path_m`), kind ``PathKind.THROUGH_WALL``."""
    wall = (trace.link_class == int(LinkClass.NLOS_HARD)) & (trace.loss_db > threshold_db)
    path, kind = trace.path_m.copy(), trace.path_kind.copy()
    path[wall] = through_wall_path_m(trace.distance_m[wall], trace.crossed_m[wall], permittivity)
    kind[wall] = np.int8(PathKind.THROUGH_WALL)
    return dataclasses.replace(trace, path_m=path, path_kind=kind)
