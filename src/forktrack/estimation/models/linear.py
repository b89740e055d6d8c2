"""Linear model ``h = H x`` with a given matrix: ``aux[j]`` is row j of H (8 entries), for tests
and external position fixes. Compact H = the full H (all 8 columns)."""

from __future__ import annotations

from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel
from forktrack.estimation.motion import N_STATE


@njit(MODEL_SIG, cache=True, error_model="numpy")
def linear_evaluate(x, m, aux, consts, h, H):
    for j in range(m):
        acc = 0.0
        for k in range(N_STATE):
            H[j, k] = aux[j, k]
            acc += aux[j, k] * x[k]
        h[j] = acc


LINEAR_MODEL = MeasurementModel("linear", linear_evaluate, cols=tuple(range(N_STATE)), aux_width=N_STATE)
