"""Initialisation of the locator from a window of UWB rows (one function for batch and online).

Most real two-way-ranging tags range one anchor at a time, so no single stamp carries 3 ranges.
The locator therefore initialises from the first *window* of range batches that covers ≥ 3
distinct anchors:

- batches are fed in time order (:meth:`InitWindow.add`); a batch is the rows sharing a stamp /
  ``seq`` (a simultaneous UWB cycle, or one asynchronous range);
- the window ending at batch b holds the batches with stamps in ``[t_b − W, t_b]``. ``W`` [s] is
  given (``init_window_s``) or taken from the data's per-anchor rate (:func:`window_from_rate`:
  1.5 × the median over anchors of each anchor's median interval between ranges over the log's
  first 20,000 rows, so that every anchor ranging at that rate appears at least once despite
  jitter);
- if batch b alone covers ≥ 3 anchors it is used alone (a simultaneous cycle needs no window: the
  paper's simulated runs initialise exactly as before); otherwise the window's rows are used, with
  the **latest** range of each anchor in the window (the one closest to the start stamp; older
  ranges of the same anchor are dropped, not averaged, because the vehicle may move in between);
- the fix is :func:`multilaterate` over those ranges (2-D Gauss-Newton from the anchors' centroid
  at the known tag height z̄, covariance (JᵀR⁻¹J)⁻¹); a degenerate geometry skips to the next
  batch. The filter starts at ``t_b``, the window's last stamp, with the fix as position,
  velocity and acceleration 0 with the configured σ, θ = 0 with σ = π (or an IMU yaw, see
  :func:`initial_state`).

What was used is returned as :class:`InitInfo` (stamps of the window, W, ranges and anchors).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from forktrack.estimation.motion import N_STATE, StateIndex

#: the automatic window is this multiple of the typical per-anchor ranging interval
WINDOW_RATE_FACTOR = 1.5
#: rows of the log that :func:`window_from_rate` reads (from its start)
RATE_ROWS = 20_000
MIN_ANCHORS = 3


@dataclass(frozen=True)
class InitInfo:
    """The window the initial fix was solved over."""

    t_start_s: float  #: stamp of the oldest range used [s]
    t_end_s: float  #: stamp of the newest range used = the filter's start time [s]
    window_s: float  #: the window length W allowed [s] (NaN: not known yet, batch alone)
    n_ranges: int  #: ranges used by the fix
    n_anchors: int  #: distinct anchors among them
    n_batches: int  #: batches (stamps) the used ranges come from

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Fix:
    """An initial fix: position [m] and its covariance, the rows used, and their window."""

    p: np.ndarray  #: (2,) position [m]
    P: np.ndarray  #: (2, 2) covariance [m²]
    rows_used: np.ndarray  #: caller's row ids of the ranges used (int64)
    info: InitInfo


def window_from_rate(t_s: np.ndarray, anchor_rows: np.ndarray) -> float:
    """W [s] from the data's per-anchor rate (module docstring); NaN if no anchor repeats. Only
    the first :data:`RATE_ROWS` rows are looked at: the window serves the start of the log, and a
    median over that many intervals is settled (a long log would otherwise cost a pass over all
    of its rows)."""
    t_s, anchor_rows = t_s[:RATE_ROWS], anchor_rows[:RATE_ROWS]
    periods = []
    for a in np.unique(anchor_rows):
        ta = t_s[anchor_rows == a]
        if ta.shape[0] >= 2:
            d = np.diff(ta)
            d = d[d > 0]
            if d.shape[0]:
                periods.append(float(np.median(d)))
    return WINDOW_RATE_FACTOR * float(np.median(periods)) if periods else float("nan")


def multilaterate(
    anchors_xyz: np.ndarray, range_m: np.ndarray, sigma_m: np.ndarray, tag_z_m: float, max_iter: int = 50
) -> tuple[np.ndarray, np.ndarray] | None:
    """2-D position [m] and its covariance (JᵀR⁻¹J)⁻¹ from ≥ 3 ranges at known tag height, by
    Gauss-Newton from the anchors' centroid; None if the geometry is degenerate."""
    p = anchors_xyz[:, :2].mean(axis=0)
    w = 1.0 / np.asarray(sigma_m, float) ** 2
    for _ in range(max_iter):
        d = np.column_stack([p - anchors_xyz[:, :2], tag_z_m - anchors_xyz[:, 2]])
        rho = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        J = d[:, :2] / rho[:, None]
        N = J.T @ (J * w[:, None])
        if np.linalg.cond(N) > 1e10:
            return None
        step = np.linalg.solve(N, J.T @ (w * (range_m - rho)))
        p = p + step
        if np.linalg.norm(step) < 1e-10:
            break
    d = np.column_stack([p - anchors_xyz[:, :2], tag_z_m - anchors_xyz[:, 2]])
    J = d[:, :2] / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
    N = J.T @ (J * w[:, None])
    if np.linalg.cond(N) > 1e10:
        return None
    return p, np.linalg.solve(N, np.eye(2))


