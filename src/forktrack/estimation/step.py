"""The compiled event step of the locator, shared by the batch locator
(:func:`~forktrack.estimation.locator.run_locator`, through :func:`run_events`), every robust
strategy and the online locator (:class:`~forktrack.estimation.online.OnlineLocator`, through
:func:`single_event_step`).

An event is ``(model code, stamp t [s], first component s, m components)`` over a measurement
table (:class:`MeasTable`: per scalar component y, variance, aux row, NLOS evidence, and the
range diagnostics it receives). Every event first predicts (x, P) to t (x⁻ = F x,
P⁻ = F P Fᵀ + Q; nothing for dt ≤ 0), then updates by its model:

- ranges (the locator's most frequent event): :func:`column_event` with the range model's rows —
  the IEKF on the columns the ranges observe
  (:func:`~forktrack.estimation.column_update.column_iekf`) — or, under a robust strategy,
  :func:`robust_range_event` (:func:`~forktrack.estimation.robust.robust_range_update`, with the
  lost-track monitor kept in :class:`FilterState` ``bad_streak``); with the anchor-offset block
  (the loop's ``offsets`` argument, :mod:`~forktrack.estimation.anchor_offsets`),
  :func:`offset_range_event` — the ranges one at a time, each with its anchor's offset;
- IMU and flow rows: :func:`column_event` with the model's own evaluate function (from the
  registry table) on its columns — the same IEKF, specialised to the model's column count;
- any other model (odometry, a model registered from outside): :func:`event_step`, which
  resolves the model from the registry table (compiled function, compact H columns, angle
  components) with its sensor's constants and runs the generic IEKF
  (:func:`~forktrack.estimation.iekf.iekf_kernel`). A run whose sensors all have column
  kernels passes ``generic=None`` and its loop compiles without this step.

The column sets are tuples (:class:`Columns`, :func:`kernel_columns`) whose lengths select the
compiled specialisations. :func:`run_events` and :func:`single_event_step` dispatch the same way.
The column kernels are called with the few arrays they use, not with the step's records: passing
the buffer record (~40 arrays) to a compiled call costs more than a range update.

Records: :class:`FilterSettings` (process noise densities q_lin [m²/s⁵], q_ang [rad²/s³], q_bias
[m²/s] of the range offset, the IEKF stop rule), :class:`FilterState` (x (n,), P (n, n), n = 8, or
9 with the range offset b, t and bad_streak as 1-element arrays so the step advances them in
place), :class:`Track` (per output row: state, position covariance (xx, xy, yy, and b's variance
with the offset), stamp, model code, iterations, converged, NIS, rejected / down-weighted ranges,
the lost-track inflation α of P⁻'s position variances; the full posterior P when ``P_full`` has
rows — these two are what the smoother needs).
"""

from __future__ import annotations

import warnings
from collections import namedtuple

import numpy as np
from numba import njit
from numba.core.errors import NumbaExperimentalFeatureWarning

from forktrack.estimation.anchor_offsets import offset_range_update, offset_robust_update
from forktrack.estimation.column_update import STRIDE, column_iekf, make_range_scratch, range_columns
from forktrack.estimation.iekf import (
    IekfSettings,
    Measurement,
    iekf_kernel,
    make_work,
    model_functions,
    resolve_with,
)
from forktrack.estimation.linalg import copy_matrix, copy_vector
from forktrack.estimation.models.builtin import ObsKind
from forktrack.estimation.models.flow import FLOW_MODEL
from forktrack.estimation.models.imu import IMU_MODEL
from forktrack.estimation.motion import RANGE_BIAS, predict_inplace
from forktrack.estimation.robust import DOWNWEIGHT_LEVEL, ST_USED, make_scratch, robust_range_update

__all__ = [
    "Columns",
    "Events",
    "FilterSettings",
    "FilterState",
    "IekfSettings",
    "MeasTable",
    "Track",
    "column_event",
    "event_step",
    "kernel_columns",
    "make_step_buffers",
    "model_event",
    "run_events",
    "single_event_step",
]

