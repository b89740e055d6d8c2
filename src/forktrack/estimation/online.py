"""Incremental (online) locator: the same IEKF as :func:`~forktrack.estimation.locator.run_locator`,
one batch at a time, for live use (the ROS node, :mod:`forktrack.ros.node`).

The caller feeds batches in time order (stamp, then model code: UWB 0, IMU 1, flow 2, odometry 4
on equal stamps — the order of :func:`forktrack.streams.merge_batches`):

* :meth:`OnlineLocator.add_cycle` — one UWB cycle (the ranges sharing ``seq``, or one range of an
  asynchronous tag), stamped with its last range [s]; ranges [m] (bias-corrected with the profile
  given to the locator, if any); optional per-range NLOS evidence for the classifier strategies;
* :meth:`OnlineLocator.add_imu` — body-frame specific force a_bx, a_by [m/s²], IMU yaw [rad],
  gyro z [rad/s];
* :meth:`OnlineLocator.add_flow` — the PX4Flow fields (integrated flow [rad], distance [m],
  integration time [s], quality 0…255);
* :meth:`OnlineLocator.add_odom` — forward speed [m/s] and yaw rate [rad/s], either may be NaN;
* :meth:`OnlineLocator.add_measurement` — one event of any registered sensor (y, variances, aux).

The maths is not duplicated: every event goes through
:func:`~forktrack.estimation.step.single_event_step`, the compiled step of run_locator's loop
(predict, update with the event's model, robust policy for ranges: every configuration, robust
ones included, runs live), and the initial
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
from forktrack.estimation.anchor_offsets import per_range_strategy, range_levels, start_offsets
from forktrack.estimation.augmented import with_imu_bias
from forktrack.estimation.config import LocatorConfig, parse_config
from forktrack.estimation.initialise import InitWindow, initial_state
from forktrack.estimation.locator import (
    Estimate,
    consts_table,
    filter_settings,
    model_geometry,
    sensor_streams,
    with_range_bias,
)
from forktrack.estimation.models import ObsKind, flow_from_px4, registry
from forktrack.estimation.models.flow_quality import FlowOutlierScreen, flow_velocity_variance
from forktrack.estimation.models.odom import odom_rows
from forktrack.estimation.motion import IMU_YAW_ERROR, N_STATE, RANGE_BIAS, StateIndex, StateLayout
from forktrack.estimation.robust import RangeStatus, robust_params
from forktrack.estimation.step import (
    FilterState,
    MeasTable,
    kernel_columns,
    make_step_buffers,
    single_event_step,
)
from forktrack.streams import (
    Anchors,
    FlowStream,
    ImuStream,
    OdomStream,
    RangeStream,
    batch_bounds,
    merge_batches,
)

COUNT_KEYS = (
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
    "flow_outliers",
    "flow_before_init",
    "flow_clamped",
    "updates_uwb",
    "updates_imu",
    "updates_flow",
    "not_converged",
    "update_failed",
    "late",
)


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
    paper's range-bias correction (:func:`forktrack.campaign.correct_range_bias`). Any
    configuration of :func:`~forktrack.estimation.config.parse_config` works, robust ones included
    (``last_status`` / ``last_weight``: the robust diagnostics of the last UWB cycle).
    ``estimate_range_bias`` adds the common range offset b as a 9th state (x[8], as run_locator)."""

    def __init__(
        self,
        anchors: Anchors,
        config_name: str,
        cfg: LocatorConfig | None = None,
        *,
        profile=None,
        init_window_s: float | None = None,
        estimate_range_bias: bool = False,
    ) -> None:
        self.cfg = c = cfg or LocatorConfig()
        self.sensors, self.strategy = parse_config(config_name)
        self.config_name = config_name
        self.profile = profile
        self.init_window_s = init_window_s
        self.init_info = None  #: InitInfo of the initial fix
        #: the optional states (motion.StateLayout): range offset, IMU-bias block (cfg.estimate_imu_bias)
        imu_bias = bool(c.estimate_imu_bias and "imu" in self.sensors)
        n_offsets = len(anchors) if c.estimate_anchor_offsets else 0
        if c.estimate_anchor_offsets:
            self.strategy = per_range_strategy(self.strategy)
            if not n_offsets:
                raise DataError("needs the anchors when the locator is made (one state each)",
                                field="estimate_anchor_offsets")  # fmt: skip
        self.layout = StateLayout(bool(estimate_range_bias), imu_bias, n_offsets)
        self._offsets = None  # the anchor-offset block's record, from the initial fix on
        #: the IMU's columns lie before the anchor-offset block (locator.prepare_run)
        self._imu_n = StateLayout(bool(estimate_range_bias), imu_bias).n
        self._fs = filter_settings(c, self.layout)
        n = self.layout.n
        names = [s for s in registry.sensor_names() if s in self.sensors]
        self._consts = consts_table(model_geometry(c, self.sensors), names, self.layout)
        self._imu_var = (
            np.array([c.imu_accel_sigma_mps2] * 2 + [c.imu_yaw_sigma_rad, c.imu_gyro_sigma_radps]) ** 2
        )
        self._flow_screen = FlowOutlierScreen(c)
        self._st = FilterState(np.zeros(n), np.zeros((n, n)), np.array([-np.inf]), np.zeros(1, np.int64))
        self.initialised = False
        self.last = (0, False, np.nan)  #: (iterations, converged, nis) of the last update
        self.last_status = np.zeros(0, np.int64)
        self.last_weight = np.zeros(0)
        self._t0 = np.nan
        self._fresh = False  # no batch processed since the initial fix
        self._prior_imu_yaw = np.nan
        self.counts: dict[str, int] = dict.fromkeys(COUNT_KEYS, 0)
        for s in self.sensors - {"uwb", "imu", "flow"}:
            self.counts.update(
                {f"{s}_rows": 0, f"{s}_rows_invalid": 0, f"{s}_before_init": 0, f"updates_{s}": 0}
            )
        self._init = None
        self.set_anchors(anchors)

    # --- state ----------------------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        return self._st.x

    @property
    def P(self) -> np.ndarray:
        return self._st.P

    @property
    def t(self) -> float:
        return float(self._st.t[0])

    # --- anchors ------------------------------------------------------------------------------------
    def set_anchors(self, anchors: Anchors) -> None:
        """Replace the anchor table (ids, positions [m], world frame); keeps the filter state."""
        ids = np.asarray(anchors.anchor_id)
        if np.unique(ids).shape[0] != ids.shape[0]:
            raise DataError("duplicate anchor ids", field="anchor_id")
        if self.layout.anchor_offsets:  # one state per anchor, in the first list's order
            first = getattr(self, "_offset_ids", None)
            if first is not None and not np.array_equal(ids, first):
                reason = (f"the anchor list changed ({first.shape[0]} → {ids.shape[0]} anchors, or "
                          "other ids or order): the anchor offsets are one state per anchor of the "
                          "first list")  # fmt: skip
                raise DataError(reason, field="anchor_id")
            self._offset_ids = ids.copy()
        order = np.argsort(ids, kind="stable")
        self._ids_sorted, self._order = ids[order], order
        self._xyz = np.ascontiguousarray(anchors.positions(), float).reshape(-1, 3)
        if self._init is None:
            self._init = InitWindow(self._xyz, self.cfg.tag_z_m, self.init_window_s)
        else:
            self._init.set_anchors(self._xyz)
        self._ensure_buffers(max(4, ids.shape[0]))

    def _ensure_buffers(self, m: int) -> None:
        if getattr(self, "_max_m", 0) < m:
            self._max_m = m
            self._buf = make_step_buffers(m, 3, self._st.x.shape[0])

    def _anchor_rows(self, anchor_id: np.ndarray) -> np.ndarray:
        """Anchor-table row of each id (−1 where unknown)."""
        n = self._ids_sorted.shape[0]
        if n == 0:
            return np.full(anchor_id.shape[0], -1, np.int64)
        pos = np.clip(np.searchsorted(self._ids_sorted, anchor_id), 0, n - 1)
        return np.where(self._ids_sorted[pos] == anchor_id, self._order[pos], -1).astype(np.int64)

    # --- events -------------------------------------------------------------------------------------
    def _admit(self, t: float) -> bool:
        if t < self.t:
            self.counts["late"] += 1
            return False
        return True

    def _update(self, name: str, t: float, y, var, aux, p_soft=None, p_hard=None) -> Step:
        m = y.shape[0]
        self._ensure_buffers(m)
        z = np.zeros(m)
        aux = np.ascontiguousarray(np.asarray(aux, float).reshape(m, -1))
        tab = MeasTable(
            np.ascontiguousarray(y, float),
            np.ascontiguousarray(var, float),
            aux,
            z if p_soft is None else p_soft,
            z if p_hard is None else p_hard,
            np.zeros(m, np.int64),
            np.ones(m),
        )
        code = registry.model_code(registry.sensor(name).model)
        rp = robust_params(self.strategy, self.cfg.robust, p_soft is not None)
        cols = kernel_columns(self._consts, self._st.x.shape[0], self._imu_n)
        table, fs, st, buf = registry.model_table(), self._fs, self._st, self._buf
        off = self._offsets
        res = single_event_step(table, self._consts, code, float(t), 0, m, tab, fs, st, rp, buf, cols, off)
        if name == "uwb":
            self.last_status, self.last_weight = tab.status.copy(), tab.weight.copy()
        self.last = (int(res[0]), bool(res[1]), float(res[2]))
        self.counts[f"updates_{name}"] += 1
        self.counts["not_converged"] += not res[1]
        uwb_all_rejected = name == "uwb" and res[0] == 0 and res[3] > 0 and self.strategy is not None
        self.counts["update_failed"] += res[0] == 0 and not uwb_all_rejected
        self._fresh = False
        return Step.UPDATE

    def add_cycle(
        self,
        t: float,
        anchor_id: np.ndarray,
        range_m: np.ndarray,
        sigma_m: np.ndarray | float | None = None,
        *,
        p_soft: np.ndarray | None = None,
        p_hard: np.ndarray | None = None,
    ) -> Step:
        """One UWB cycle at stamp ``t`` [s]: anchor ids and ranges [m] (raw; corrected here with the
        profile), σ [m] per range or scalar (default ``cfg.range_sigma_m``); ``p_soft``, ``p_hard``
        per range: NLOS evidence (required by the ``cls``/``oracle`` strategies)."""
        anchor_id = np.asarray(anchor_id)
        r = np.asarray(range_m, float)
        self.counts["ranges_total"] += r.shape[0]
        self.counts["uwb_cycles"] += 1
        if not self._admit(t):
            return Step.LATE
        if self.strategy is not None and self.strategy.evidence_required and p_soft is None:
            raise DataError(
                f"configuration {self.config_name!r} needs per-range NLOS evidence", field="evidence"
            )
        if self.profile is not None and r.shape[0]:
            r = _corrected(r, anchor_id, self.profile)
        rows = self._anchor_rows(anchor_id)
        unknown = rows < 0
        self.counts["ranges_unknown_anchor"] += int(np.count_nonzero(unknown))
        if self.cfg.unknown_anchor == "error" and unknown.any():
            raise DataError(f"range refers to unknown anchor id {anchor_id[unknown][0]}", field="anchor_id")
        good = np.isfinite(r) & (r > 0)
        self.counts["ranges_invalid"] += int(np.count_nonzero(~good))
        keep = good & ~unknown
        if not keep.any():
            self.counts["uwb_cycles_empty"] += 1
            return Step.SKIPPED
        sigma_default, fix_extra_var = range_levels(self.cfg)  # (the anchor offsets change both)
        sigma = np.broadcast_to(np.asarray(sigma_default if sigma_m is None else sigma_m, float), r.shape)
        if not np.all(sigma[keep] > 0):
            raise DataError("range sigma must be > 0 for every used range", field="range_sigma_m")
        rows, r, var = np.ascontiguousarray(rows[keep]), np.ascontiguousarray(r[keep]), sigma[keep] ** 2
        if not self.initialised:
            return self._initialise(t, rows, r, var + fix_extra_var)
        use_cls = self.strategy is not None and self.strategy.classifier and p_soft is not None
        ev = (
            (
                np.ascontiguousarray(np.asarray(p_soft, float)[keep]),
                np.ascontiguousarray(np.asarray(p_hard, float)[keep]),
            )
            if use_cls
            else (None, None)
        )
        aux = self._xyz[rows]
        if self.layout.anchor_offsets:  # aux column 3: the anchor's slot (its offset state)
            aux = np.column_stack([aux, rows])
        return self._update("uwb", t, r, var, aux, *ev)

    def _initialise(self, t, rows, r, var) -> Step:
        self.counts["uwb_cycles_before_init"] += 1
        fix = self._init.add(t, rows, r, var, np.zeros(rows.shape[0], np.int64))
        self.counts["init_rejected"] = self._init.rejected
        if fix is None:
            return Step.SKIPPED
        self.counts["uwb_cycles_before_init"] -= 1
        x0, P0 = initial_state(fix, self.cfg, self._prior_imu_yaw)
        if self.layout.range_bias:
            x0, P0 = with_range_bias(x0, P0, self.cfg.range_bias_sigma_m)
        x0, P0 = with_imu_bias(x0, P0, self.cfg, self.layout, bool(np.isfinite(self._prior_imu_yaw)))
        if self.layout.anchor_offsets:
            x0, P0, self._offsets = start_offsets(x0, P0, self.layout, self.cfg)
        self._st.x[:], self._st.P[:, :] = x0, P0
        self._st.t[0] = self._t0 = float(t)
        self._st.bad_streak[0] = 0
        self.init_info = fix.info
        self.initialised = self._fresh = True
        self.last_status = np.full(rows.shape[0], int(RangeStatus.INIT), np.int64)
        return Step.INIT

    def _seed_yaw(self, yaw: float) -> None:
        th = StateIndex.THETA
        self._st.x[th] = yaw
        self._st.P[th, th] = self.cfg.imu_yaw_sigma_rad**2
        if self.layout.imu_bias:  # θ₀ = ψ₀ − δψ (forktrack.estimation.augmented)
            e = self.layout.imu_base + IMU_YAW_ERROR
            self._st.P[th, th] += self._st.P[e, e]
            self._st.P[th, e] = self._st.P[e, th] = -self._st.P[e, e]

    def add_imu(self, t: float, ax_mps2: float, ay_mps2: float, yaw_rad: float, wz_radps: float) -> Step:
        """One IMU row at stamp ``t`` [s] (body frame: specific force x/y, yaw, gyro z)."""
        if "imu" not in self.sensors:
            return Step.SKIPPED
        self.counts["imu_rows"] += 1
        y = np.array([ax_mps2, ay_mps2, yaw_rad, wz_radps], float)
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
        return self._update("imu", t, y, self._imu_var, np.zeros((4, 1)))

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
        fields as :func:`~forktrack.estimation.models.flow_from_px4`. It is processed at its
        mid-interval stamp t − Δt/2 (models/flow.py); a row whose mid-interval stamp the filter has
        already passed (a live feed: IMU rows after t − Δt/2 came first) is processed at the
        filter's time instead and counted in ``flow_clamped`` (:func:`run_online` feeds in
        mid-interval order, as run_locator processes, and never clamps)."""
        if "flow" not in self.sensors:
            return Step.SKIPPED
        self.counts["flow_rows"] += 1
        if quality < self.cfg.flow_min_quality:
            self.counts["flow_low_quality"] += 1
            return Step.SKIPPED
        dt, h = float(integration_time_s), float(distance_m)
        y = np.full(3, np.nan)
        if dt > 0 and h > 0:
            y = flow_from_px4(integrated_x_rad, integrated_y_rad, integrated_zgyro_rad, h, dt).reshape(3)
        if not (dt > 0 and h > 0 and np.isfinite(y).all()):
            self.counts["flow_rows_invalid"] += 1
            return Step.SKIPPED
        t_mid = t - 0.5 * dt
        var_u = flow_velocity_variance(
            np.array([quality]), np.array([h]), np.array([dt]), self.cfg, y[None, :2]
        )[0]
        if not self._flow_screen.accept(t_mid, y[:2], var_u.max()):
            self.counts["flow_outliers"] += 1
            return Step.SKIPPED
        var = np.array([var_u[0], var_u[1], self.cfg.flow_yaw_rate_sigma_radps**2])
        if self.initialised and t_mid < self.t <= t:
            self.counts["flow_clamped"] += 1
            t_mid = self.t
        return self._after_init("flow", t_mid, y, var, np.full((3, 1), dt))

    def add_odom(self, t: float, speed_mps: float, yaw_rate_radps: float) -> Step:
        """One odometry row at stamp ``t`` [s]: forward speed [m/s] and yaw rate [rad/s], either NaN."""
        if "odom" not in self.sensors:
            return Step.SKIPPED
        self.counts["odom_rows"] += 1
        c = self.cfg
        rows, dropped = odom_rows(
            np.array([t], float),
            np.array([speed_mps], float),
            np.array([yaw_rate_radps], float),
            c.odom_speed_sigma_mps**2,
            c.odom_yaw_rate_sigma_radps**2,
        )
        if dropped:
            self.counts["odom_rows_invalid"] += 1
            return Step.SKIPPED
        return self._after_init("odom", t, rows.y, rows.var, rows.aux)

    def add_measurement(self, sensor: str, t: float, y, var, aux) -> Step:
        """One event of any registered sensor of the configuration: components y, variances, aux
        rows (its model's layout), already cleaned."""
        if sensor not in self.sensors or sensor == "uwb":
            return Step.SKIPPED
        return self._after_init(sensor, t, np.asarray(y, float), np.asarray(var, float), aux)

    def _after_init(self, name: str, t: float, y, var, aux) -> Step:
        if not self.initialised:
            self.counts[f"{name}_before_init"] += 1
            return Step.SKIPPED
        if not self._admit(t):
            return Step.LATE
        return self._update(name, t, y, var, aux)

    def reset(self) -> None:
        """Forget the state (e.g. after ROS time jumped back); anchors and counters stay."""
        self.initialised, self._fresh = False, False
        self._st.t[0] = -np.inf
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
    odom: OdomStream | None = None,
    evidence=None,
    estimate_range_bias: bool = False,
) -> Estimate:
    """Feed whole streams batch by batch through an :class:`OnlineLocator`, in run_locator's order;
    returns one row per INIT/UPDATE (a REVISED step rewrites the initial row)."""
    sensors, _ = parse_config(config_name)
    streams = sensor_streams(imu, flow, odom)
    for s in sensors - {"uwb"}:
        if streams.get(registry.sensor(s).stream) is None:
            raise DataError(f"configuration {config_name!r} needs a {s} stream", field=s)
    loc = OnlineLocator(
        anchors, config_name, cfg, profile=profile, init_window_s=init_window_s,
        estimate_range_bias=estimate_range_bias,
    )  # fmt: skip
    bounds = batch_bounds(ranges.t_s, ranges.seq)
    times = {int(ObsKind.RANGE): ranges.t_s[bounds[1:] - 1] if len(ranges) else np.zeros(0)}
    for name, code in (("imu", ObsKind.IMU), ("flow", ObsKind.FLOW), ("odom", ObsKind.ODOM)):
        if name in sensors:
            times[int(code)] = streams[name].t_s
    if "flow" in sensors:  # flow rows are processed at mid-interval (OnlineLocator.add_flow)
        times[int(ObsKind.FLOW)] = flow.t_s - 0.5 * flow.integration_time_s
    codes, idx = merge_batches(times)
    rows: list[tuple] = []
    for c, b in zip(codes.tolist(), idx.tolist(), strict=True):
        step = _feed(loc, c, b, float(times[c][b]), ranges, bounds, imu, flow, odom, evidence)
        if step in (Step.INIT, Step.UPDATE, Step.REVISED):
            kind = c if step == Step.UPDATE else 0
            it, conv, nis = loc.last if step == Step.UPDATE else (0, True, np.nan)
            row = (
                loc.t,
                loc.x.copy(),
                loc.P[0, 0],
                loc.P[0, 1],
                loc.P[1, 1],
                kind,
                it,
                conv,
                nis,
                loc.P[RANGE_BIAS, RANGE_BIAS] if loc.layout.range_bias else np.nan,
            )
            if step == Step.REVISED:
                rows[-1] = row
            else:
                rows.append(row)
    return _estimate(rows, loc.counts, loc.layout)


