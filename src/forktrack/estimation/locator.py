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
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from forktrack.errors import DataError
from forktrack.estimation.anchor_offsets import per_range_strategy, range_levels, start_offsets
from forktrack.estimation.augmented import with_imu_bias
from forktrack.estimation.config import SENSOR_CONFIGS, LocatorConfig, config_names, parse_config
from forktrack.estimation.iekf import IekfSettings
from forktrack.estimation.initialise import InitInfo, InitWindow, initial_state, window_from_rate
from forktrack.estimation.models import ObsKind, registry
from forktrack.estimation.motion import N_STATE, RANGE_BIAS, StateIndex, StateLayout
from forktrack.estimation.range_tables import event_tables, prepare_ranges
from forktrack.estimation.robust import DOWNWEIGHT_LEVEL, LinkEvidence, RangeStatus, robust_params
from forktrack.estimation.step import (
    COLUMN_CODES,
    FilterSettings,
    FilterState,
    Track,
    kernel_columns,
    make_step_buffers,
    run_events,
)
from forktrack.streams import (
    Anchors,
    FlowStream,
    ImuStream,
    OdomStream,
    RangeStream,
)

__all__ = [
    "SENSOR_CONFIGS",
    "Estimate",
    "LocatorConfig",
    "config_names",
    "consts_table",
    "finish_run",
    "parse_config",
    "prepare_run",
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
    ``cfg.estimate_anchor_offsets`` adds one range offset per anchor of ``anchors``, last
    (:mod:`forktrack.estimation.anchor_offsets`; read them with
    ``augmented.anchor_offset_track``); the ranges' σ is then ``cfg.anchor_offset_white_sigma_m``
    unless ``range_sigma_m`` is given.
    """
    run = prepare_run(
        anchors, ranges, imu, flow, config_name, cfg, range_sigma_m=range_sigma_m, evidence=evidence,
        init_window_s=init_window_s, odom=odom, streams=streams, keep_covariance=keep_covariance,
        estimate_range_bias=estimate_range_bias,
    )  # fmt: skip
    if isinstance(run, Estimate):  # never initialised
        return run
    run_events(*run.kernel)
    return finish_run(run)


#: the arguments of :func:`~forktrack.estimation.step.run_events`, in its order
KernelArgs = namedtuple("KernelArgs", "table consts ev tab fs st rp track buf cols generic offsets")


@dataclass(frozen=True)
class PreparedRun:
    """A run of the locator up to its compiled loop: the loop's arguments (``kernel``) and what
    :func:`finish_run` needs to turn the filled track into an :class:`Estimate`."""

    kernel: KernelArgs
    counts: dict[str, int]
    sensors: object  #: the configuration's sensors (parse_config)
    strategy: object  #: the robust strategy of the configuration, or None
    keep_covariance: bool
    layout: StateLayout
    n_rows: int  #: input range rows
    n_range: int  #: range rows of the measurement table
    kept: np.ndarray  #: input row of each table range row
    first_used: int  #: table range rows before it belong to the batches up to the initial fix
    fix: object  #: the initial fix (initialise.Fix)


def prepare_run(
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
) -> PreparedRun | Estimate:
    """Everything :func:`run_locator` does before its compiled loop (its arguments): the streams
    cleaned, the initial fix, the measurement and event tables, the filter's records. Returns
    the (empty) :class:`Estimate` of a run that never initialises. The compile warm-up
    (:mod:`forktrack.precompile`) calls the loop's kernels on these arguments."""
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
    sigma_default, fix_extra_var = range_levels(cfg)  # (the anchor offsets change both)
    if range_sigma_m is None:
        range_sigma_m = np.asarray(sigma_default, float)
    uwb, kept = prepare_ranges(anchors, ranges, range_sigma_m, cfg, counts)
    rows = {s.name: s.prepare(by_name[s.stream], cfg, counts) for s in others}
    yaw = next(
        (
            (r, registry.sensor(n).yaw_component)
            for n, r in rows.items()
            if registry.sensor(n).yaw_component is not None
        ),
        None,
    )
    init_uwb = (*uwb[:4], uwb[4] + fix_extra_var, *uwb[5:]) if fix_extra_var else uwb
    init = _initialise(anchors.positions(), init_uwb, yaw, cfg, counts, init_window_s)
    if init is None:
        return _empty_estimate(counts, len(ranges), sensors)
    b0, x0, P0, t0, fix = init
    n_offsets = len(anchors) if cfg.estimate_anchor_offsets else 0
    layout = StateLayout(
        bool(estimate_range_bias), bool(cfg.estimate_imu_bias and "imu" in sensors), n_offsets
    )
    seeded = bool(P0[StateIndex.THETA, StateIndex.THETA] < np.pi**2)
    if estimate_range_bias:
        x0, P0 = with_range_bias(x0, P0, cfg.range_bias_sigma_m)
    x0, P0 = with_imu_bias(x0, P0, cfg, layout, seeded)
    offsets = None
    if n_offsets:
        strategy = per_range_strategy(strategy)
        x0, P0, offsets = start_offsets(x0, P0, layout, cfg)
        uwb = (*uwb[:6], np.column_stack([uwb[6], uwb[2]]))  # aux column 3: the anchor's slot
    tab, ev, n_range = event_tables(uwb, b0, t0, rows, counts, evidence, kept, strategy)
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
    # a run without the IMU: the IMU columns its configuration would have (one compiled loop)
    # (the IMU's columns lie before the anchor-offset block: its length is not theirs)
    imu_n = StateLayout(
        layout.range_bias, layout.imu_bias if "imu" in sensors else bool(cfg.estimate_imu_bias)
    ).n
    cols = kernel_columns(consts, x0.shape[0], imu_n)
    buf = make_step_buffers(max_m, tab.aux.shape[1], x0.shape[0])
    table = registry.model_table()
    # the generic step only for a sensor without a column kernel (else the loop compiles without it)
    codes = {registry.model_code(registry.sensor(s).model) for s in sensors}
    generic = None if codes <= set(COLUMN_CODES) else table
    kernel = KernelArgs(table, consts, ev, tab, fs, st, rp, track, buf, cols, generic, offsets)
    return PreparedRun(kernel, counts, sensors, strategy, bool(keep_covariance), layout,
                       len(ranges), n_range, kept, int(uwb[1][b0 + 1]), fix)  # fmt: skip


def finish_run(run: PreparedRun) -> Estimate:
    """The :class:`Estimate` of a run whose loop has filled ``run.kernel.track``: per-row
    outputs, counts, and each input range row's status and weight."""
    k = run.kernel
    status, weight = k.tab.status[: run.n_range], k.tab.weight[: run.n_range]
    # ranges of the batches up to the initial fix: not used, or used by the fix
    status[: run.first_used] = int(RangeStatus.NOT_USED)
    status[run.fix.rows_used] = int(RangeStatus.INIT)
    weight[: run.first_used] = np.nan
    weight[run.fix.rows_used] = 1.0
    est = _make_estimate(k.track, run.counts, run.sensors, run.keep_covariance, k.fs, run.layout)
    est = dataclasses.replace(est, init=run.fix.info)
    return _with_diagnostics(est, run.n_rows, run.kept, status, weight, k.track.rej, k.track.down,
                             run.strategy)  # fmt: skip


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
