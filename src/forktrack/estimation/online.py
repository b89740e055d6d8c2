"""Incremental (online) locator: the same IEKF as :func:`~forktrack.estimation.locator.run_locator`,
one batch at a time, for live use (the ROS node, :mod:`forktrack.ros.node`).

The caller feeds batches in time order (stamp, then sensor code: UWB 0, IMU 1, flow 2 on equal
stamps — the order of :func:`forktrack.streams.merge_batches`):

* :meth:`OnlineLocator.add_cycle` — one UWB cycle (the ranges sharing ``seq``), stamped with its
  last range [s]; ranges [m] (bias-corrected with the profile given to the locator, if any);
* :meth:`OnlineLocator.add_imu` — body-frame specific force a_bx, a_by [m/s²], IMU yaw [rad],
  gyro z [rad/s];
* :meth:`OnlineLocator.add_flow` — the PX4Flow fields (integrated flow [rad], distance [m],
  integration time [s], quality 0…255).

The maths is not duplicated: prediction is :func:`~forktrack.estimation.motion.predict_inplace`
and the update :func:`~forktrack.estimation.iekf.iekf_kernel` — the numba cores behind
:func:`~forktrack.estimation.motion.predict` and :func:`~forktrack.estimation.iekf.iekf_update`,
called on preallocated arrays so that a batch allocates nothing but its ranges — and the initial
fix is :class:`~forktrack.estimation.initialise.InitWindow`. The cleaning and initialisation rules
are those of run_locator (its module docstring): invalid rows are dropped and counted; the first
window of cycles covering ≥ 3 anchors with a non-degenerate geometry initialises (the window W is
``init_window_s``, else estimated from the per-anchor rate of the rows seen so far, where
run_locator uses the whole log; θ from the last IMU row at or before that stamp when the
configuration uses the IMU); IMU rows at or before the initial stamp
only seed θ, flow rows before it are dropped. An IMU row with exactly the initial stamp arrives
after the cycle (code order), so it *revises* the initial fix (:data:`Step.REVISED`), as
run_locator uses it for θ. A batch older than the filter's time is refused (:data:`Step.LATE`).

:func:`run_online` feeds whole streams through an OnlineLocator; on the same inputs it gives
run_locator's estimates (tests/test_online.py).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from forktrack.errors import DataError
from forktrack.estimation.iekf import iekf_kernel, make_work
from forktrack.estimation.initialise import InitWindow, initial_state
from forktrack.estimation.locator import SENSOR_CONFIGS, Estimate, LocatorConfig, _sensors
from forktrack.estimation.motion import N_STATE, StateIndex, predict_inplace
from forktrack.estimation.observations import ObsKind
from forktrack.streams import Anchors, FlowStream, ImuStream, RangeStream, batch_bounds, merge_batches


class Step(IntEnum):
    """What one ``add_*`` call did."""

    SKIPPED = 0  #: nothing (not initialised yet, invalid row, sensor not in the configuration)
    INIT = 1  #: the initial fix was made
    UPDATE = 2  #: predict + IEKF update; a new posterior
    REVISED = 3  #: an IMU row at the initial stamp set θ of the initial fix
    LATE = 4  #: the batch is older than the filter's time: refused


class OnlineLocator:
    """The locator's IEKF as a state machine; state ``x`` (8,) and ``P`` (8, 8) by StateIndex, world
    frame, at time ``t`` [s] (the last batch's stamp). ``profile`` (a ChannelProfile) turns on the
    paper's range-bias correction (:func:`forktrack.campaign.correct_range_bias`)."""

    def __init__(
        self,
        anchors: Anchors,
        config_name: str,
        cfg: LocatorConfig | None = None,
        *,
        profile=None,
        init_window_s: float | None = None,
    ) -> None:
        self.cfg = cfg or LocatorConfig()
        self.init_window_s = init_window_s
        self.init_info = None  #: InitInfo of the initial fix
        if config_name not in SENSOR_CONFIGS:
            _sensors(config_name, None, None)  # raises the locator's "unknown configuration" error
        self.config_name = config_name
        self.sensors = SENSOR_CONFIGS[config_name]
        self.profile = profile
        c = self.cfg
        self._imu_var = (
            np.array([c.imu_accel_sigma_mps2] * 2 + [c.imu_yaw_sigma_rad, c.imu_gyro_sigma_radps]) ** 2
        )
        self._flow_var = np.array([c.flow_velocity_sigma_mps] * 2 + [c.flow_yaw_rate_sigma_radps]) ** 2
        self._lever = np.asarray(c.flow_lever_arm_m, float)
        self._q_lin, self._q_ang = c.jerk_sigma**2, c.yaw_accel_density
        self._y = np.zeros(4)
        self._lin = np.zeros((1, N_STATE))
        self._no_rows = np.zeros(1, np.int64)
        self.x = np.zeros(N_STATE)
        self.P = np.zeros((N_STATE, N_STATE))
        self._xo = np.zeros(N_STATE)
        self._Po = np.zeros((N_STATE, N_STATE))
        self.t = -np.inf
        self.initialised = False
        self.last = (0, False, np.nan)  #: (iterations, converged, nis) of the last update
        self._t0 = np.nan
        self._fresh = False  # no batch processed since the initial fix
        self._prior_imu_yaw = np.nan
        self.counts: dict[str, int] = dict.fromkeys(
            (
                "ranges_total",
                "ranges_invalid",
                "ranges_unknown_anchor",
                "uwb_cycles",
                "uwb_cycles_empty",
                "init_rejected",
                "uwb_cycles_before_init",
                "imu_rows",
                "imu_rows_invalid",
                "imu_before_init",
                "flow_rows",
                "flow_low_quality",
                "flow_rows_invalid",
                "flow_before_init",
                "updates_uwb",
                "updates_imu",
                "updates_flow",
                "not_converged",
                "update_failed",
                "late",
            ),
            0,
        )
        self.set_anchors(anchors)

    # --- anchors ------------------------------------------------------------------------------------
    def set_anchors(self, anchors: Anchors) -> None:
        """Replace the anchor table (ids, positions [m], world frame); keeps the filter state."""
        ids = np.asarray(anchors.anchor_id, np.int64)
        if np.unique(ids).shape[0] != ids.shape[0]:
            raise DataError("duplicate anchor ids", field="anchor_id")
        order = np.argsort(ids, kind="stable")
        self._ids_sorted, self._order = ids[order], order
        self._xyz = np.ascontiguousarray(anchors.positions(), float)
        if getattr(self, "_init", None) is None:
            self._init = InitWindow(self._xyz, self.cfg.tag_z_m, self.init_window_s)
        else:
            self._init.set_anchors(self._xyz)
        self._ensure_work(max(4, ids.shape[0]))

    def _ensure_work(self, m: int) -> None:
        if getattr(self, "_max_m", 0) < m:
            self._max_m = m
            self._work = make_work(m)
            self._nu = np.zeros(m)

    def _anchor_rows(self, anchor_id: np.ndarray) -> np.ndarray:
        """Anchor-table row of each id (−1 where unknown)."""
        n = self._ids_sorted.shape[0]
        if n == 0:
            return np.full(anchor_id.shape[0], -1, np.int64)
        pos = np.clip(np.searchsorted(self._ids_sorted, anchor_id), 0, n - 1)
        return np.where(self._ids_sorted[pos] == anchor_id, self._order[pos], -1).astype(np.int64)

    # --- batches ------------------------------------------------------------------------------------
    def _admit(self, t: float) -> bool:
        if t < self.t:
            self.counts["late"] += 1
            return False
        return True

    def _predict_to(self, t: float) -> None:
        dt = t - self.t
        if dt > 0.0:
            predict_inplace(self.x, self.P, dt, self._q_lin, self._q_ang)
            self.t = t

    def _update(self, y, r_var, m, kind, rows, flow_dt) -> Step:
        res = iekf_kernel(
            self.x,
            self.P,
            y,
            r_var,
            m,
            kind,
            self._xyz,
            rows,
            self.cfg.tag_z_m,
            self._lever,
            flow_dt,
            self._lin,
            self.cfg.max_iter,
            self.cfg.tol,
            self._xo,
            self._Po,
            self._nu,
            self._work,
        )
        self.x[:] = self._xo
        self.P[:, :] = self._Po
        self.last = (int(res[0]), bool(res[1]), float(res[2]))
        self.counts[("updates_uwb", "updates_imu", "updates_flow")[kind]] += 1
        self.counts["not_converged"] += not res[1]
        self.counts["update_failed"] += res[0] == 0
        self._fresh = False
        return Step.UPDATE

    def add_cycle(
        self, t: float, anchor_id: np.ndarray, range_m: np.ndarray, sigma_m: np.ndarray | float | None = None
    ) -> Step:
        """One UWB cycle at stamp ``t`` [s]: anchor ids and ranges [m] (raw; corrected here with the
        profile), σ [m] per range or scalar (default ``cfg.range_sigma_m``)."""
        anchor_id = np.asarray(anchor_id, np.int64)
        r = np.asarray(range_m, float)
        self.counts["ranges_total"] += r.shape[0]
        self.counts["uwb_cycles"] += 1
        if not self._admit(t):
            return Step.LATE
        if self.profile is not None and r.shape[0]:
            r = _corrected(r, anchor_id, self.profile)
        rows = self._anchor_rows(anchor_id)
        unknown = rows < 0
        self.counts["ranges_unknown_anchor"] += int(np.count_nonzero(unknown))
        if self.cfg.unknown_anchor == "error" and unknown.any():
            raise DataError(
                f"range refers to unknown anchor id {int(anchor_id[unknown][0])}", field="anchor_id"
            )
        good = np.isfinite(r) & (r > 0)
        self.counts["ranges_invalid"] += int(np.count_nonzero(~good))
        keep = good & ~unknown
        m = int(np.count_nonzero(keep))
        if m == 0:
            self.counts["uwb_cycles_empty"] += 1
            return Step.SKIPPED
        sigma = np.broadcast_to(
            np.asarray(self.cfg.range_sigma_m if sigma_m is None else sigma_m, float), r.shape
        )
        if not np.all(sigma[keep] > 0):
            raise DataError("range sigma must be > 0 for every used range", field="range_sigma_m")
        rows, r, var = np.ascontiguousarray(rows[keep]), np.ascontiguousarray(r[keep]), sigma[keep] ** 2
        if not self.initialised:
            return self._initialise(t, rows, r, var)
        self._ensure_work(m)
        self._predict_to(t)
        return self._update(r, var, m, int(ObsKind.RANGE), rows, 1.0)

    def _initialise(self, t, rows, r, var) -> Step:
        self.counts["uwb_cycles_before_init"] += 1
        fix = self._init.add(t, rows, r, var, np.zeros(rows.shape[0], np.int64))
        self.counts["init_rejected"] = self._init.rejected
        if fix is None:
            return Step.SKIPPED
        self.counts["uwb_cycles_before_init"] -= 1
        x0, P0 = initial_state(fix, self.cfg, self._prior_imu_yaw)
        self.x[:], self.P[:, :] = x0, P0
        self.init_info = fix.info
        self.t = self._t0 = float(t)
        self.initialised = self._fresh = True
        return Step.INIT

    def _seed_yaw(self, yaw: float) -> None:
        self.x[StateIndex.THETA] = yaw
        self.P[StateIndex.THETA, StateIndex.THETA] = self.cfg.imu_yaw_sigma_rad**2

    def add_imu(self, t: float, ax_mps2: float, ay_mps2: float, yaw_rad: float, wz_radps: float) -> Step:
        """One IMU row at stamp ``t`` [s] (body frame: specific force x/y, yaw, gyro z)."""
        if "imu" not in self.sensors:
            return Step.SKIPPED
        self.counts["imu_rows"] += 1
        y = self._y
        y[0], y[1], y[2], y[3] = ax_mps2, ay_mps2, yaw_rad, wz_radps
        if not (np.isfinite(t) and np.isfinite(y).all()):
            self.counts["imu_rows_invalid"] += 1
            return Step.SKIPPED
        if not self.initialised or (self._fresh and t == self._t0):
            self.counts["imu_before_init"] += 1
            if not self.initialised:
                self._prior_imu_yaw = float(yaw_rad)
                return Step.SKIPPED
            self._seed_yaw(float(yaw_rad))
            return Step.REVISED
        if not self._admit(t):
            return Step.LATE
        self._predict_to(t)
        return self._update(y, self._imu_var, 4, int(ObsKind.IMU), self._no_rows, 1.0)

    def add_flow(
        self,
        t: float,
        integrated_x_rad: float,
        integrated_y_rad: float,
        integrated_zgyro_rad: float,
        distance_m: float,
        integration_time_s: float,
        quality: int,
    ) -> Step:
        """One PX4Flow row at stamp ``t`` [s] (end of its integration interval); u from the PX4
        fields as :func:`~forktrack.estimation.observations.flow_from_px4`."""
        if "flow" not in self.sensors:
            return Step.SKIPPED
        self.counts["flow_rows"] += 1
        if quality < self.cfg.flow_min_quality:
            self.counts["flow_low_quality"] += 1
            return Step.SKIPPED
        dt, h = float(integration_time_s), float(distance_m)
        y = self._y
        if dt > 0 and h > 0:
            y[0], y[1], y[2] = (
                integrated_y_rad * h / dt,
                -integrated_x_rad * h / dt,
                integrated_zgyro_rad / dt,
            )
        if not (dt > 0 and h > 0 and np.isfinite(y[:3]).all()):
            self.counts["flow_rows_invalid"] += 1
            return Step.SKIPPED
        if not self.initialised:
            self.counts["flow_before_init"] += 1
            return Step.SKIPPED
        if not self._admit(t):
            return Step.LATE
        self._predict_to(t)
        return self._update(y, self._flow_var, 3, int(ObsKind.FLOW), self._no_rows, dt)

    def reset(self) -> None:
        """Forget the state (e.g. after ROS time jumped back); anchors and counters stay."""
        self.initialised, self._fresh, self.t = False, False, -np.inf
        self._prior_imu_yaw = np.nan
        self._init = InitWindow(self._xyz, self.cfg.tag_z_m, self.init_window_s)


def _corrected(r: np.ndarray, anchor_id: np.ndarray, profile) -> np.ndarray:
    from forktrack.campaign import correct_range_bias

    z = np.zeros(r.shape[0])
    rs = RangeStream(
        t_s=z,
        anchor_id=anchor_id,
        range_m=r,
        rss_dbm=z,
        seq=z.astype(np.int64),
        link_class=z.astype(np.int64),
    )
    return correct_range_bias(rs, profile).range_m


def run_online(
    anchors: Anchors,
    ranges: RangeStream,
    imu: ImuStream | None,
    flow: FlowStream | None,
    config_name: str,
    cfg: LocatorConfig | None = None,
    *,
    profile=None,
    init_window_s: float | None = None,
) -> Estimate:
    """Feed whole streams batch by batch through an :class:`OnlineLocator`, in run_locator's order;
    returns one row per INIT/UPDATE (a REVISED step rewrites the initial row)."""
    _sensors(config_name, imu, flow)
    imu = imu if "imu" in SENSOR_CONFIGS[config_name] else None
    flow = flow if "flow" in SENSOR_CONFIGS[config_name] else None
    loc = OnlineLocator(anchors, config_name, cfg, profile=profile, init_window_s=init_window_s)
    bounds = batch_bounds(ranges.t_s, ranges.seq)
    batch_t = ranges.t_s[bounds[1:] - 1] if len(ranges) else np.zeros(0)
    times = {
        0: batch_t,
        1: imu.t_s if imu is not None else np.zeros(0),
        2: flow.t_s if flow is not None else np.zeros(0),
    }
    codes, idx = merge_batches(times)
    rows: list[tuple] = []
    for c, b in zip(codes.tolist(), idx.tolist(), strict=True):
        t = float(times[c][b])
        if c == 0:
            s = slice(bounds[b], bounds[b + 1])
            step = loc.add_cycle(t, ranges.anchor_id[s], ranges.range_m[s])
        elif c == 1:
            step = loc.add_imu(t, imu.ax_mps2[b], imu.ay_mps2[b], imu.yaw_rad[b], imu.wz_radps[b])
        else:
            step = loc.add_flow(
                t,
                flow.integrated_x_rad[b],
                flow.integrated_y_rad[b],
                flow.integrated_zgyro_rad[b],
                flow.distance_m[b],
                flow.integration_time_s[b],
                int(flow.quality[b]),
            )
        if step in (Step.INIT, Step.UPDATE, Step.REVISED):
            kind = c if step == Step.UPDATE else 0
            it, conv, nis = loc.last if step == Step.UPDATE else (0, True, np.nan)
            row = (loc.t, loc.x.copy(), loc.P[0, 0], loc.P[0, 1], loc.P[1, 1], kind, it, conv, nis)
            if step == Step.REVISED:
                rows[-1] = row
            else:
                rows.append(row)
    return _estimate(rows, loc.counts)


def _estimate(rows: list[tuple], counts: dict[str, int]) -> Estimate:
    n = len(rows)
    state = np.array([r[1] for r in rows]).reshape(n, N_STATE)
    col = [
        np.array([r[k] for r in rows], dtype=d)
        for k, d in (
            (0, float),
            (2, float),
            (3, float),
            (4, float),
            (5, np.int64),
            (6, np.int64),
            (7, bool),
            (8, float),
        )
    ]
    t, cxx, cxy, cyy, code, it, conv, nis = col
    return Estimate(
        t,
        state[:, 0].copy(),
        state[:, 1].copy(),
        state[:, 6].copy(),
        cxx,
        cxy,
        cyy,
        code,
        it,
        conv,
        nis,
        state,
        dict(counts),
    )