class InitWindow:
    """Collects range batches until a window covers ≥ 3 anchors and its fix is not degenerate.

    ``anchors_xyz`` (M, 3) [m]; batches give anchor rows (indices into it), ranges [m], variances
    [m²] and the caller's ids of the rows (returned in :attr:`Fix.rows_used`). ``window_s`` None:
    estimated from the rows seen so far (:func:`window_from_rate`), which a batch run computes
    over the whole log instead. ``rejected`` counts degenerate candidate fixes."""

    def __init__(self, anchors_xyz: np.ndarray, tag_z_m: float, window_s: float | None) -> None:
        self.anchors_xyz = np.asarray(anchors_xyz, float)
        self.tag_z_m = float(tag_z_m)
        self.window_s = window_s
        self.rejected = 0
        self._buf: deque = deque()  # (t, rows, r, var, ids)
        self._seen_t: list[np.ndarray] = []
        self._seen_rows: list[np.ndarray] = []

    def set_anchors(self, anchors_xyz: np.ndarray) -> None:
        """New anchor table: buffered rows refer to the old one and are dropped."""
        self.anchors_xyz = np.asarray(anchors_xyz, float)
        self._buf.clear()

    def _window(self) -> float:
        if self.window_s is not None:
            return float(self.window_s)
        if not self._seen_t:
            return float("nan")
        return window_from_rate(np.concatenate(self._seen_t), np.concatenate(self._seen_rows))

    def add(self, t: float, rows: np.ndarray, r: np.ndarray, var: np.ndarray, ids: np.ndarray) -> Fix | None:
        """Feed one batch at stamp ``t`` [s]; returns the fix once one is possible, else None."""
        rows = np.asarray(rows, np.int64)
        if self.window_s is None:
            self._seen_t.append(np.full(rows.shape[0], float(t)))
            self._seen_rows.append(rows)
        if np.unique(rows).shape[0] >= MIN_ANCHORS:  # the batch alone: a simultaneous cycle
            fix = self._solve(rows, r, var, ids, (t, t), 1, self._window())
            if fix is not None:
                return fix
        w = self._window()
        self._buf.append((float(t), rows, np.asarray(r, float), np.asarray(var, float), np.asarray(ids)))
        while self._buf and not (self._buf[0][0] >= t - w):  # NaN W keeps only this batch
            self._buf.popleft()
        return self._from_buffer(w)

    def _from_buffer(self, w: float) -> Fix | None:
        latest: dict[int, tuple] = {}
        for bt, rows, r, var, ids in self._buf:  # oldest first: later rows overwrite
            for j in range(rows.shape[0]):
                latest[int(rows[j])] = (bt, r[j], var[j], ids[j])
        if len(latest) < MIN_ANCHORS:
            return None
        keys = sorted(latest)
        vals = [latest[k] for k in keys]
        ts = np.array([v[0] for v in vals])
        fix = self._solve(np.array(keys, np.int64), np.array([v[1] for v in vals]),
                          np.array([v[2] for v in vals]), np.array([v[3] for v in vals]),
                          (float(ts.min()), float(ts.max())), np.unique(ts).shape[0], w)  # fmt: skip
        return fix

    def _solve(self, rows, r, var, ids, span, n_batches, w) -> Fix | None:
        if np.unique(rows).shape[0] < MIN_ANCHORS:
            return None
        sol = multilaterate(self.anchors_xyz[rows], np.asarray(r, float), np.sqrt(var), self.tag_z_m)
        if sol is None:
            self.rejected += 1
            return None
        n_anchors = int(np.unique(rows).shape[0])
        info = InitInfo(span[0], span[1], w, int(rows.shape[0]), n_anchors, int(n_batches))
        return Fix(sol[0], sol[1], np.asarray(ids), info)


def initial_state(fix: Fix, cfg, imu_yaw_rad: float = float("nan")) -> tuple[np.ndarray, np.ndarray]:
    """(x0, P0) from a fix and the locator configuration's initial σ; a finite ``imu_yaw_rad``
    (the last IMU yaw at or before the start, configurations with the IMU) seeds θ with σ of the
    IMU yaw."""
    x0 = np.zeros(N_STATE)
    x0[:2] = fix.p
    P0 = np.diag([0, 0] + [cfg.init_velocity_sigma_mps**2] * 2 + [cfg.init_accel_sigma_mps2**2] * 2
                 + [np.pi**2, cfg.init_yaw_rate_sigma_radps**2]).astype(float)  # fmt: skip
    P0[:2, :2] = fix.P
    if np.isfinite(imu_yaw_rad):
        x0[StateIndex.THETA] = imu_yaw_rad
        P0[StateIndex.THETA, StateIndex.THETA] = cfg.imu_yaw_sigma_rad**2
    return x0, P0
