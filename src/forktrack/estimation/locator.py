"""The locator: event-driven IEKF over UWB, IMU and optical-flow streams (paper §4.2).

Processing (docs/fidelity.md lists every deliberate difference from the paper and the original
code):

1. the streams are cleaned in Python — ranges that are NaN/inf/≤ 0 or name an unknown anchor,
   IMU rows with non-finite values and flow rows with quality < ``flow_min_quality`` (or a
   non-positive Δt/height) are dropped and counted;
2. each sensor's rows are grouped into batches — a UWB cycle (rows sharing ``seq``) is one batch,
   stamped with its last row; every IMU and flow row is its own batch — and the batches are merged
   in time order with :func:`forktrack.streams.merge_batches`;
3. initialisation from the first window of batches covering ≥ 3 anchors
   (:mod:`forktrack.estimation.initialise`: a simultaneous cycle alone, else the latest range per
   anchor over a window from the data's per-anchor rate): 2-D multilateration with covariance
   (JᵀR⁻¹J)⁻¹; velocity and acceleration 0 with large σ; θ = 0 with σ = π, or the last IMU yaw at
   or before the start if the configuration uses the IMU. Nothing is output before; the initial
   fix is the first row, at the window's last stamp;
4. one numba-compiled loop (:func:`_run_events`) walks the events: predict to the batch stamp
   (no prediction for equal stamps), then :func:`~forktrack.estimation.iekf.iekf_kernel` with that
   sensor's rows only. Every processed batch gives one output row.

Sensor configurations are named in :data:`SENSOR_CONFIGS` (extend the table to add one). A
configuration name may carry a robust UWB strategy, ``<sensors>+<strategy>`` (e.g. ``uwb+nlos``,
``uwb+imu+gate``; table :data:`~forktrack.estimation.robust.ROBUST_STRATEGIES`), parsed by
:func:`parse_config`; such configurations run :func:`~forktrack.estimation.robust.run_events_robust`
instead of :func:`_run_events`, which stays the plain paper filter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from forktrack.anchor_ids import as_id_array
from forktrack.errors import DataError, ForktrackError
from forktrack.estimation.iekf import iekf_kernel, make_work
from forktrack.estimation.initialise import InitInfo, InitWindow, initial_state, window_from_rate
from forktrack.estimation.motion import N_STATE, predict_inplace
from forktrack.estimation.observations import ObsKind, flow_from_px4
from forktrack.estimation.robust import (
    _IRLS_CODES,
    DOWNWEIGHT_LEVEL,
    ROBUST_STRATEGIES,
    LinkEvidence,
    RangeStatus,
    RobustConfig,
    RobustStrategy,
    combine_strategies,
    run_events_robust,
)
from forktrack.streams import Anchors, FlowStream, ImuStream, RangeStream, batch_bounds, merge_batches

#: name → sensors used. Sensors: "uwb" (ranges, eq. 4), "imu" (eq. 7), "flow" (eq. 5).
SENSOR_CONFIGS: dict[str, frozenset[str]] = {
    "uwb": frozenset({"uwb"}),
    "uwb+imu": frozenset({"uwb", "imu"}),
    "uwb+imu+flow": frozenset({"uwb", "imu", "flow"}),
}


def parse_config(name: str) -> tuple[frozenset[str], RobustStrategy | None]:
    """``<sensors>[+<strategy>[+<strategy>…]]`` → (sensors, robust strategy or None).

    The sensor part is the longest prefix found in :data:`SENSOR_CONFIGS`; the rest are tokens of
    :data:`~forktrack.estimation.robust.ROBUST_STRATEGIES`, combined (``uwb+gate+cauchy``)."""
    tokens = str(name).split("+")
    for i in range(len(tokens), 0, -1):
        head = "+".join(tokens[:i])
        if head in SENSOR_CONFIGS:
            rest = tokens[i:]
            return SENSOR_CONFIGS[head], (combine_strategies(rest) if rest else None)
    known = ", ".join(SENSOR_CONFIGS)
    raise ForktrackError(
        f"unknown sensor configuration {name!r}; known: {known}, each optionally followed by "
        f"+<strategy> ({', '.join(ROBUST_STRATEGIES)})",
        field="config",
    )


def config_names(strategies: tuple[str, ...] = tuple(ROBUST_STRATEGIES)) -> list[str]:
    """Every sensor configuration, alone and with each named robust strategy."""
    return [s if not r else f"{s}+{r}" for s in SENSOR_CONFIGS for r in ("", *strategies)]


@dataclass(frozen=True)
class LocatorConfig:
    """Noise levels and options of the locator (defaults and their reasons in docs/fidelity.md)."""

    jerk_sigma: float = 0.1  #: √ of the white-jerk spectral density [m/s^2.5]; paper's "max jolt"
    yaw_accel_density: float = 0.5  #: white angular-acceleration spectral density [rad²/s³]
    range_sigma_m: float = 0.1  #: σ of a range [m] (per-row σ may be passed to run_locator)
    tag_z_m: float = 1.5  #: UWB tag height z̄ [m]
    imu_accel_sigma_mps2: float = 0.5  #: σ of body specific force x/y [m/s²]: white 0.017 + an
    #: unestimated bias of ~0.1 (Gazebo default) that is correlated in time, hence inflated
    imu_yaw_sigma_rad: float = 0.01  #: σ of the IMU yaw output [rad]
    imu_gyro_sigma_radps: float = 2e-3  #: σ of gyro z [rad/s]
    flow_lever_arm_m: tuple[float, float] = (0.0, 1.0)  #: flow camera position, body frame [m]
    flow_velocity_sigma_mps: float = 0.02  #: σ of the flow camera's mean body velocity [m/s]
    #: (the simulated PX4Flow: 1e-3 rad · h / Δt · 255/q ≈ 0.013 m/s at h 0.5 m, 20 Hz, q 200)
    flow_yaw_rate_sigma_radps: float = 0.01  #: σ of integrated_zgyro / Δt [rad/s]
    flow_min_quality: int = 1  #: flow rows with quality below this are skipped (0 = failed)
    init_velocity_sigma_mps: float = 2.0  #: initial σ of vx, vy [m/s]
    init_accel_sigma_mps2: float = 1.0  #: initial σ of ax, ay [m/s²]
    init_yaw_rate_sigma_radps: float = 0.5  #: initial σ of ω [rad/s]
    max_iter: int = 50  #: IEKF iteration limit (paper §5)
    tol: float = 1e-4  #: IEKF stop: relative decrease of Γ (paper §5 "minimum cost goal")
    unknown_anchor: str = "error"  #: "error" (DataError) or "skip" (drop and count)
    #: parameters of the robust strategies (docs/nlos.md)
    robust: RobustConfig = field(default_factory=RobustConfig)

    def __post_init__(self) -> None:
        if self.unknown_anchor not in ("error", "skip"):
            reason = f"must be 'error' or 'skip', got {self.unknown_anchor!r}"
            raise ForktrackError(reason, field="unknown_anchor")
        for name in ("range_sigma_m", "imu_accel_sigma_mps2", "imu_yaw_sigma_rad", "imu_gyro_sigma_radps",
                     "flow_velocity_sigma_mps", "flow_yaw_rate_sigma_radps", "init_velocity_sigma_mps",
                     "init_accel_sigma_mps2", "init_yaw_rate_sigma_radps"):  # fmt: skip
            if not getattr(self, name) > 0:
                raise ForktrackError(f"must be > 0, got {getattr(self, name)}", field=name)
        if self.max_iter < 1:
            raise ForktrackError(f"must be >= 1, got {self.max_iter}", field="max_iter")


@dataclass(frozen=True)
class Estimate:
    """Locator output, one row per processed batch after initialisation (row 0: the initial fix)."""

    t_s: np.ndarray  #: batch stamp [s]
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    cov_xx: np.ndarray  #: position covariance [m²]
    cov_xy: np.ndarray
    cov_yy: np.ndarray
    sensor: np.ndarray  #: ObsKind code of the batch (0 uwb, 1 imu, 2 flow)
    iterations: np.ndarray  #: IEKF linearisations (0 for the initial fix)
    converged: np.ndarray  #: bool
    nis: np.ndarray  #: NIS at the prior linearisation (NaN for the initial fix)
    state: np.ndarray  #: full posterior state (n, 8), columns by StateIndex
    counts: dict[str, int] = field(default_factory=dict)
    #: per input range row: :class:`~forktrack.estimation.robust.RangeStatus` code
    range_status: np.ndarray | None = None
    #: per input range row: effective weight R/R_eff (1 used as is, 0 rejected, NaN not used)
    range_weight: np.ndarray | None = None
    rejected: np.ndarray | None = None  #: per output row: ranges rejected by the update
    downweighted: np.ndarray | None = None  #: per output row: ranges with weight < DOWNWEIGHT_LEVEL
    init: InitInfo | None = None  #: the window the initial fix was solved over

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def run_locator(
    anchors: Anchors,
    ranges: RangeStream,
    imu: ImuStream | None,
    flow: FlowStream | None,
    config_name: str,
    cfg: LocatorConfig | None = None,
    *,
    range_sigma_m: np.ndarray | None = None,
    evidence: LinkEvidence | None = None,
    init_window_s: float | None = None,
) -> Estimate:
    """Run the IEKF locator with the sensors (and robust strategy) of ``config_name``.

    Ranges must already be bias-corrected if wanted. ``range_sigma_m`` optionally gives a σ [m]
    per range row (e.g. a channel profile's σ(d)); otherwise ``cfg.range_sigma_m`` is used.
    ``evidence`` gives per-range-row NLOS probabilities from a classifier (rows as ``ranges``);
    strategies with the classifier block use it (``cls``/``oracle`` require it, ``nlos`` uses it
    when given). Ranges the classifier calls NLOS-soft should already be bias-corrected as such.
    ``init_window_s`` [s] overrides the initialisation window taken from the data's per-anchor
    rate (:mod:`forktrack.estimation.initialise`).
    """
    cfg = cfg or LocatorConfig()
    sensors, strategy = _sensors(config_name, imu, flow)
    if evidence is not None and len(evidence) != len(ranges):
        raise DataError(f"evidence has {len(evidence)} rows, ranges {len(ranges)}", field="evidence")
    if strategy is not None and strategy.evidence_required and evidence is None:
        raise DataError(f"configuration {config_name!r} needs per-range NLOS evidence", field="evidence")
    counts: dict[str, int] = {}
    uwb, kept = _prepare_ranges(anchors, ranges, range_sigma_m, cfg, counts)
    imu_t, imu_y = _prepare_imu(imu if "imu" in sensors else None, counts)
    flow_t, flow_y, flow_dt = _prepare_flow(flow if "flow" in sensors else None, cfg, counts)
    init = _initialise(anchors.positions(), uwb, imu_t, imu_y, cfg, counts, init_window_s)
    if init is None:
        return _empty_estimate(counts, len(ranges))
    b0, x0, P0, t0, fix = init
    batch_t, bounds, rows, rng, var, _ = uwb
    imu_keep = np.flatnonzero(imu_t > t0)
    flow_keep = np.flatnonzero(flow_t >= t0)
    counts["imu_before_init"] = int(imu_t.shape[0] - imu_keep.shape[0])
    counts["flow_before_init"] = int(flow_t.shape[0] - flow_keep.shape[0])
    codes, idx = merge_batches({0: batch_t[b0 + 1 :], 1: imu_t[imu_keep], 2: flow_t[flow_keep]})
    idx, ev_t = _event_rows(codes, idx, (b0 + 1 + np.arange(batch_t.shape[0] - b0 - 1), imu_keep, flow_keep),
                            (batch_t, imu_t, flow_t))  # fmt: skip
    imu_var = np.array([cfg.imu_accel_sigma_mps2, cfg.imu_accel_sigma_mps2, cfg.imu_yaw_sigma_rad,
                        cfg.imu_gyro_sigma_radps]) ** 2  # fmt: skip
    flow_var = np.array([cfg.flow_velocity_sigma_mps] * 2 + [cfg.flow_yaw_rate_sigma_radps]) ** 2
    n_out = codes.shape[0] + 1
    out = _alloc_out(n_out)
    out[0][0], out[1][0], out[2][0] = x0, P0[:2, :2].reshape(4)[[0, 1, 3]], t0
    out[3][0], out[4][0], out[5][0], out[6][0] = ObsKind.RANGE, 0, True, np.nan
    max_m = int(max(4, np.max(np.diff(bounds), initial=0)))
    status = np.full(rng.shape[0], int(RangeStatus.USED), dtype=np.int64)
    weight = np.ones(rng.shape[0])
    rej = np.zeros(n_out, np.int64)
    down = np.zeros(n_out, np.int64)
    if strategy is None:
        _run_events(
            x0.copy(), P0.copy(), t0, codes, idx, ev_t, bounds, rows, rng, var, anchors.positions(),
            imu_y, imu_var, flow_y, flow_dt, flow_var, cfg.tag_z_m, np.asarray(cfg.flow_lever_arm_m, float),
            cfg.jerk_sigma**2, cfg.yaw_accel_density, cfg.max_iter, cfg.tol, max_m, *out,
        )  # fmt: skip
    else:
        rc = cfg.robust
        use_cls = strategy.classifier and evidence is not None
        if use_cls:
            p_soft = np.ascontiguousarray(np.asarray(evidence.p_soft, float)[kept])
            p_hard = np.ascontiguousarray(np.asarray(evidence.p_hard, float)[kept])
        else:
            p_soft = p_hard = np.zeros(rng.shape[0])
        mode = _IRLS_CODES[strategy.irls]
        gate_thr, loo_thr = rc.thresholds()
        kc = rc.huber_k if strategy.irls == "huber" else rc.cauchy_c
        params = np.array([gate_thr, loo_thr, rc.loo_min_ranges, kc, rc.hard_reject_probability,
                           rc.soft_var_scale, rc.hard_var_scale])  # fmt: skip
        run_events_robust(
            x0.copy(), P0.copy(), t0, codes, idx, ev_t, bounds, rows, rng, var, p_soft, p_hard,
            anchors.positions(), imu_y, imu_var, flow_y, flow_dt, flow_var, cfg.tag_z_m,
            np.asarray(cfg.flow_lever_arm_m, float), cfg.jerk_sigma**2, cfg.yaw_accel_density, cfg.max_iter,
            cfg.tol, max_m, use_cls, strategy.gate, strategy.loo, mode, params, rc.reopen_cycles, *out,
            rej, down, status, weight,
        )  # fmt: skip
    # ranges of the cycles up to the initial fix: not used, or used by the fix
    status[: bounds[b0 + 1]] = int(RangeStatus.NOT_USED)
    status[fix.rows_used] = int(RangeStatus.INIT)
    weight[: bounds[b0 + 1]] = np.nan
    weight[fix.rows_used] = 1.0
    est = dataclasses.replace(_make_estimate(out, counts), init=fix.info)
    return _with_diagnostics(est, len(ranges), kept, status, weight, rej, down, strategy)


def _with_diagnostics(est: Estimate, n_rows, kept, status, weight, rej, down, strategy) -> Estimate:
    """Per-row status/weight on the input rows, per-update counts, and their totals in counts."""
    full_status = np.full(n_rows, int(RangeStatus.NOT_USED), dtype=np.int64)
    full_weight = np.full(n_rows, np.nan)
    full_status[kept] = status
    full_weight[kept] = weight
    c = est.counts
    if strategy is not None:  # the base configurations keep their counts unchanged
        for code in RangeStatus:
            if code != RangeStatus.NOT_USED:
                c[f"ranges_{code.name.lower()}"] = int(np.count_nonzero(status == code))
        used = status == RangeStatus.USED
        c["ranges_downweighted"] = int(np.count_nonzero(used & (weight < DOWNWEIGHT_LEVEL)))
    if strategy is not None and est.iterations.shape[0] > 1:
        none_left = (est.sensor[1:] == int(ObsKind.RANGE)) & (est.iterations[1:] == 0) & (rej[1:] > 0)
        c["uwb_all_rejected"] = int(np.count_nonzero(none_left))
        c["update_failed"] -= c["uwb_all_rejected"]
    return dataclasses.replace(est, range_status=full_status, range_weight=full_weight, rejected=rej,
                               downweighted=down)  # fmt: skip


def _sensors(config_name: str, imu: ImuStream | None, flow: FlowStream | None):
    sensors, strategy = parse_config(config_name)
    for name, stream in (("imu", imu), ("flow", flow)):
        if name in sensors and stream is None:
            raise DataError(f"configuration {config_name!r} needs a {name} stream", field=name)
    return sensors, strategy


def _event_rows(codes, idx, kept, times):
    """Map each event's index among the kept batches of its sensor to the sensor's batch row, and
    look up its stamp."""
    rows = np.zeros(codes.shape[0], dtype=np.int64)
    ev_t = np.zeros(codes.shape[0])
    for code in range(3):
        sel = codes == code
        rows[sel] = kept[code][idx[sel]]
        ev_t[sel] = times[code][rows[sel]]
    return rows, ev_t


def _check_sorted(t: np.ndarray, what: str) -> None:
    if t.shape[0] > 1 and not np.all(np.diff(t) >= 0):
        raise DataError(f"{what} rows are not in time order", field="t_s")


def _anchor_rows(anchors: Anchors, ranges: RangeStream, cfg: LocatorConfig, counts) -> np.ndarray:
    """Row of the anchors array for each range row (−1 where the id is unknown and skipped)."""
    ids, rid = as_id_array(anchors.anchor_id), as_id_array(ranges.anchor_id)
    if np.unique(ids).shape[0] != ids.shape[0]:
        raise DataError("duplicate anchor ids", field="anchor_id")
    order = np.argsort(ids, kind="stable")
    pos = np.clip(np.searchsorted(ids[order], rid), 0, max(ids.shape[0] - 1, 0))
    known = (ids[order][pos] == rid) if ids.shape[0] else np.zeros(len(ranges), bool)
    counts["ranges_unknown_anchor"] = int(np.count_nonzero(~known))
    if cfg.unknown_anchor == "error" and not np.all(known):
        bad = str(rid[np.flatnonzero(~known)[0]])
        raise DataError(f"range refers to unknown anchor id {bad}", field="anchor_id")
    return np.where(known, order[pos] if ids.shape[0] else -1, -1).astype(np.int64)


def _prepare_ranges(anchors, ranges, range_sigma_m, cfg, counts):
    """Valid ranges grouped by cycle: (batch_t, bounds, anchor_rows, range_m, variance)."""
    _check_sorted(ranges.t_s, "range")
    rows = _anchor_rows(anchors, ranges, cfg, counts)
    r = np.asarray(ranges.range_m, dtype=float)
    sigma = np.broadcast_to(
        np.asarray(cfg.range_sigma_m if range_sigma_m is None else range_sigma_m, float), r.shape
    )
    good = np.isfinite(r) & (r > 0)
    counts["ranges_total"] = int(r.shape[0])
    counts["ranges_invalid"] = int(np.count_nonzero(~good))
    keep = good & (rows >= 0)
    if not np.all(sigma[keep] > 0):
        raise DataError("range sigma must be > 0 for every used range", field="range_sigma_m")
    cycle_bounds = batch_bounds(ranges.t_s, ranges.seq)
    cycle_of_row = np.repeat(np.arange(cycle_bounds.shape[0] - 1), np.diff(cycle_bounds))
    counts["uwb_cycles"] = int(cycle_bounds.shape[0] - 1)
    vc = cycle_of_row[keep]
    bounds = batch_bounds(ranges.t_s[keep], vc)
    counts["uwb_cycles_empty"] = counts["uwb_cycles"] - int(bounds.shape[0] - 1)
    batch_t = np.ascontiguousarray(ranges.t_s[keep][bounds[1:] - 1], dtype=float)
    return (batch_t, bounds, np.ascontiguousarray(rows[keep]), np.ascontiguousarray(r[keep]),
            np.ascontiguousarray(sigma[keep] ** 2), ranges.t_s[keep]), np.flatnonzero(keep)  # fmt: skip


def _initialise(anchors_xyz, uwb, imu_t, imu_y, cfg: LocatorConfig, counts, init_window_s):
    """(batch index, x0, P0, t0, fix) from the first window of batches covering ≥ 3 anchors
    (:class:`~forktrack.estimation.initialise.InitWindow`), or None."""
    batch_t, bounds, rows, rng, var, row_t = uwb
    w = window_from_rate(row_t, rows) if init_window_s is None else float(init_window_s)
    iw = InitWindow(anchors_xyz, cfg.tag_z_m, w)
    for b in range(bounds.shape[0] - 1):
        s, e = bounds[b], bounds[b + 1]
        fix = iw.add(float(batch_t[b]), rows[s:e], rng[s:e], var[s:e], np.arange(s, e))
        if fix is None:
            continue
        t0 = float(batch_t[b])
        prior_imu = np.flatnonzero(imu_t <= t0)
        x0, P0 = initial_state(fix, cfg, imu_y[prior_imu[-1], 2] if prior_imu.shape[0] else np.nan)
        counts["init_rejected"] = iw.rejected
        counts["uwb_cycles_before_init"] = int(b)
        return int(b), x0, P0, t0, fix
    counts["init_rejected"] = iw.rejected
    counts["uwb_cycles_before_init"] = int(bounds.shape[0] - 1)
    return None


def _prepare_imu(imu: ImuStream | None, counts) -> tuple[np.ndarray, np.ndarray]:
    """IMU rows (t, y = (a_bx, a_by, yaw, ω)) with all values finite."""
    if imu is None:
        return np.zeros(0), np.zeros((0, 4))
    _check_sorted(imu.t_s, "IMU")
    y = np.column_stack([imu.ax_mps2, imu.ay_mps2, imu.yaw_rad, imu.wz_radps]).astype(float)
    ok = np.all(np.isfinite(y), axis=1) & np.isfinite(imu.t_s)
    counts["imu_rows"] = len(imu)
    counts["imu_rows_invalid"] = int(np.count_nonzero(~ok))
    return np.ascontiguousarray(imu.t_s[ok], dtype=float), np.ascontiguousarray(y[ok])


def _prepare_flow(flow: FlowStream | None, cfg: LocatorConfig, counts):
    """Flow rows (t, y = (u_x, u_y, ω), Δt) with quality ≥ threshold and valid Δt, height."""
    if flow is None:
        return np.zeros(0), np.zeros((0, 3)), np.zeros(0)
    _check_sorted(flow.t_s, "flow")
    y = flow_from_px4(flow.integrated_x_rad, flow.integrated_y_rad, flow.integrated_zgyro_rad,
                      flow.distance_m, flow.integration_time_s)  # fmt: skip
    quality_ok = flow.quality >= cfg.flow_min_quality
    valid = (flow.integration_time_s > 0) & (flow.distance_m > 0) & np.all(np.isfinite(y), axis=1)
    counts["flow_rows"] = len(flow)
    counts["flow_low_quality"] = int(np.count_nonzero(~quality_ok))
    counts["flow_rows_invalid"] = int(np.count_nonzero(quality_ok & ~valid))
    ok = quality_ok & valid
    return (np.ascontiguousarray(flow.t_s[ok], dtype=float), np.ascontiguousarray(y[ok]),
            np.ascontiguousarray(flow.integration_time_s[ok], dtype=float))  # fmt: skip


def _alloc_out(n: int):
    return (np.zeros((n, N_STATE)), np.zeros((n, 3)), np.zeros(n), np.zeros(n, np.int64),
            np.zeros(n, np.int64), np.zeros(n, np.bool_), np.zeros(n))  # fmt: skip


def _make_estimate(out, counts: dict[str, int]) -> Estimate:
    state, cov, t, code, it, conv, nis = out
    for kind, name in ((0, "uwb"), (1, "imu"), (2, "flow")):
        counts[f"updates_{name}"] = int(np.count_nonzero(code[1:] == kind))
    counts["not_converged"] = int(np.count_nonzero(~conv[1:]))
    counts["update_failed"] = int(np.count_nonzero(it[1:] == 0))
    return Estimate(t, state[:, 0].copy(), state[:, 1].copy(), state[:, 6].copy(), cov[:, 0].copy(),
                    cov[:, 1].copy(), cov[:, 2].copy(), code, it, conv, nis, state, counts)  # fmt: skip


def _empty_estimate(counts: dict[str, int], n_rows: int = 0) -> Estimate:
    counts.update(updates_uwb=0, updates_imu=0, updates_flow=0, not_converged=0, update_failed=0)
    est = _make_estimate(_alloc_out(0), counts)
    return dataclasses.replace(est, range_status=np.full(n_rows, int(RangeStatus.NOT_USED), dtype=np.int64),
                               range_weight=np.full(n_rows, np.nan), rejected=np.zeros(0, np.int64),
                               downweighted=np.zeros(0, np.int64))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _run_events(x, P, t, codes, idx, ev_t, bounds, rows, rng, var, anchors, imu_y, imu_var, flow_y,
                flow_dt, flow_var, tag_z, lever, q_lin, q_ang, max_iter, tol, max_m,
                out_state, out_cov, out_t, out_code, out_it, out_conv, out_nis):  # fmt: skip
    """The hot loop: predict to each event's stamp, update with that batch; row e+1 of the outputs."""
    work = make_work(max_m)
    xo = np.zeros(N_STATE)
    Po = np.zeros((N_STATE, N_STATE))
    nu = np.zeros(max_m)
    lin = np.zeros((1, N_STATE))
    for e in range(codes.shape[0]):
        dt = ev_t[e] - t
        if dt > 0.0:
            predict_inplace(x, P, dt, q_lin, q_ang)
            t = ev_t[e]
        c = codes[e]
        b = idx[e]
        if c == 0:
            s = bounds[b]
            m = bounds[b + 1] - s
            res = iekf_kernel(x, P, rng[s : s + m], var[s : s + m], m, 0, anchors, rows[s : s + m], tag_z,
                              lever, 1.0, lin, max_iter, tol, xo, Po, nu, work)  # fmt: skip
        elif c == 1:
            res = iekf_kernel(x, P, imu_y[b], imu_var, 4, 1, anchors, rows, tag_z, lever, 1.0, lin,
                              max_iter, tol, xo, Po, nu, work)  # fmt: skip
        else:
            res = iekf_kernel(x, P, flow_y[b], flow_var, 3, 2, anchors, rows, tag_z, lever, flow_dt[b], lin,
                              max_iter, tol, xo, Po, nu, work)  # fmt: skip
        x[:] = xo
        P[:, :] = Po
        r = e + 1
        out_state[r, :] = x
        out_cov[r, 0] = P[0, 0]
        out_cov[r, 1] = P[0, 1]
        out_cov[r, 2] = P[1, 1]
        out_t[r] = t
        out_code[r] = c
        out_it[r], out_conv[r], out_nis[r] = res