# The column kernels receive a model's evaluate function as a first-class function value; numba
# warns at every such call it compiles, though the registry has relied on the feature all along.
FIRST_CLASS_WARNING = "First-class function type feature is experimental"
warnings.filterwarnings("ignore", message=FIRST_CLASS_WARNING, category=NumbaExperimentalFeatureWarning)

RANGE_CODE = int(ObsKind.RANGE)
IMU_CODE = int(ObsKind.IMU)
FLOW_CODE = int(ObsKind.FLOW)

MeasTable = namedtuple("MeasTable", "y var aux p_soft p_hard status weight")
Events = namedtuple("Events", "code t start count")
FilterSettings = namedtuple("FilterSettings", "q_lin q_ang q_bias iekf")
FilterState = namedtuple("FilterState", "x P t bad_streak")
Track = namedtuple("Track", "state cov t code it conv nis rej down P_full infl")
StepBuffers = namedtuple("StepBuffers", "work scratch xo Po nu rw mh mH")
#: the compile-time column sets of the models with a column kernel (column_update.column_iekf):
#: the range model's, the IMU's and the flow's state columns (tuples), and each one's angle
#: component (−1: none; run-time integers, so that every call site types them alike)
Columns = namedtuple("Columns", "range imu flow range_angle imu_angle flow_angle")


#: model codes with a column kernel (the rest go through the generic step)
COLUMN_CODES = (RANGE_CODE, IMU_CODE, FLOW_CODE)


def kernel_columns(consts: np.ndarray, n: int, imu_n: int | None = None) -> Columns:
    """The :class:`Columns` of a run with the models' constants ``consts`` (rows by model code) and
    a state of length ``n``: the range model's (:func:`~.column_update.range_columns`), and the
    IMU's and flow's columns that exist in the state — the IMU's in a state of length ``imu_n``
    (default n): a run without the IMU passes the length its configuration gives a run with
    one, so that both share the compiled loop (the tuples' lengths select it; the branch never
    runs)."""
    imu_n = n if imu_n is None else imu_n
    return Columns(
        range_columns(consts[RANGE_CODE], n),
        tuple(c for c in IMU_MODEL.cols if c < imu_n),
        tuple(c for c in FLOW_MODEL.cols if c < n),
        -1,
        IMU_MODEL.angles[0] if IMU_MODEL.angles else -1,
        FLOW_MODEL.angles[0] if FLOW_MODEL.angles else -1,
    )


def make_step_buffers(max_m, aux_width, n):
    """Work arrays of :func:`event_step` and the range kernels for events of up to ``max_m``
    components, an aux table ``aux_width`` wide and a state of length ``n`` (allocated in Python
    and passed to the compiled loop: compiling an allocator of this record of ~30 arrays cost
    ~2 s on a cold cache, allocating it here costs microseconds per run)."""
    return StepBuffers(
        make_work(max_m, n),
        make_scratch(max_m, aux_width, n),
        np.zeros(n),
        np.zeros((n, n)),
        np.zeros(max_m),
        make_range_scratch(max_m, n),
        np.zeros(max_m),
        np.zeros((max_m, STRIDE)),
    )


@njit(cache=True, error_model="numpy")
def predict_to(x, P, t_now, t_ev, fs):
    """Every event's first half: (x, P) predicted in place to ``t_ev`` with ``fs``'s process
    noise (motion.predict_inplace) and the filter's time ``t_now`` (1,) advanced; nothing for
    t_ev ≤ t_now (an event at the current stamp, or a late one)."""
    dt = t_ev - t_now[0]
    if dt > 0.0:
        predict_inplace(x, P, dt, fs.q_lin, fs.q_ang, fs.q_bias)
        t_now[0] = t_ev