def _feed(loc: OnlineLocator, c: int, b: int, t: float, ranges, bounds, imu, flow, odom, evidence) -> Step:
    if c == ObsKind.RANGE:
        s = slice(bounds[b], bounds[b + 1])
        if evidence is not None:
            return loc.add_cycle(
                t,
                ranges.anchor_id[s],
                ranges.range_m[s],
                p_soft=evidence.p_soft[s],
                p_hard=evidence.p_hard[s],
            )
        return loc.add_cycle(t, ranges.anchor_id[s], ranges.range_m[s])
    if c == ObsKind.IMU:
        return loc.add_imu(t, imu.ax_mps2[b], imu.ay_mps2[b], imu.yaw_rad[b], imu.wz_radps[b])
    if c == ObsKind.FLOW:
        return loc.add_flow(
            float(flow.t_s[b]),
            flow.integrated_x_rad[b],
            flow.integrated_y_rad[b],
            flow.integrated_zgyro_rad[b],
            flow.distance_m[b],
            flow.integration_time_s[b],
            int(flow.quality[b]),
        )
    return loc.add_odom(t, odom.speed_mps[b], odom.yaw_rate_radps[b])


def _estimate(rows: list[tuple], counts: dict[str, int], layout: StateLayout) -> Estimate:
    n = len(rows)
    state = np.array([r[1] for r in rows]).reshape(n, -1) if n else np.zeros((0, N_STATE))
    kinds = (
        (0, float),
        (2, float),
        (3, float),
        (4, float),
        (5, np.int64),
        (6, np.int64),
        (7, bool),
        (8, float),
    )
    t, cxx, cxy, cyy, code, it, conv, nis = (np.array([r[k] for r in rows], dtype=d) for k, d in kinds)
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
        range_bias_m=state[:, RANGE_BIAS].copy() if layout.range_bias else None,
        range_bias_sigma_m=np.sqrt(np.array([r[9] for r in rows], float)) if layout.range_bias else None,
        layout=layout,
    )
