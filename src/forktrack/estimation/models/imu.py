"""IMU model (paper eq. 7): ``h = (R(θ) a, θ, ω)``.

Components: body-frame specific force a_bx, a_by [m/s²] (the IMU at the vehicle centre, planar
motion: R(θ) = [[cos θ, sin θ], [−sin θ, cos θ]] maps the world acceleration into the body frame),
the IMU's own yaw [rad] (residual wrapped) and gyro z [rad/s]. Compact H on (ax, ay, θ, ω).
No aux, no constants. R = diag(σ_a², σ_a², σ_yaw², σ_gyro²) from the LocatorConfig.
"""

from __future__ import annotations

import math

from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel

IMU_DIM = 4


@njit(MODEL_SIG, cache=True, error_model="numpy")
def imu_evaluate(x, m, aux, consts, h, H):
    c = math.cos(x[6])
    s = math.sin(x[6])
    ax = x[4]
    ay = x[5]
    h[0] = c * ax + s * ay
    h[1] = -s * ax + c * ay
    h[2] = x[6]
    h[3] = x[7]
    for j in range(IMU_DIM):
        for k in range(4):
            H[j, k] = 0.0
    H[0, 0] = c
    H[0, 1] = s
    H[0, 2] = -s * ax + c * ay
    H[1, 0] = -s
    H[1, 1] = c
    H[1, 2] = -c * ax - s * ay
    H[2, 2] = 1.0
    H[3, 3] = 1.0


IMU_MODEL = MeasurementModel("imu", imu_evaluate, cols=(4, 5, 6, 7), angles=(2,), dim=IMU_DIM)
