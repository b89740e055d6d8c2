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

Optional states after the paper's 8 (:class:`StateLayout`, explicit indices, never guessed from
the length):

- the common range offset b [m] at index :data:`RANGE_BIAS` = 8 (``estimate_range_bias``), a
  random walk of density q_b [m²/s];
- the IMU-bias block (``LocatorConfig.estimate_imu_bias``) of :data:`IMU_BIAS_STATES` states at
  ``imu_base`` = 8, or 9 after b: body-frame accelerometer biases b_ax, b_ay [m/s²], gyro-z bias
  b_ω [rad/s] and the IMU's yaw error δψ [rad] (its attitude output integrates the biased gyro:
  ψ = θ + δψ). Dynamics (continuous): ḃ_a = w_a, ḃ_ω = w_ω, δψ̇ = b_ω + w_ψ with white w of
  densities q_a [m²/s⁵], q_ω [rad²/s³], q_ψ [rad²/s]; discretised exactly over dt::

      F: δψ += dt · b_ω
      Q_a = q_a dt (each axis),   Q_(b_ω, δψ) = q_ω · [[dt, dt²/2], [dt²/2, dt³/3]] + diag(0, q_ψ dt)

The noise of the optional states reaches the kernel as the ``q_bias`` argument: a float (the range
offset's q_b at index 8 when the state is longer than 8; the paper's and the range-offset runs) or
an :data:`AugmentedNoise` record (explicit indices; runs with the IMU-bias block).

The anchor-offset block (``LocatorConfig.estimate_anchor_offsets``; after every other block, one
state o_k [m] per anchor of the run) has F = I and Q = 0 here: its states decorrelate with the
change of their anchor's distance, not with time, so the range update applies their transition
when it observes them (estimation/anchor_offsets.py).
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numba import njit, types
from numba.extending import overload

N_STATE = 8
#: index of the common range offset b [m], the optional 9th state (run_locator(...,
#: estimate_range_bias=True)); a run without it has 8 states and never touches index 8
RANGE_BIAS = 8
#: IMU-bias block, offsets from its first index ``imu_base``: accelerometer biases (body x, y)
#: [m/s²], gyro-z bias [rad/s], the IMU yaw output's error δψ [rad]
IMU_BIAS_AX, IMU_BIAS_AY, IMU_BIAS_W, IMU_YAW_ERROR = 0, 1, 2, 3
IMU_BIAS_STATES = 4
#: largest state length (the paper's 8 + the range offset + the IMU-bias block)
MAX_STATE = N_STATE + 1 + IMU_BIAS_STATES

#: process noise of the optional states with their explicit indices (−1: absent): range offset
#: index and q_b [m²/s]; IMU-bias block start and q_a [m²/s⁵], q_ω [rad²/s³], q_ψ [rad²/s]
AugmentedNoise = namedtuple("AugmentedNoise", "range_index q_range imu_base q_accel q_gyro q_yaw")


@dataclass(frozen=True)
class StateLayout:
    """Which optional states a run carries and where (module docstring)."""

    range_bias: bool = False
    imu_bias: bool = False
    #: number of per-anchor range offsets o_k (the anchor-offset block, last; 0: none)
    anchor_offsets: int = 0

    @property
    def _fixed_n(self) -> int:
        """Length of the state before the anchor-offset block."""
        return N_STATE + int(self.range_bias) + IMU_BIAS_STATES * int(self.imu_bias)

    @property
    def n(self) -> int:
        """State length."""
        return self._fixed_n + self.anchor_offsets

    @property
    def offset_base(self) -> int:
        """Index of o_0 (the anchor-offset block's first state, after every other block), or −1."""
        return self._fixed_n if self.anchor_offsets else -1

    @property
    def range_index(self) -> int:
        """Index of the range offset b, or −1."""
        return RANGE_BIAS if self.range_bias else -1

    @property
    def imu_base(self) -> int:
        """Index of b_ax (the IMU-bias block's first state), or −1."""
        return N_STATE + int(self.range_bias) if self.imu_bias else -1

    def noise(self, q_range: float, q_accel: float, q_gyro: float, q_yaw: float):
        """The ``q_bias`` argument of :func:`predict_inplace`: a float without the IMU-bias block
        (bit-identical to the paper's and the range-offset runs) — q_range with the range offset
        b, else 0 (index 8 is then o_0 of the anchor-offset block, or nothing) — else the record."""
        if not self.imu_bias:
            return float(q_range) if self.range_bias else 0.0
        return AugmentedNoise(self.range_index, float(q_range), self.imu_base,
                              float(q_accel), float(q_gyro), float(q_yaw))  # fmt: skip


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
    """x ← F x (θ wrapped), P ← F P Fᵀ + Q, in place, for ``dt`` ≥ 0 seconds. ``q_bias``: the
    optional states' noise (module docstring) — a float q_b [m²/s] (the range offset at index 8 of
    a longer state: F_bb = 1, Q_bb = q_b·dt) or an :data:`AugmentedNoise` record."""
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
    augmented_predict(x, P, dt, q_bias)
    for i in range(P.shape[0]):
        for j in range(i + 1, P.shape[0]):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


