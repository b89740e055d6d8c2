"""IMU model (paper eq. 7 with the IMU's lever arm and, optionally, its biases):

    h = (R(θ) a − ω² r + b_a,  θ + δψ,  ω + b_ω)

Components: body-frame specific force a_bx, a_by [m/s²], the IMU's own yaw [rad] (residual
wrapped) and gyro z [rad/s]. R(θ) = [[cos θ, sin θ], [−sin θ, cos θ]] maps the world acceleration
into the body frame (planar motion, level IMU).

- **Lever arm** r = (r_x, r_y) [m], body frame (x forward, y left), from the rotation centre (the
  state's point) to the accelerometer: the IMU point's acceleration is a + α ẑ×r + ω ẑ×(ω ẑ×r)
  (the simulator's, sensors/imu.py); the filter's constant-turn model has α = ω̇ = 0, so the
  model keeps the centripetal term −ω² r (body frame) and drops the tangential α (−r_y, r_x) — the
  remaining modelling error, zero for an IMU at the centre (the paper's).
- **Biases** (the IMU-bias block at ``imu_base``, :class:`~forktrack.estimation.motion.StateLayout`):
  b_a = (b_ax, b_ay) body frame [m/s²] adds to the specific force, b_ω [rad/s] to the gyro, and
  δψ [rad] — the drift of the IMU's attitude output, which integrates the biased gyro
  (δψ̇ = b_ω, motion.py) — to the yaw. Without the block (``imu_base`` = −1) h is eq. 7.

Constants: ``consts = (r_x, r_y, imu_base)`` (shorter: zero lever arm, no biases). Compact H on
the columns (ax, ay, θ, ω, 8, 9, 10, 11, 12): the 8 … 12 columns that exist in the run's state;
only the block's four carry a 1 (index 8 is the range offset when the run has one). R = diag(σ_a²,
σ_a², σ_yaw², σ_gyro²) from the LocatorConfig.
"""

from __future__ import annotations

import math

from numba import njit

from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel
from forktrack.estimation.motion import IMU_BIAS_AX, IMU_BIAS_AY, IMU_BIAS_W, IMU_YAW_ERROR, MAX_STATE

IMU_DIM = 4
#: first state column of the compact H (ax)
FIRST_COL = 4
IMU_COLS = tuple(range(FIRST_COL, MAX_STATE))


@njit(MODEL_SIG, cache=True, error_model="numpy")
def imu_evaluate(x, m, aux, consts, h, H):
    c = math.cos(x[6])
    s = math.sin(x[6])
    ax = x[4]
    ay = x[5]
    w = x[7]
    rx = consts[0] if consts.shape[0] > 1 else 0.0
    ry = consts[1] if consts.shape[0] > 1 else 0.0
    base = int(consts[2]) if consts.shape[0] > 2 else -1
    h[0] = c * ax + s * ay - w * w * rx
    h[1] = -s * ax + c * ay - w * w * ry
    h[2] = x[6]
    h[3] = w
    nc = min(len(IMU_COLS), x.shape[0] - FIRST_COL)
    for j in range(IMU_DIM):
        for k in range(nc):
            H[j, k] = 0.0
    H[0, 0] = c
    H[0, 1] = s
    H[0, 2] = -s * ax + c * ay
    H[0, 3] = -2.0 * w * rx
    H[1, 0] = -s
    H[1, 1] = c
    H[1, 2] = -c * ax - s * ay
    H[1, 3] = -2.0 * w * ry
    H[2, 2] = 1.0
    H[3, 3] = 1.0
    if base >= 0:
        k = base - FIRST_COL
        h[0] += x[base + IMU_BIAS_AX]
        h[1] += x[base + IMU_BIAS_AY]
        h[2] += x[base + IMU_YAW_ERROR]
        h[3] += x[base + IMU_BIAS_W]
        H[0, k + IMU_BIAS_AX] = 1.0
        H[1, k + IMU_BIAS_AY] = 1.0
        H[2, k + IMU_YAW_ERROR] = 1.0
        H[3, k + IMU_BIAS_W] = 1.0


IMU_MODEL = MeasurementModel("imu", imu_evaluate, cols=IMU_COLS, angles=(2,), dim=IMU_DIM)
