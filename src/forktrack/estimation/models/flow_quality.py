"""How much to trust a flow row: variance from the PX4Flow quality, and a causal outlier screen.

**Variance from quality.** The PX4Flow reports the flow of a frame pair as the mean of its
block-matching windows and a quality q ∈ 0…255 (the share of windows whose match was accepted,
scaled to 255). On a poor floor (glossy, dark, uniform) fewer windows match, each worse, so the
angular-flow error σ_θ grows as q falls. The law used here is

    σ_θ(q) = σ_255 · (255 / q)^p                                  [rad per integration interval]

with σ_255 = ``flow_angular_sigma_rad`` (the error at full quality) and p = ``flow_quality_exponent``.
p = 1 is the simulated camera's own law (:mod:`forktrack.sensors.flow`: σ_eff = noise_sigma_rad ·
255 / q); p = 1/2 is the averaging of N·q/255 independent windows of equal error (a real camera
whose windows fail without degrading the rest). The angular error maps to the mean body velocity
through u = θ·h/Δt (docs/conventions.md), with the row's own height h = ``distance_m`` [m] and
Δt = ``integration_time_s`` [s]. The height itself is measured (sonar, σ_h =
``flow_distance_sigma_m``), and u scales with it: a height error δh gives δu_c = u_c δh / h on
component c. A quality-independent floor σ_0 = ``flow_velocity_sigma_mps`` (lever arm, camera
alignment, the motion within the interval) adds in quadrature:

    Var u_c = σ_0² + (σ_θ(q) · h / Δt)² + (u_c · σ_h / h)²        [m²/s²], c = x, y

σ_255 = 0 switches the law off (σ_0 alone, the constant of earlier releases). Rows with
q < ``flow_min_quality`` are dropped before (q = 0 is a PX4Flow that lost track).

**Causal outlier screen.** Block matching that locks onto reflections or repeated texture gives a
frame whose flow is off by far more than σ_θ(q) (:mod:`forktrack.sensors.flow`: 0.5 m/s outliers
on the glossy strip). Each velocity component is predicted from the last K = ``OUTLIER_HISTORY``
accepted rows (t_i, u_i) by a Theil–Sen line (slope b = median of the pairwise slopes,
intercept = median of u_i − b t_i; robust to one outlier that slipped through), and row k is
rejected when a component departs from its prediction û_k by more than

    |u_k − û_k| > n · √(Var u_k + Var û_k) + a_max · (t_k − t_K)

with Var û_k = c_TS · mean(Var u_i) · (1/K + (t_k − t̄)² / Σ(t_i − t̄)²) (the least-squares
prediction variance, c_TS = ``THEIL_SEN_VARIANCE_FACTOR`` for the Theil–Sen estimator's lower
efficiency), t_K the newest accepted stamp, n = ``flow_outlier_sigmas`` (0: no screen) and
a_max = ``flow_outlier_max_accel_mps2`` [m/s²], the largest *change* of the sensor point's
acceleration that the line cannot follow (a forklift's acceleration steps: starting, braking;
a long gap after failures or rejections widens the allowance until a row is accepted again).
Until K rows are accepted nothing is rejected, and a row more than ``OUTLIER_MAX_GAP_S`` after
the newest accepted one restarts the history (a line is not extrapolated across a gap: a
rejection never locks the screen out for longer than that). The screen uses only earlier rows, so the batch
locator (:func:`~forktrack.estimation.models.builtin.prepare_flow`) and the online one
(:class:`~forktrack.estimation.online.OnlineLocator`) reject the same rows. Rows are screened in
the order they are processed (mid-interval stamp); the yaw-rate component (the board gyro) is
not screened.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: full-scale PX4Flow quality
FULL_QUALITY = 255
#: accepted rows the outlier screen's Theil–Sen line is fitted to
OUTLIER_HISTORY = 5
#: variance of the Theil–Sen prediction relative to least squares (its Gaussian efficiency ≈ 0.7)
THEIL_SEN_VARIANCE_FACTOR = 1.5
#: a gap [s] after the newest accepted row beyond which the screen restarts its history
OUTLIER_MAX_GAP_S = 0.2


def flow_velocity_variance(quality, distance_m, integration_time_s, cfg, u=None) -> np.ndarray:
    """Var u [m²/s²] of flow rows (module docstring): (n,) without the measured velocities ``u``,
    (n, 2) per component with them (the height term needs u). Quality ≥ 1 expected (rows below
    ``flow_min_quality`` ≥ 1 are dropped before; q = 0 is treated as q = 1)."""
    q = np.maximum(np.asarray(quality, float), 1.0)
    h = np.asarray(distance_m, float)
    var = np.full(q.shape, cfg.flow_velocity_sigma_mps**2)
    if cfg.flow_angular_sigma_rad > 0:
        sigma_rad = cfg.flow_angular_sigma_rad * (FULL_QUALITY / q) ** cfg.flow_quality_exponent
        var = var + (sigma_rad * h / np.asarray(integration_time_s, float)) ** 2
    if u is None:
        return var
    rel = np.asarray(cfg.flow_distance_sigma_m / h, float)
    return var[..., None] + (np.asarray(u, float) * rel[..., None]) ** 2


@njit(cache=True, error_model="numpy")
def small_median(v, n):
    """The median of v[:n] (sorted in place by insertion: the screen's few dozen values), as
    ``np.median`` computes it: the middle value, or the mean of the two middle ones."""
    for i in range(1, n):
        t = v[i]
        j = i - 1
        while j >= 0 and v[j] > t:
            v[j + 1] = v[j]
            j -= 1
        v[j + 1] = t
    h = n // 2
    return v[h] if n % 2 else 0.5 * (v[h - 1] + v[h])


@njit(cache=True, error_model="numpy")
def screen_row(hist, n_hist, t_s, ux, uy, var, n_sigma, max_accel):
    """One row through the screen (module docstring). ``hist`` (K, 4) holds the accepted rows
    (t, u_x, u_y, Var u), oldest first, ``n_hist`` how many; returns (accepted, new n_hist) and
    appends an accepted row to ``hist`` in place."""
    k = hist.shape[0]
    if n_hist > 0 and t_s - hist[n_hist - 1, 0] > OUTLIER_MAX_GAP_S:
        n_hist = 0
    if n_sigma > 0 and n_hist == k:
        t_mean = np.mean(hist[:, 0])
        tc = hist[:, 0] - t_mean
        x = t_s - t_mean
        stt = max(np.sum(tc * tc), 1e-12)
        var_pred = THEIL_SEN_VARIANCE_FACTOR * np.mean(hist[:, 3]) * (1.0 / k + x * x / stt)
        bound = n_sigma * math.sqrt(var + var_pred) + max_accel * max(t_s - hist[k - 1, 0], 0.0)
        slopes = np.empty(k * (k - 1) // 2)
        for c, u in ((1, ux), (2, uy)):
            n = 0
            for i in range(k):
                for j in range(i + 1, k):
                    d = tc[j] - tc[i]
                    slopes[n] = (hist[j, c] - hist[i, c]) / d if d > 0 else 0.0
                    n += 1
            b = small_median(slopes, slopes.shape[0])
            resid = np.empty(k)
            for i in range(k):
                resid[i] = hist[i, c] - b * tc[i]
            a = small_median(resid, k)
            if abs(u - (a + b * x)) > bound:
                return False, n_hist
    if n_hist == k:  # drop the oldest (explicit copies: a slice assignment compiles numba's shape check)
        for i in range(k - 1):
            for c in range(4):
                hist[i, c] = hist[i + 1, c]
        n_hist -= 1
    hist[n_hist, 0] = t_s
    hist[n_hist, 1] = ux
    hist[n_hist, 2] = uy
    hist[n_hist, 3] = var
    return True, n_hist + 1


@njit(cache=True, error_model="numpy")
def _screen_all(t_s, u, var, n_sigma, max_accel):
    hist = np.zeros((OUTLIER_HISTORY, 4))
    n_hist = np.int64(0)  # not the literal 0, which would compile screen_row a second time
    keep = np.zeros(t_s.shape[0], np.bool_)
    for r in range(t_s.shape[0]):
        keep[r], n_hist = screen_row(hist, n_hist, t_s[r], u[r, 0], u[r, 1], var[r], n_sigma, max_accel)
    return keep


class FlowOutlierScreen:
    """The screen of the module docstring for rows arriving one at a time (the online locator);
    the same compiled step as :func:`screen_flow_outliers`, so both reject the same rows."""

    def __init__(self, cfg):
        self.n_sigma = float(cfg.flow_outlier_sigmas)
        self.max_accel = float(cfg.flow_outlier_max_accel_mps2)
        self.hist = np.zeros((OUTLIER_HISTORY, 4))
        self.n_hist = 0

    def accept(self, t_s: float, u, var: float) -> bool:
        """Whether the row (stamp [s], velocity (u_x, u_y) [m/s], its Var [m²/s²]) is accepted."""
        row = (float(t_s), float(u[0]), float(u[1]), float(var))
        ok, self.n_hist = screen_row(self.hist, self.n_hist, *row, self.n_sigma, self.max_accel)
        return bool(ok)


def screen_flow_outliers(t_s: np.ndarray, u: np.ndarray, var: np.ndarray, cfg) -> np.ndarray:
    """Accepted mask (n,) of rows in processing order: stamps (n,) [s], velocities (n, 2), Var (n,)."""
    t_s = np.ascontiguousarray(t_s, float)
    u = np.ascontiguousarray(np.asarray(u, float).reshape(-1, 2))
    var = np.ascontiguousarray(var, float)
    return _screen_all(t_s, u, var, float(cfg.flow_outlier_sigmas), float(cfg.flow_outlier_max_accel_mps2))