def augmented_predict(x, P, dt, q_bias):
    """The optional states' part of the prediction, after the paper's 8 states' F P Fᵀ + Q
    (F is block diagonal, so the blocks are applied one after the other)."""


@overload(augmented_predict, jit_options={"cache": True, "error_model": "numpy"})
def _augmented_predict_impl(x, P, dt, q_bias):
    if isinstance(q_bias, types.Float):

        def range_only(x, P, dt, q_bias):
            if P.shape[0] > RANGE_BIAS:
                P[RANGE_BIAS, RANGE_BIAS] += q_bias * dt

        return range_only

    def with_record(x, P, dt, q_bias):
        r = q_bias.range_index
        if r >= 0:
            P[r, r] += q_bias.q_range * dt
        b = q_bias.imu_base
        if b >= 0:
            imu_bias_predict(x, P, dt, b, q_bias.q_accel, q_bias.q_gyro, q_bias.q_yaw)

    return with_record


@njit(cache=True, error_model="numpy")
def inflate_position(P, alpha, out):
    """out = D P D with D = diag(√α, √α, 1, …): the position variances × α, the position
    covariances × √α, correlations kept (a re-opened track's prior; ``out`` may be ``P``)."""
    d = math.sqrt(alpha)
    for a in range(P.shape[0]):
        for b in range(P.shape[0]):
            out[a, b] = P[a, b] * (d if a < 2 else 1.0) * (d if b < 2 else 1.0)


@njit(cache=True, error_model="numpy")
def imu_bias_predict(x, P, dt, b, q_accel, q_gyro, q_yaw):
    """IMU-bias block at ``b``: δψ += dt·b_ω on x and on P's rows and columns, then its Q."""
    w = b + IMU_BIAS_W
    e = b + IMU_YAW_ERROR
    x[e] += dt * x[w]
    n = P.shape[0]
    for j in range(n):
        P[e, j] += dt * P[w, j]
    for i in range(n):
        P[i, e] += dt * P[i, w]
    P[b + IMU_BIAS_AX, b + IMU_BIAS_AX] += q_accel * dt
    P[b + IMU_BIAS_AY, b + IMU_BIAS_AY] += q_accel * dt
    P[w, w] += q_gyro * dt
    P[w, e] += q_gyro * dt * dt / 2.0
    P[e, w] += q_gyro * dt * dt / 2.0
    P[e, e] += q_gyro * dt * dt * dt / 3.0 + q_yaw * dt


@njit(cache=True, error_model="numpy")
def transition_rows(M, dt, q_bias):
    """M ← F M in place (F's row operations only, no noise; the smoother's F P)."""
    h = 0.5 * dt * dt
    for j in range(M.shape[1]):
        for p in range(2):
            M[p, j] += dt * M[p + 2, j] + h * M[p + 4, j]
            M[p + 2, j] += dt * M[p + 4, j]
        M[6, j] += dt * M[7, j]
    augmented_rows(M, dt, q_bias)


def augmented_rows(M, dt, q_bias):
    """The optional states' rows of F applied to M (identity without the IMU-bias block)."""


@overload(augmented_rows, jit_options={"cache": True, "error_model": "numpy"})
def _augmented_rows_impl(M, dt, q_bias):
    if isinstance(q_bias, types.Float):
        return lambda M, dt, q_bias: None

    def with_record(M, dt, q_bias):
        b = q_bias.imu_base
        if b >= 0:
            for j in range(M.shape[1]):
                M[b + IMU_YAW_ERROR, j] += dt * M[b + IMU_BIAS_W, j]

    return with_record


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