@njit(cache=True, error_model="numpy")
def column_event(x, P, t_now, t_ev, s, m, meas, consts, cols, ext, angle, fs, out):
    """An event on a compile-time column set: predict (x, P) to ``t_ev`` (``t_now`` (1,)
    advanced), then :func:`~forktrack.estimation.column_update.column_iekf` on the columns
    ``cols`` over rows s … s+m−1 of ``meas`` = the measurement table's (y, var, aux), and
    (x, P) ← the posterior; ``out`` = (x_out, P_out, ν, scratch) of the step buffers. ``ext``
    None: the range model's rows (a plain range event); ``(evaluate, h, H)``: a registered
    model's (the IMU's and the flow's in the loop), ``angle`` its angle component (−1: none).
    Returns ``(iterations, converged, nis)``. Its arguments are the few arrays it uses (passing
    the step's whole buffer record, ~40 arrays, to a call costs more than a range update)."""
    predict_to(x, P, t_now, t_ev, fs)
    y, var, aux = meas
    xo, Po, nu, rw = out
    it, conv, nis = column_iekf(
        x, P, y, var, aux, s, m, consts, cols, ext, angle, fs.iekf.max_iter, fs.iekf.tol, xo, Po, nu, rw
    )
    copy_vector(xo, x)
    copy_matrix(Po, P)
    return it, conv, nis


@njit(cache=True, error_model="numpy")
def offset_range_event(x, P, t_now, t_ev, s, m, meas, consts, cols, angle, offsets, fs, out):
    """A range event with the anchor-offset block ``offsets``: predict to ``t_ev``, then
    :func:`~forktrack.estimation.anchor_offsets.offset_range_update` (the ranges one at a time,
    each with its anchor's offset), (x, P) advanced in place. Returns ``(iterations, converged,
    nis)``."""
    predict_to(x, P, t_now, t_ev, fs)
    y, var, aux = meas
    xo, Po, nu, rw = out
    return offset_range_update(x, P, y, var, aux, s, m, consts, cols, angle, offsets, fs.iekf.max_iter,
                               fs.iekf.tol, xo, Po, nu, rw)  # fmt: skip


@njit(cache=True, error_model="numpy")
def robust_range_event(x, P, t_now, t_ev, s, m, tab, consts, cols, fs, rp, bad_streak, out, sc, offsets):
    """A range event under the robust strategy ``rp``: predict to ``t_ev``, then
    :func:`~forktrack.estimation.robust.robust_range_update` over rows s … s+m−1 of ``tab``
    (statuses and weights into its columns) — with the anchor-offset block ``offsets``,
    :func:`~forktrack.estimation.anchor_offsets.offset_robust_update`, one range at a time —
    (x, P) ← the posterior, and the lost-track monitor ``bad_streak`` (1,) advanced: +1 when at
    least half the ranges fail the gate, else 0. Returns ``(iterations, converged, nis, rejected,
    downweighted, α)``, α the lost-track inflation of P⁻'s position variances (1: none)."""
    predict_to(x, P, t_now, t_ev, fs)
    status, weight = tab.status, tab.weight
    xo, Po, nu, rw = out
    meas, evidence, force_open = (
        (tab.y, tab.var, tab.aux),
        (tab.p_soft, tab.p_hard),
        bad_streak[0] >= rp.reopen,
    )
    res, diag = (xo, Po, nu), (status, weight)
    if offsets is None:  # (pruned at compile time: offsets is an argument)
        it, conv, nis, nbad, infl = robust_range_update(
            x, P, meas, s, m, consts, cols, fs.iekf, evidence, rp, force_open, res, diag, sc, rw, None
        )  # fmt: skip
    else:
        it, conv, nis, nbad, infl = offset_robust_update(
            x, P, meas, s, m, consts, cols, fs.iekf, evidence, rp, force_open, res, diag, sc, rw, offsets
        )  # fmt: skip
    nrej = 0
    ndown = 0
    for j in range(s, s + m):
        if status[j] != ST_USED:
            nrej += 1
        elif weight[j] < DOWNWEIGHT_LEVEL:
            ndown += 1
    if 2 * nbad >= m and nbad > 0:
        bad_streak[0] += 1
    else:
        bad_streak[0] = 0
    copy_vector(xo, x)
    copy_matrix(Po, P)
    return it, conv, nis, nrej, ndown, infl


