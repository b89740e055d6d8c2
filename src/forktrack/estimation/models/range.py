"""UWB range model (paper eq. 4): ``h_j = ‖(x, y, z̄) − b_j‖``.

One component per range; ``aux[j] = (b_x, b_y, b_z)`` the anchor of range j [m]; ``consts[0] = z̄``
the tag height [m]. Compact H on (x, y): ``∂h_j/∂(x, y) = ((x − b_x), (y − b_y)) / h_j`` (0 at the
anchor itself). R = diag(σ_j²) with a σ per range (``LocatorConfig.range_sigma_m`` or per row).
"""

from __future__ import annotations

import math

from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel


@njit(MODEL_SIG, cache=True, error_model="numpy")
def range_evaluate(x, m, aux, consts, h, H):
    tag_z = consts[0]
    for j in range(m):
        dx = x[0] - aux[j, 0]
        dy = x[1] - aux[j, 1]
        dz = tag_z - aux[j, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        h[j] = d
        if d > 1e-12:
            H[j, 0] = dx / d
            H[j, 1] = dy / d
        else:
            H[j, 0] = 0.0
            H[j, 1] = 0.0


RANGE_MODEL = MeasurementModel("range", range_evaluate, cols=(0, 1), aux_width=3)
