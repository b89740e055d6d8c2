"""UWB range model (paper eq. 4): ``h_j = ‖(x, y, z̄) − b_j‖``.

One component per range; ``aux[j] = (b_x, b_y, b_z)`` the anchor of range j [m]; ``consts[0] = z̄``
the tag height [m]. Compact H on (x, y): ``∂h_j/∂(x, y) = ((x − b_x), (y − b_y)) / h_j`` (0 at the
anchor itself). With the optional range-offset state b = x[8] (``run_locator(...,
estimate_range_bias=True)``) every range is ``h_j = ‖·‖ + b`` and ``∂h_j/∂b = 1``; in an 8-state
run column 8 is not used (:func:`~forktrack.estimation.iekf.state_columns`) and h is unchanged.
R = diag(σ_j²) with a σ per range (``LocatorConfig.range_sigma_m`` or per row).
"""

from __future__ import annotations

import math

from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel
from forktrack.estimation.motion import RANGE_BIAS


@njit(MODEL_SIG, cache=True, error_model="numpy")
def range_evaluate(x, m, aux, consts, h, H):
    tag_z = consts[0]
    with_bias = x.shape[0] > RANGE_BIAS
    for j in range(m):
        dx = x[0] - aux[j, 0]
        dy = x[1] - aux[j, 1]
        dz = tag_z - aux[j, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        h[j] = d + x[RANGE_BIAS] if with_bias else d
        H[j, 2] = 1.0
        if d > 1e-12:
            H[j, 0] = dx / d
            H[j, 1] = dy / d
        else:
            H[j, 0] = 0.0
            H[j, 1] = 0.0


RANGE_MODEL = MeasurementModel("range", range_evaluate, cols=(0, 1, RANGE_BIAS), aux_width=3)
