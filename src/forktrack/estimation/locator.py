"""The locator: event-driven IEKF over UWB, IMU, optical-flow and odometry streams (paper §4.2).

Processing (docs/fidelity.md lists every deliberate difference from the paper and the original
code):

1. the streams are cleaned in Python — ranges that are NaN/inf/≤ 0 or name an unknown anchor are
   dropped and counted here; every other sensor's rows by its ``prepare`` function
   (:mod:`forktrack.estimation.models.builtin`: IMU rows with non-finite values, flow rows with
   quality < ``flow_min_quality`` or a non-positive Δt/height, odometry stamps without a finite
   component);
2. ranges are grouped into batches — the rows sharing ``seq`` (a UWB cycle; one row for an
   asynchronous tag), stamped with its last row; every other sensor row is its own event (flow
   rows at their mid-interval stamp t − Δt/2, :mod:`.models.flow`) — and
   the events merged in time order with :func:`forktrack.streams.merge_batches` (lower model
   codes first on equal stamps);
3. initialisation from the first window of batches covering ≥ 3 anchors
   (:mod:`forktrack.estimation.initialise`: a simultaneous cycle alone, else the latest range per
   anchor over a window from the data's per-anchor rate): 2-D multilateration with covariance
   (JᵀR⁻¹J)⁻¹; velocity and acceleration 0 with large σ; θ = 0 with σ = π, or the last IMU yaw at
   or before the start if the configuration uses the IMU. Nothing is output before; the initial
   fix is the first row, at the window's last stamp;
4. one numba-compiled loop (:func:`~forktrack.estimation.step.run_events`) walks the events with
   the event step of :mod:`forktrack.estimation.step` (predict to the stamp, update with that
   event's model: ranges through the range model's own IEKF or the robust policy, any other model
   through the generic IEKF). Every processed event gives one output row.

Configurations (sensors + optional robust strategy) are parsed by
:func:`~forktrack.estimation.config.parse_config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from forktrack.anchor_ids import as_id_array
from forktrack.errors import DataError
from forktrack.estimation.augmented import with_imu_bias
from forktrack.estimation.config import SENSOR_CONFIGS, LocatorConfig, config_names, parse_config
from forktrack.estimation.iekf import IekfSettings
from forktrack.estimation.initialise import InitInfo, InitWindow, initial_state, window_from_rate
from forktrack.estimation.models import ObsKind, Rows, check_sorted, registry
from forktrack.estimation.motion import N_STATE, RANGE_BIAS, StateIndex, StateLayout
from forktrack.estimation.range_update import range_columns
from forktrack.estimation.robust import DOWNWEIGHT_LEVEL, LinkEvidence, RangeStatus, robust_params
from forktrack.estimation.step import Events, FilterSettings, FilterState, MeasTable, Track, run_events
from forktrack.streams import (
    Anchors,
    FlowStream,
    ImuStream,
    OdomStream,
    RangeStream,
    batch_bounds,
    merge_batches,
)

__all__ = [
    "SENSOR_CONFIGS",
    "Estimate",
    "LocatorConfig",
    "config_names",
    "consts_table",
    "parse_config",
    "run_locator",
    "sensor_streams",
]


@dataclass(frozen=True)
class Estimate:
    """Locator output, one row per processed event after initialisation (row 0: the initial fix)."""

    t_s: np.ndarray  #: event stamp [s]
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    cov_xx: np.ndarray  #: position covariance [m²]
    cov_xy: np.ndarray
    cov_yy: np.ndarray
    sensor: np.ndarray  #: model code of the event (ObsKind: 0 uwb, 1 imu, 2 flow, 4 odom)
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
    #: full posterior covariances (n, 8, 8) (run_locator(..., keep_covariance=True); the smoother)
    P: np.ndarray | None = None
    #: (q_lin [m²/s⁵], q_ang [rad²/s³]) of the prediction between rows: with ``P`` the priors
    #: P⁻ = F P Fᵀ + Q(dt) can be recomputed (forktrack.estimation.smoother); a third element
    #: q_bias [m²/s] with the range offset
    process_noise: tuple[float, ...] | None = None
    #: per output row: common range offset b [m] and its σ [m] (run_locator(...,
    #: estimate_range_bias=True); None otherwise)
    range_bias_m: np.ndarray | None = None
    range_bias_sigma_m: np.ndarray | None = None
    #: the optional states the run carried and their indices (IMU-bias block:
    #: forktrack.estimation.augmented.imu_bias_track)
    layout: StateLayout = field(default_factory=StateLayout)
    #: per output row: the factor α the update's prior position variances were inflated by when
    #: a lost track was re-opened (RobustConfig.reopen_cycles; 1: none) — the smoother's priors
    #: must be the filter's (None: all 1)
    prior_inflation: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


def sensor_streams(imu=None, flow=None, odom=None, streams: dict | None = None) -> dict:
    """Streams by the name a sensor reads (``Sensor.stream``)."""
    out = {"imu": imu, "flow": flow, "odom": odom}
    out.update(streams or {})
    return out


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
    odom: OdomStream | None = None,
    streams: dict | None = None,
    keep_covariance: bool = False,
    estimate_range_bias: bool = False,
) -> Estimate:
    """Run the IEKF locator with the sensors (and robust strategy) of ``config_name``.

    Ranges must already be bias-corrected if wanted. ``range_sigma_m`` optionally gives a σ [m]
    per range row (e.g. a channel profile's σ(d)); otherwise ``cfg.range_sigma_m`` is used.
    ``evidence`` gives per-range-row NLOS probabilities from a classifier (rows as ``ranges``);
    strategies with the classifier block use it (``cls``/``oracle`` require it, ``nlos`` uses it
    when given). Ranges the classifier calls NLOS-soft should already be bias-corrected as such.
    ``init_window_s`` [s] overrides the initialisation window taken from the data's per-anchor
    rate (:mod:`forktrack.estimation.initialise`). ``odom`` is the wheel-odometry stream of the
    ``odom`` configurations; ``streams`` gives the streams of sensors registered from outside
    (by their ``Sensor.stream`` name). ``keep_covariance`` stores every posterior P (the
    smoother needs them). ``estimate_range_bias`` adds the common range offset b [m] as a 9th
    state (every range observes ‖p − a‖ + b; prior N(0, ``cfg.range_bias_sigma_m``²), random walk
    of density ``cfg.range_bias_rw_density``), reported per row in ``Estimate.range_bias_m`` and
    its σ; off, the filter has the paper's 8 states and is unchanged bit for bit.
    ``cfg.estimate_imu_bias`` adds the IMU-bias block in configurations with the IMU
    (:mod:`forktrack.estimation.augmented`; ``Estimate.layout`` says where it is).
    """
    cfg = cfg or LocatorConfig()
    sensors, strategy = parse_config(config_name)
    by_name = sensor_streams(imu, flow, odom, streams)
    others = [registry.sensor(s) for s in registry.sensor_names() if s in sensors and s != "uwb"]
    for s in others:
        if by_name.get(s.stream) is None:
            raise DataError(f"configuration {config_name!r} needs a {s.stream} stream", field=s.stream)
    if evidence is not None and len(evidence) != len(ranges):
        raise DataError(f"evidence has {len(evidence)} rows, ranges {len(ranges)}", field="evidence")
    if strategy is not None and strategy.evidence_required and evidence is None:
        raise DataError(f"configuration {config_name!r} needs per-range NLOS evidence", field="evidence")
    counts: dict[str, int] = {}
    uwb, kept = _prepare_ranges(anchors, ranges, range_sigma_m, cfg, counts)
    rows = {s.name: s.prepare(by_name[s.stream], cfg, counts) for s in others}
    yaw = next(
        (
            (r, registry.sensor(n).yaw_component)
            for n, r in rows.items()
            if registry.sensor(n).yaw_component is not None
        ),
        None,
    )
    init = _initialise(anchors.positions(), uwb, yaw, cfg, counts, init_window_s)
    if init is None:
        return _empty_estimate(counts, len(ranges), sensors)
    b0, x0, P0, t0, fix = init
    layout = StateLayout(bool(estimate_range_bias), bool(cfg.estimate_imu_bias and "imu" in sensors))
    seeded = bool(P0[StateIndex.THETA, StateIndex.THETA] < np.pi**2)
    if estimate_range_bias:
        x0, P0 = with_range_bias(x0, P0, cfg.range_bias_sigma_m)
    x0, P0 = with_imu_bias(x0, P0, cfg, layout, seeded)
    tab, ev, n_range = _tables(uwb, b0, t0, rows, counts, evidence, kept, strategy)
    n_out = ev.code.shape[0] + 1
    track = _alloc_track(n_out, keep_covariance, x0.shape[0], layout.range_bias)
    track.state[0], track.cov[0, :3], track.t[0] = x0, P0[:2, :2].reshape(4)[[0, 1, 3]], t0
    if layout.range_bias:
        track.cov[0, 3] = P0[RANGE_BIAS, RANGE_BIAS]
    track.code[0], track.it[0], track.conv[0], track.nis[0] = ObsKind.RANGE, 0, True, np.nan
    if keep_covariance:
        track.P_full[0] = P0
    consts = consts_table(model_geometry(cfg, sensors), ["uwb", *rows], layout)
    fs = filter_settings(cfg, layout)
    st = FilterState(x0.copy(), P0.copy(), np.array([t0]), np.zeros(1, np.int64))
    use_cls = strategy is not None and strategy.classifier and evidence is not None
    rp = robust_params(strategy, cfg.robust, use_cls)
    max_m = int(max(4, np.max(ev.count, initial=0)))
    cols = range_columns(consts[int(ObsKind.RANGE)], x0.shape[0])
    run_events(registry.model_table(), consts, ev, tab, fs, st, rp, track, max_m, cols)
    status, weight = tab.status[:n_range], tab.weight[:n_range]
    # ranges of the batches up to the initial fix: not used, or used by the fix
    bounds = uwb[1]
    status[: bounds[b0 + 1]] = int(RangeStatus.NOT_USED)
    status[fix.rows_used] = int(RangeStatus.INIT)
    weight[: bounds[b0 + 1]] = np.nan
    weight[fix.rows_used] = 1.0
    est = _make_estimate(track, counts, sensors, keep_covariance, fs, layout)
    est = dataclasses.replace(est, init=fix.info)
    return _with_diagnostics(est, len(ranges), kept, status, weight, track.rej, track.down, strategy)


def with_range_bias(x0: np.ndarray, P0: np.ndarray, sigma_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The 8-state prior extended by the range offset b ~ N(0, σ²), uncorrelated."""
    n = x0.shape[0]
    x = np.zeros(n + 1)
    x[:n] = x0
    P = np.zeros((n + 1, n + 1))
    P[:n, :n] = P0
    P[n, n] = float(sigma_m) ** 2
    return x, P


def filter_settings(cfg: LocatorConfig, layout: StateLayout | None = None) -> FilterSettings:
    """Process noise and IEKF stop rule of ``cfg`` (batch and online locators); the optional
    states' noise as ``layout`` places them (motion.StateLayout.noise: a float without the
    IMU-bias block)."""
    layout = layout or StateLayout()
    q_opt = layout.noise(cfg.range_bias_rw_density, cfg.accel_bias_rw_density,
                         cfg.gyro_bias_rw_density, cfg.imu_yaw_error_rw_density)  # fmt: skip
    return FilterSettings(
        cfg.jerk_sigma**2,
        float(cfg.yaw_accel_density),
        q_opt,
        IekfSettings(int(cfg.max_iter), float(cfg.tol)),
    )


def _with_diagnostics(est: Estimate, n_rows, kept, status, weight, rej, down, strategy) -> Estimate:
    """Per-row status/weight on the input rows, per-update counts, and their totals in counts."""
    if kept.shape[0] == n_rows:  # a clean log: every input row is a table row, in order
        full_status, full_weight = status, weight
    else:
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
    return dataclasses.replace(
        est, range_status=full_status, range_weight=full_weight, rejected=rej, downweighted=down
    )


def model_geometry(cfg: LocatorConfig, sensors) -> LocatorConfig:
    """``cfg`` as the models see it: without a sensor that observes the heading
    (``Sensor.observes_heading``; e.g. ``uwb`` alone) θ is free and the tag's lever arm cannot be
    rotated into the world, so the locator tracks the tag itself (lever arm taken as zero)."""
    if any(registry.sensor(s).observes_heading for s in sensors) or cfg.tag_lever_arm_m == (0.0, 0.0):
        return cfg
    return dataclasses.replace(cfg, tag_lever_arm_m=(0.0, 0.0))


def consts_table(cfg: LocatorConfig, names: list[str], layout: StateLayout | None = None) -> np.ndarray:
    """(n_models, k) constants of each sensor's model, row = model code (zeros if unused): its
    ``consts(cfg)`` followed by its ``layout_consts(layout)`` (the optional states' indices)."""
    table = registry.model_table()
    layout = layout or StateLayout()
    vals = {}
    for n in names:
        s = registry.sensor(n)
        parts = [np.asarray(s.consts(cfg), float).reshape(-1)]
        if s.layout_consts is not None:
            parts.append(np.asarray(s.layout_consts(layout), float).reshape(-1))
        vals[registry.model_code(s.model)] = np.concatenate(parts)
    width = max(1, *(v.shape[0] for v in vals.values()))
    out = np.zeros((len(table.ncols), width))
    for code, v in vals.items():
        out[code, : v.shape[0]] = v
    return out


def _tables(uwb, b0, t0, rows: dict[str, Rows], counts, evidence, kept, strategy):
    """The measurement table (ranges first) and the merged events after the initial batch."""
    batch_t, bounds, _, rng, var, _, aux = uwb
    parts = [(int(ObsKind.RANGE), batch_t[b0 + 1 :], bounds[b0 + 1 : -1], np.diff(bounds)[b0 + 1 :])]
    ys, vs, auxs = [rng], [var], [aux]
    offset = rng.shape[0]
    for name, r in rows.items():
        s = registry.sensor(name)
        keep = np.flatnonzero(r.t_s > t0 if s.yaw_component is not None else r.t_s >= t0)
        counts[f"{name}_before_init"] = int(len(r) - keep.shape[0])
        parts.append(
            (registry.model_code(s.model), r.t_s[keep], r.bounds[keep] + offset, np.diff(r.bounds)[keep])
        )
        ys.append(r.y)
        vs.append(r.var)
        auxs.append(r.aux)
        offset += r.y.shape[0]
    for name in ("imu", "flow"):
        counts.setdefault(f"{name}_before_init", 0)
    codes, idx = merge_batches({c: t for c, t, _, _ in parts})
    if len(parts) == 1:  # ranges alone: the events are the batches, the table the ranges' arrays
        _, t, s0, n = parts[0]
        ev = Events(codes, np.ascontiguousarray(t, float), np.ascontiguousarray(s0, np.int64),
                    np.ascontiguousarray(n, np.int64))  # fmt: skip
        return _meas_table([rng], [var], aux, offset, rng, evidence, kept, strategy), ev, rng.shape[0]
    t_ev, start, count = (
        np.zeros(codes.shape[0]),
        np.zeros(codes.shape[0], np.int64),
        np.zeros(codes.shape[0], np.int64),
    )
    for c, t, s0, n in parts:
        sel = codes == c
        t_ev[sel], start[sel], count[sel] = t[idx[sel]], s0[idx[sel]], n[idx[sel]]
    width = max(a.shape[1] for a in auxs)
    aux_all = np.zeros((offset, width))
    pos = 0
    for a in auxs:
        aux_all[pos : pos + a.shape[0], : a.shape[1]] = a
        pos += a.shape[0]
    tab = _meas_table(ys, vs, aux_all, offset, rng, evidence, kept, strategy)
    return tab, Events(codes, t_ev, start, count), rng.shape[0]


def _meas_table(ys, vs, aux_all, offset, rng, evidence, kept, strategy) -> MeasTable:
    """The measurement table of :func:`_tables` (ranges first, then the other sensors' rows)."""
    p_soft, p_hard = np.zeros(offset), np.zeros(offset)
    if strategy is not None and strategy.classifier and evidence is not None:
        p_soft[: rng.shape[0]] = np.asarray(evidence.p_soft, float)[kept]
        p_hard[: rng.shape[0]] = np.asarray(evidence.p_hard, float)[kept]
    return MeasTable(
        ys[0] if len(ys) == 1 else np.concatenate(ys),
        vs[0] if len(vs) == 1 else np.concatenate(vs),
        aux_all,
        p_soft,
        p_hard,
        np.full(offset, int(RangeStatus.USED), np.int64),
        np.ones(offset),
    )


#: integer anchor ids spanning fewer values than this are mapped through a dense table (one pass
#: over the log's rows) instead of a sort of the rows
DENSE_ID_SPAN = 4096


def _anchor_rows(anchors: Anchors, ranges: RangeStream, cfg: LocatorConfig, counts) -> np.ndarray:
    """Row of the anchors array for each range row (−1 where the id is unknown and skipped).
    The range ids are canonicalised once per distinct value (a log has millions of rows but a
    handful of ids), then mapped back."""
    raw = np.asarray(ranges.anchor_id)
    if raw.dtype.kind == "U" and 0 < raw.dtype.itemsize <= 8 and raw.size:
        # ids of one or two characters (the simulator's "1" … "99"): their code points as one
        # integer per row, so the integer path below maps them without comparing strings
        keys = raw.view(np.uint32 if raw.dtype.itemsize == 4 else np.uint64)
        lo, hi = int(keys.min()), int(keys.max())
        if hi - lo < DENSE_ID_SPAN:
            present = np.zeros(hi - lo + 1, bool)
            present[keys - lo] = True
            codes = np.flatnonzero(present)
            lut = np.zeros(hi - lo + 1, np.intp)
            lut[codes] = np.arange(codes.shape[0])
            distinct = (codes + lo).astype(keys.dtype).view(raw.dtype)
            inverse = lut[keys - lo]
            rows = _anchor_rows_of(anchors, as_id_array(distinct), cfg, counts, inverse)
            return rows[inverse]
    if raw.dtype.kind in "iu" and raw.size:
        lo, hi = int(raw.min()), int(raw.max())
        if hi - lo < DENSE_ID_SPAN:  # small integer ids: every value of lo … hi is a "distinct" id
            distinct, inverse = np.arange(lo, hi + 1), (raw - lo).astype(np.intp, copy=False)
        else:
            distinct, inverse = np.unique(raw, return_inverse=True)
        rows = _anchor_rows_of(anchors, as_id_array(distinct), cfg, counts, inverse)
        return rows[inverse]
    return _anchor_rows_of(anchors, as_id_array(raw), cfg, counts, None)


def _anchor_rows_of(anchors: Anchors, rid: np.ndarray, cfg: LocatorConfig, counts, inverse) -> np.ndarray:
    """:func:`_anchor_rows` of the ids ``rid`` (canonical); with ``inverse`` they are the distinct
    ids and ``inverse`` maps the log's rows to them (for the unknown-id count)."""
    ids = as_id_array(anchors.anchor_id)
    if np.unique(ids).shape[0] != ids.shape[0]:
        raise DataError("duplicate anchor ids", field="anchor_id")
    order = np.argsort(ids, kind="stable")
    pos = np.clip(np.searchsorted(ids[order], rid), 0, max(ids.shape[0] - 1, 0))
    known = (ids[order][pos] == rid) if ids.shape[0] else np.zeros(rid.shape[0], bool)
    per_row = known if inverse is None else known[inverse]
    counts["ranges_unknown_anchor"] = int(np.count_nonzero(~per_row))
    if cfg.unknown_anchor == "error" and not np.all(known):
        first = np.flatnonzero(~per_row)[0]  # the first such row of the log
        bad = str(rid[first if inverse is None else inverse[first]])
        raise DataError(f"range refers to unknown anchor id {bad}", field="anchor_id")
    return np.where(known, order[pos] if ids.shape[0] else -1, -1).astype(np.int64)


def _prepare_ranges(anchors, ranges, range_sigma_m, cfg, counts):
    """Valid ranges grouped by cycle: (batch_t, bounds, anchor_rows, range_m, variance, row_t,
    anchor xyz per row), and the kept input rows."""
    check_sorted(ranges.t_s, "range")
    rows = _anchor_rows(anchors, ranges, cfg, counts)
    r = np.asarray(ranges.range_m, dtype=float)
    sigma = np.broadcast_to(
        np.asarray(cfg.range_sigma_m if range_sigma_m is None else range_sigma_m, float), r.shape
    )
    good = np.isfinite(r) & (r > 0)
    counts["ranges_total"] = int(r.shape[0])
    counts["ranges_invalid"] = int(np.count_nonzero(~good))
    keep = good & (rows >= 0)
    if not (np.all(sigma > 0) or np.all(sigma[keep] > 0)):
        raise DataError("range sigma must be > 0 for every used range", field="range_sigma_m")
    cycle_bounds = batch_bounds(ranges.t_s, ranges.seq)
    counts["uwb_cycles"] = int(cycle_bounds.shape[0] - 1)
    t_s = np.asarray(ranges.t_s, dtype=float)
    if keep.all():  # a clean log: no row dropped, the cycles are the batches
        bounds, kept, arow, t_kept, r_kept, s_kept = cycle_bounds, np.arange(r.shape[0]), rows, t_s, r, sigma
    else:
        cycle_of_row = np.repeat(np.arange(cycle_bounds.shape[0] - 1), np.diff(cycle_bounds))
        bounds = batch_bounds(t_s[keep], cycle_of_row[keep])
        kept = np.flatnonzero(keep)
        arow, t_kept, r_kept, s_kept = rows[kept], t_s[kept], r[kept], sigma[kept]
    counts["uwb_cycles_empty"] = counts["uwb_cycles"] - int(bounds.shape[0] - 1)
    xyz = np.ascontiguousarray(anchors.positions(), float).reshape(-1, 3)
    return (
        np.ascontiguousarray(t_kept[bounds[1:] - 1]),
        bounds,
        np.ascontiguousarray(arow),
        np.ascontiguousarray(r_kept),
        np.ascontiguousarray(s_kept) ** 2,
        t_kept,
        np.take(xyz, arow, axis=0),  # a row gather: much faster than xyz[arow] on 2-D arrays
    ), kept


def _initialise(anchors_xyz, uwb, yaw, cfg: LocatorConfig, counts, init_window_s):
    """(batch index, x0, P0, t0, fix) from the first window of batches covering ≥ 3 anchors
    (:class:`~forktrack.estimation.initialise.InitWindow`), or None. ``yaw``: (Rows, component)
    of the sensor whose last yaw at or before t0 seeds θ, or None."""
    batch_t, bounds, rows, rng, var, row_t, _ = uwb
    w = window_from_rate(row_t, rows) if init_window_s is None else float(init_window_s)
    iw = InitWindow(anchors_xyz, cfg.tag_z_m, w)
    for b in range(bounds.shape[0] - 1):
        s, e = bounds[b], bounds[b + 1]
        fix = iw.add(float(batch_t[b]), rows[s:e], rng[s:e], var[s:e], np.arange(s, e))
        if fix is None:
            continue
        t0 = float(batch_t[b])
        seed = np.nan
        if yaw is not None:
            prior = np.flatnonzero(yaw[0].t_s <= t0)
            if prior.shape[0]:
                seed = yaw[0].y[yaw[0].bounds[prior[-1]] + yaw[1]]
        x0, P0 = initial_state(fix, cfg, seed)
        counts["init_rejected"] = iw.rejected
        counts["uwb_cycles_before_init"] = int(b)
        return int(b), x0, P0, t0, fix
    counts["init_rejected"] = iw.rejected
    counts["uwb_cycles_before_init"] = int(bounds.shape[0] - 1)
    return None


def _alloc_track(n: int, keep_covariance: bool, n_state: int = N_STATE, range_bias: bool = False) -> Track:
    return Track(
        np.zeros((n, n_state)),
        np.zeros((n, 4 if range_bias else 3)),
        np.zeros(n),
        np.zeros(n, np.int64),
        np.zeros(n, np.int64),
        np.zeros(n, np.bool_),
        np.zeros(n),
        np.zeros(n, np.int64),
        np.zeros(n, np.int64),
        np.zeros((n if keep_covariance else 0, n_state, n_state)),
        np.ones(n),
    )


def _update_counts(
    code: np.ndarray, it: np.ndarray, conv: np.ndarray, sensors, counts: dict[str, int]
) -> None:
    names = [
        "uwb",
        "imu",
        "flow",
        *(s for s in registry.sensor_names() if s in sensors and s not in ("uwb", "imu", "flow")),
    ]
    for name in names:
        counts[f"updates_{name}"] = int(
            np.count_nonzero(code[1:] == registry.model_code(registry.sensor(name).model))
        )
    counts["not_converged"] = int(np.count_nonzero(~conv[1:]))
    counts["update_failed"] = int(np.count_nonzero(it[1:] == 0))


def _make_estimate(track: Track, counts: dict[str, int], sensors, keep_covariance: bool, fs,
                   layout: StateLayout | None = None) -> Estimate:  # fmt: skip
    layout = layout or StateLayout()
    _update_counts(track.code, track.it, track.conv, sensors, counts)
    s, cov = track.state, track.cov
    return Estimate(
        track.t,
        s[:, 0].copy(),
        s[:, 1].copy(),
        s[:, 6].copy(),
        cov[:, 0].copy(),
        cov[:, 1].copy(),
        cov[:, 2].copy(),
        track.code,
        track.it,
        track.conv,
        track.nis,
        s,
        counts,
        P=track.P_full if keep_covariance else None,
        process_noise=None if fs is None else _process_noise(fs, layout),
        layout=layout,
        prior_inflation=track.infl,
        **_bias_columns(s, cov, layout),
    )


def _bias_columns(state: np.ndarray, cov: np.ndarray, layout: StateLayout) -> dict:
    """Estimate fields of the range offset (empty for a run without it)."""
    if not layout.range_bias:
        return {}
    return {"range_bias_m": state[:, RANGE_BIAS].copy(), "range_bias_sigma_m": np.sqrt(cov[:, 3])}


def _process_noise(fs, layout: StateLayout) -> tuple:
    """(q_lin, q_ang) of the paper's states, then the optional states' noise (a float q_b, or the
    motion.AugmentedNoise record with the IMU-bias block) when the run has any."""
    if layout.n == N_STATE:
        return (fs.q_lin, fs.q_ang)
    return (fs.q_lin, fs.q_ang, fs.q_bias)


def _empty_estimate(counts: dict[str, int], n_rows: int, sensors) -> Estimate:
    est = _make_estimate(_alloc_track(0, False), counts, sensors, False, None)
    return dataclasses.replace(
        est,
        range_status=np.full(n_rows, int(RangeStatus.NOT_USED), dtype=np.int64),
        range_weight=np.full(n_rows, np.nan),
        rejected=np.zeros(0, np.int64),
        downweighted=np.zeros(0, np.int64),
    )
