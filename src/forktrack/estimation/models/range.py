"""UWB range model (paper eq. 4 with the tag's lever arm): ``h_j = ‖(p_tag, z̄) − b_j‖ (+ b)``.

The tag sits at the body-frame lever arm l = (l_x, l_y) [m] (x forward, y left) from the state's
point p = (x, y): p_tag = p + R(θ)ᵀ l = (x + l_x cos θ − l_y sin θ, y + l_x sin θ + l_y cos θ), as
the simulator places it (simulation.tag_positions). One component per range; ``aux[j] = (b_x,
b_y, b_z)`` the anchor of range j [m]. With d_j = (p_tag − b_j)_xy and h_j = ‖·‖:

    ∂h_j/∂(x, y) = d_j / h_j,   ∂h_j/∂θ = d_j · (−l_x sin θ − l_y cos θ, l_x cos θ − l_y sin θ) / h_j

(0 at the anchor itself). ``consts = (z̄, l_x, l_y, range_index)``: the tag height [m], the lever
arm, and the index of the common range offset b (−1: none) — the layout is explicit, so an
IMU-bias state at index 8 of a run without b is never taken for it. A one-element ``(z̄,)``
(legacy callers) means no lever arm and b at index 8 when the state is longer than 8. With b every
range is ``h_j = ‖·‖ + b``, ``∂h_j/∂b = 1``. Compact H on (x, y, θ, b); a θ column of zeros for a
zero lever arm (results unchanged). R = diag(σ_j²) with a σ per range (``LocatorConfig.range_sigma_m``
or per row).
"""

from __future__ import annotations

import math

from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel
from forktrack.estimation.motion import RANGE_BIAS, StateIndex

RANGE_COLS = (int(StateIndex.X), int(StateIndex.Y), int(StateIndex.THETA), RANGE_BIAS)


@njit(MODEL_SIG, cache=True, error_model="numpy")
def range_evaluate(x, m, aux, consts, h, H):
    tag_z = consts[0]
    if consts.shape[0] > 3:
        lx = consts[1]
        ly = consts[2]
        rb = int(consts[3])
    else:
        lx = 0.0
        ly = 0.0
        rb = RANGE_BIAS if x.shape[0] > RANGE_BIAS else -1
    c = math.cos(x[6])
    s = math.sin(x[6])
    px = x[0] + lx * c - ly * s
    py = x[1] + lx * s + ly * c
    tx = -lx * s - ly * c  # ∂p_tag/∂θ
    ty = lx * c - ly * s
    has_col = x.shape[0] > RANGE_BIAS
    for j in range(m):
        dx = px - aux[j, 0]
        dy = py - aux[j, 1]
        dz = tag_z - aux[j, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        h[j] = d + x[rb] if rb >= 0 else d
        if has_col:
            H[j, 3] = 1.0 if rb >= 0 else 0.0
        if d > 1e-12:
            H[j, 0] = dx / d
            H[j, 1] = dy / d
            H[j, 2] = (dx * tx + dy * ty) / d
        else:
            H[j, 0] = 0.0
            H[j, 1] = 0.0
            H[j, 2] = 0.0


RANGE_MODEL = MeasurementModel("range", range_evaluate, cols=RANGE_COLS, aux_width=3)
