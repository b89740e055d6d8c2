"""Motion model of the locator: transition F and process noise Q (paper eqs. 2, 8, 9).

Textbook symbols (FilterPy style), used throughout ``forktrack.estimation``:

- ``x``  state vector (8,), paper eq. 1: ``(x, y, vx, vy, ax, ay, θ, ω)`` — world-frame position [m],
  velocity [m/s], acceleration [m/s²], heading θ [rad] wrapped to (−π, π], yaw rate ω [rad/s].
  Indices by name: :class:`StateIndex`.
- ``P``  state covariance (8, 8).
- ``F``  state transition matrix: ``x⁻ = F x`` (eq. 8).
- ``Q``  process noise covariance (the paper's ``Cn``): ``P⁻ = F P Fᵀ + Q`` (eq. 9).

F is constant acceleration for (x, vx, ax) and (y, vy, ay), and constant turn rate for (θ, ω).

Q comes from continuous white noise driving the highest derivative of each block, discretised
exactly over ``dt`` (Bar-Shalom, *Estimation with Applications to Tracking and Navigation*, §6.2):

- translation: white **jerk** of spectral density ``q = jerk_sigma²`` [m²/s⁵] per axis, x and y
  independent::

      Q_axis = q · [[dt⁵/20, dt⁴/8, dt³/6],
                    [dt⁴/8,  dt³/3, dt²/2],
                    [dt³/6,  dt²/2, dt   ]]

  The paper's "maximum jolt 0.1 m/s³" (§5) is read as ``jerk_sigma = 0.1``, i.e. ``q = 0.01``
  (so that over 1 s the acceleration random-walks by 0.1 m/s² one-sigma);
- heading: white **angular acceleration** of spectral density ``q_ω`` [rad²/s³]::

      Q_θω = q_ω · [[dt³/3, dt²/2],
                    [dt²/2, dt   ]]

The jitted :func:`predict_inplace` applies F by row/column operations instead of a dense 8×8
product (F has 5 off-diagonal entries), which keeps the prediction at ~100 flops.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np
from numba import njit

N_STATE = 8
#: index of the common range offset b [m], the optional 9th state (run_locator(...,
#: estimate_range_bias=True)); a run without it has 8 states and never touches index 8
RANGE_BIAS = 8
#: largest state length (the paper's 8 + the range offset)
MAX_STATE = 9


@njit(cache=True, error_model="numpy")
def wrap_angle(a):
    """Wrap an angle [rad] to (−π, π] (numba; ``forktrack.geometry.wrap_angle`` uses ``math.fmod``,
    which numba 0.68 does not compile)."""
    w = a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))
    if w <= -math.pi:
        w += 2.0 * math.pi
    return w


class StateIndex(IntEnum):
    """Indices of the state vector (paper eq. 1)."""

    X = 0  #: world x [m]
    Y = 1  #: world y [m]
    VX = 2  #: world-frame velocity x [m/s]
    VY = 3  #: world-frame velocity y [m/s]
    AX = 4  #: world-frame acceleration x [m/s²]
    AY = 5  #: world-frame acceleration y [m/s²]
    THETA = 6  #: heading θ [rad], (−π, π]
    OMEGA = 7  #: yaw rate ω [rad/s]


def transition_matrix(dt: float) -> np.ndarray:
    """F for a step of ``dt`` seconds (8, 8)."""
    F = np.eye(N_STATE)
    for p, v, a in ((0, 2, 4), (1, 3, 5)):
        F[p, v] = dt
        F[p, a] = 0.5 * dt * dt
        F[v, a] = dt
    F[6, 7] = dt
    return F


def process_noise(dt: float, jerk_sigma: float, yaw_accel_density: float) -> np.ndarray:
    """Q for a step of ``dt`` seconds (8, 8): white jerk of density ``jerk_sigma²`` per axis and
    white angular acceleration of density ``yaw_accel_density`` [rad²/s³]."""
    Q = np.zeros((N_STATE, N_STATE))
    _add_process_noise(Q, dt, jerk_sigma * jerk_sigma, yaw_accel_density)
    return Q


@njit(cache=True, error_model="numpy")
def _add_process_noise(P: np.ndarray, dt: float, q_lin: float, q_ang: float) -> None:
    """P += Q(dt) in place (q_lin [m²/s⁵], q_ang [rad²/s³])."""
    dt2 = dt * dt
    dt3 = dt2 * dt
    q00 = q_lin * dt3 * dt2 / 20.0
    q01 = q_lin * dt2 * dt2 / 8.0
    q02 = q_lin * dt3 / 6.0
    q11 = q_lin * dt3 / 3.0
    q12 = q_lin * dt2 / 2.0
    q22 = q_lin * dt
    for p in range(2):
        v = p + 2
        a = p + 4
        P[p, p] += q00
        P[p, v] += q01
        P[v, p] += q01
        P[p, a] += q02
        P[a, p] += q02
        P[v, v] += q11
        P[v, a] += q12
        P[a, v] += q12
        P[a, a] += q22
    P[6, 6] += q_ang * dt3 / 3.0
    P[6, 7] += q_ang * dt2 / 2.0
    P[7, 6] += q_ang * dt2 / 2.0
    P[7, 7] += q_ang * dt


@njit(cache=True, error_model="numpy")
def predict_inplace(
    x: np.ndarray, P: np.ndarray, dt: float, q_lin: float, q_ang: float, q_bias: float
) -> None:
    """x ← F x (θ wrapped), P ← F P Fᵀ + Q, in place, for ``dt`` ≥ 0 seconds. With the range-offset
    state (length 9) b is a random walk: F_bb = 1, Q_bb = q_bias·dt [m²/s · s]."""
    h = 0.5 * dt * dt
    for p in range(2):
        x[p] += dt * x[p + 2] + h * x[p + 4]
        x[p + 2] += dt * x[p + 4]
    x[6] = wrap_angle(x[6] + dt * x[7])
    # rows: P ← F P
    for j in range(P.shape[0]):
        for p in range(2):
            P[p, j] += dt * P[p + 2, j] + h * P[p + 4, j]
            P[p + 2, j] += dt * P[p + 4, j]
        P[6, j] += dt * P[7, j]
    # columns: P ← P Fᵀ
    for i in range(P.shape[0]):
        for p in range(2):
            P[i, p] += dt * P[i, p + 2] + h * P[i, p + 4]
            P[i, p + 2] += dt * P[i, p + 4]
        P[i, 6] += dt * P[i, 7]
    _add_process_noise(P, dt, q_lin, q_ang)
    if P.shape[0] > RANGE_BIAS:
        P[RANGE_BIAS, RANGE_BIAS] += q_bias * dt
    for i in range(P.shape[0]):
        for j in range(i + 1, P.shape[0]):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


def predict(
    x: np.ndarray, P: np.ndarray, dt: float, jerk_sigma: float, yaw_accel_density: float
) -> tuple[np.ndarray, np.ndarray]:
    """Pure prediction (eqs. 8, 9): returns new ``(x⁻, P⁻)``; the inputs are not modified."""
    if not dt >= 0.0:
        raise ValueError(f"dt must be >= 0, got {dt}")
    xn = np.array(x, dtype=float)
    Pn = np.array(P, dtype=float)
    predict_inplace(xn, Pn, float(dt), jerk_sigma * jerk_sigma, float(yaw_accel_density), 0.0)
    return xn, Pn