@njit(cache=True, error_model="numpy")
def event_step(table, fns, consts, code, t_ev, s, m, tab, fs, st, buf):
    """Predict to ``t_ev`` and update with components ``s:s+m`` of ``tab`` by the generic IEKF of
    model ``code`` (``fns`` = :func:`~forktrack.estimation.iekf.model_functions` of ``table``).

    Returns ``(iterations, converged, nis)``."""
    x, P = st.x, st.P
    predict_to(x, P, st.t, t_ev, fs)
    mdl = resolve_with(fns, table, code, consts[code], x.shape[0])
    meas = Measurement(tab.y[s : s + m], tab.var[s : s + m], tab.aux[s : s + m], m)
    it, conv, nis = iekf_kernel(mdl, x, P, meas, fs.iekf, buf.xo, buf.Po, buf.nu, buf.work)
    copy_vector(buf.xo, x)
    copy_matrix(buf.Po, P)
    return it, conv, nis


@njit(cache=True, error_model="numpy")
def run_events(table, consts, ev, tab, fs, st, rp, track, buf, cols, generic, offsets):
    """The batch loop: every event through its kernel (:func:`dispatch`), output row e + 1 of
    ``track`` (``buf``: :func:`make_step_buffers` for the run's largest event; ``cols``:
    :class:`Columns`; ``generic``: the model table when the configuration has a model without a
    column kernel, else None — the loop then compiles without the generic step; ``offsets``: the
    run's :class:`~.anchor_offsets.AnchorOffsets`, or None — an argument of its own, not a field
    of ``cols``: a None inside that record slowed every event by ~13 %).

    The records' arrays are taken into locals once, before the loop: reading an array field of a
    record inside the loop costs a reference-count increment and decrement per access, which on
    the ~20 accesses per event was most of a range update's time."""
    fns = model_functions(table)
    keep_P = track.P_full.shape[0] > 0
    codes, stamps, starts, counts = ev.code, ev.t, ev.start, ev.count
    state, cov, t_out, code_out, it_out, conv_out = (
        track.state,
        track.cov,
        track.t,
        track.code,
        track.it,
        track.conv,
    )
    nis_out, rej_out, down_out, P_full, infl_out = track.nis, track.rej, track.down, track.P_full, track.infl
    x, P, t_now = st.x, st.P, st.t
    with_bias = cov.shape[1] > 3  # the range offset's variance
    meas = (tab.y, tab.var, tab.aux)
    out = (buf.xo, buf.Po, buf.nu, buf.rw)
    range_consts, imu_consts, flow_consts = consts[RANGE_CODE], consts[IMU_CODE], consts[FLOW_CODE]
    imu_ext = (fns[IMU_CODE], buf.mh, buf.mH)
    flow_ext = (fns[FLOW_CODE], buf.mh, buf.mH)
    sc, bad_streak = buf.scratch, st.bad_streak
    for e in range(codes.shape[0]):  # the dispatch of single_event_step
        c = codes[e]
        t_ev, s, m = stamps[e], starts[e], counts[e]
        nrej = 0
        ndown = 0
        infl = 1.0
        if c == RANGE_CODE:
            if rp is None:
                rc, ra = cols.range, cols.range_angle
                if offsets is None:  # (pruned at compile time: offsets is an argument)
                    it, conv, nis = column_event(
                        x, P, t_now, t_ev, s, m, meas, range_consts, rc, None, ra, fs, out
                    )
                else:
                    it, conv, nis = offset_range_event(x, P, t_now, t_ev, s, m, meas, range_consts, rc, ra,
                                                       offsets, fs, out)  # fmt: skip
            else:
                it, conv, nis, nrej, ndown, infl = robust_range_event(
                    x,
                    P,
                    t_now,
                    t_ev,
                    s,
                    m,
                    tab,
                    range_consts,
                    cols.range,
                    fs,
                    rp,
                    bad_streak,
                    out,
                    sc,
                    offsets,
                )
        elif c == IMU_CODE:
            it, conv, nis = column_event(x, P, t_now, t_ev, s, m, meas, imu_consts, cols.imu, imu_ext,
                                         cols.imu_angle, fs, out)  # fmt: skip
        elif c == FLOW_CODE:
            it, conv, nis = column_event(x, P, t_now, t_ev, s, m, meas, flow_consts, cols.flow, flow_ext,
                                         cols.flow_angle, fs, out)  # fmt: skip
        elif generic is not None:
            it, conv, nis = event_step(generic, fns, consts, c, t_ev, s, m, tab, fs, st, buf)
        else:  # no such event in a run without the generic step (locator.prepare_run)
            it, conv, nis = 0, False, np.nan
        r = e + 1
        for k in range(x.shape[0]):
            state[r, k] = x[k]
        cov[r, 0] = P[0, 0]
        cov[r, 1] = P[0, 1]
        cov[r, 2] = P[1, 1]
        if with_bias:
            cov[r, 3] = P[RANGE_BIAS, RANGE_BIAS]
        t_out[r] = t_now[0]
        code_out[r] = c
        it_out[r] = it
        conv_out[r] = conv
        nis_out[r] = nis
        rej_out[r] = nrej
        down_out[r] = ndown
        infl_out[r] = infl
        if keep_P:
            for i in range(x.shape[0]):
                for k in range(x.shape[0]):
                    P_full[r, i, k] = P[i, k]


@njit(cache=True, error_model="numpy")
def single_event_step(table, consts, code, t_ev, s, m, tab, fs, st, rp, buf, cols, offsets):
    """One event from Python (the online locator), dispatched as :func:`run_events` does (with
    the generic step: the online locator takes any configuration).
    Returns ``(iterations, converged, nis, rejected, downweighted)``."""
    out = (buf.xo, buf.Po, buf.nu, buf.rw)
    meas = (tab.y, tab.var, tab.aux)
    if code == RANGE_CODE:
        if rp is None:
            rc, ra = cols.range, cols.range_angle
            if offsets is None:
                it, conv, nis = column_event(
                    st.x, st.P, st.t, t_ev, s, m, meas, consts[code], rc, None, ra, fs, out
                )
            else:
                it, conv, nis = offset_range_event(st.x, st.P, st.t, t_ev, s, m, meas, consts[code], rc, ra,
                                                   offsets, fs, out)  # fmt: skip
            return it, conv, nis, 0, 0
        res = robust_range_event(st.x, st.P, st.t, t_ev, s, m, tab, consts[code], cols.range, fs, rp,
                                 st.bad_streak, out, buf.scratch, offsets)  # fmt: skip
        return res[0], res[1], res[2], res[3], res[4]
    if code == IMU_CODE:  # (two calls: the column tuples' types differ)
        it, conv, nis = model_event(table, consts, code, st.x, st.P, st.t, t_ev, s, m, meas, cols.imu,
                                    cols.imu_angle, fs, out, buf.mh, buf.mH)  # fmt: skip
        return it, conv, nis, 0, 0
    if code == FLOW_CODE:
        it, conv, nis = model_event(table, consts, code, st.x, st.P, st.t, t_ev, s, m, meas, cols.flow,
                                    cols.flow_angle, fs, out, buf.mh, buf.mH)  # fmt: skip
        return it, conv, nis, 0, 0
    it, conv, nis = event_step(table, model_functions(table), consts, code, t_ev, s, m, tab, fs, st, buf)
    return it, conv, nis, 0, 0


@njit(cache=True, error_model="numpy")
def model_event(table, consts, code, x, P, t_now, t_ev, s, m, meas, cols, angle, fs, out, mh, mH):
    """:func:`column_event` for registered model ``code`` of ``table`` (its evaluate function,
    work arrays ``mh``, ``mH``) on ``cols`` with angle component ``angle``: the IMU's and the
    flow's kernel from Python, with the argument types :func:`run_events` gives it."""
    ext = (model_functions(table)[code], mh, mH)
    return column_event(x, P, t_now, t_ev, s, m, meas, consts[code], cols, ext, angle, fs, out)
