"""Compile the locator's numba kernels on both cores, beside the simulation's.

On an empty numba cache the first replay of a campaign compiles two independent sets of kernels:
the simulation's (vehicle, link tracer) and the locator's (the filter core: event loop, IEKF,
measurement models). Compiled one after the other they take the sum of their compile times; on
two cores they can take the larger one. The warm-up runs the campaign's configurations on
:func:`synthetic_streams` — a few seconds of a tag at rest among four anchors, with IMU and
flow — so that numba compiles the locator's kernels *and saves them to its cache*; after
:func:`join_locator_compile` the caller's own locator calls load those kernels from the cache
instead of compiling them. The kernels depend on the argument types only (dtypes, dimensions,
layouts), never on the values, and the synthetic streams go through the same
:func:`~forktrack.estimation.locator.prepare_run` code as a simulated run's, so they reach the
same specialisations (``tests/test_precompile.py`` checks this).

The locator's compile is split over the two cores:

- **the helper** (forked by :func:`start_locator_compile`) compiles the IMU's and the flow's
  column kernels (:func:`compile_model_steps`), then waits for the caller's range kernels to be in the
  cache and compiles the event loop itself (:func:`compile_locator`, whose callees it now only
  loads);
- **the caller** (:func:`compile_range_share` → :func:`compile_range_steps`) compiles the range
  model's column kernel and, for robust configurations, the robust update, for each column set
  the configurations use, and the flow screen; it then simulates its first replay.

After :func:`join_locator_compile` the caller's first locator run loads every kernel from the
cache. The loop cannot be compiled before its callees (numba compiles a caller's callees while it
types the caller), hence the order. :func:`compile_locator` alone is the whole warm-up in one
process (tests, and callers without a second core to use).

Nothing here changes a result: the warm-up's output is discarded. Where it cannot help (no
``fork`` start method, no writable numba cache) the caller simply compiles as before; a failure in
the warm-up is silent for the same reason. With a warm cache it only loads the kernels (well
under a second, in parallel with the caller's own loading).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .estimation import LinkEvidence, LocatorConfig, ObsKind, parse_config, run_locator
from .estimation.locator import PreparedRun, prepare_run
from .estimation.models import registry
from .estimation.smoother import smooth
from .estimation.step import FLOW_CODE, IMU_CODE, column_event, model_event, robust_range_event
from .streams import Anchors, FlowStream, ImuStream, RangeStream

#: suffix of a smoothed configuration (as :func:`forktrack.campaign.split_smooth`)
SMOOTH_SUFFIX = "+smooth"
#: the sensors whose streams synthetic_streams has
SYNTHETIC_SENSORS = frozenset({"uwb", "imu", "flow"})
#: synthetic problem: square hall side [m], anchor and tag heights [m], duration [s]
SIDE_M, ANCHOR_Z_M, TAG_Z_M, DURATION_S = 10.0, 2.5, 1.5, 3.0


def synthetic_streams() -> tuple[Anchors, RangeStream, ImuStream, FlowStream]:
    """A tag at rest at (4, 3, 1.5) m among four corner anchors: exact ranges at 10 Hz (one
    cycle, seq, per stamp), a level IMU at 100 Hz (specific force +g on z) and flow at 10 Hz
    (0.1 s intervals, 0.3 m above the floor, quality 255)."""
    corners = np.array([[0.0, 0.0], [SIDE_M, 0.0], [SIDE_M, SIDE_M], [0.0, SIDE_M]])
    xyz = np.column_stack([corners, np.full(4, ANCHOR_Z_M)])
    anchors = Anchors(np.array(["1", "2", "3", "4"]), xyz[:, 0], xyz[:, 1], xyz[:, 2])
    t_u = np.arange(0.0, DURATION_S, 0.1)
    n, m = t_u.shape[0], xyz.shape[0]
    d = np.linalg.norm(xyz - np.array([4.0, 3.0, TAG_Z_M]), axis=1)
    ranges = RangeStream(
        np.repeat(t_u, m), np.tile(anchors.anchor_id, n), np.tile(d, n), np.full(n * m, -80.0),
        np.repeat(np.arange(n), m), np.zeros(n * m, dtype=np.int64),
    )  # fmt: skip
    t_i = np.arange(0.005, DURATION_S, 0.01)
    z = np.zeros(t_i.shape[0])
    imu = ImuStream(t_i, z, z, np.full(t_i.shape[0], 9.81), z, z, z, z)
    t_f = np.arange(0.15, DURATION_S, 0.1)
    k = t_f.shape[0]
    zf = np.zeros(k)
    flow = FlowStream(
        t_f, np.full(k, 0.1), zf, zf, zf, zf, zf, np.full(k, 0.3), np.full(k, 255, dtype=np.int64)
    )
    return anchors, ranges, imu, flow


def _runs(configs: Iterable[str], cfg: LocatorConfig | None):
    """(configuration without ``+smooth``, smoothed?, evidence or None) of each distinct
    configuration that :func:`synthetic_streams` can run (its sensors among ``uwb``, ``imu``,
    ``flow``: the streams it has; any other configuration compiles when it first runs)."""
    zeros = np.zeros(len(synthetic_streams()[1]))
    evidence = LinkEvidence(zeros, zeros)  # what the classifier configurations receive
    for config in dict.fromkeys(configs):
        smoothed = config.endswith(SMOOTH_SUFFIX)
        name = config[: -len(SMOOTH_SUFFIX)] if smoothed else config
        sensors, strategy = parse_config(name)
        if not set(sensors) <= SYNTHETIC_SENSORS:
            continue
        yield name, smoothed, evidence if strategy is not None and strategy.classifier else None


def compile_locator(configs: Iterable[str], cfg: LocatorConfig | None = None) -> None:
    """Run every configuration (``+smooth`` ones through the smoother too) once on
    :func:`synthetic_streams`, in this process: numba compiles (or loads) their kernels."""
    anchors, ranges, imu, flow = synthetic_streams()
    for name, smoothed, ev in _runs(configs, cfg):
        est = run_locator(anchors, ranges, imu, flow, name, cfg, keep_covariance=smoothed, evidence=ev)
        if smoothed:
            smooth(est)


def _prepared(name: str, cfg: LocatorConfig | None, evidence, keep_covariance: bool) -> PreparedRun:
    anchors, ranges, imu, flow = synthetic_streams()
    run = prepare_run(anchors, ranges, imu, flow, name, cfg, evidence=evidence,
                      keep_covariance=keep_covariance)  # fmt: skip
    assert isinstance(run, PreparedRun), "the synthetic streams initialise"
    return run


def _first_event(ev, code: int) -> int | None:
    """Index of the first event of model ``code`` in the run's events ``ev``, or None."""
    at = np.flatnonzero(ev.code == code)
    return int(at[0]) if at.shape[0] else None


def compile_model_steps(configs: Iterable[str], cfg: LocatorConfig | None = None) -> None:
    """Compile (or load) the IMU's and the flow's column kernels (:func:`~.step.model_event`) of
    every configuration that has them, by one event of each on its synthetic run."""
    done: set = set()
    for name, smoothed, evidence in _runs(configs, cfg):
        k = _prepared(name, cfg, evidence, smoothed).kernel
        ev, tab, buf, st, cols = k.ev, k.tab, k.buf, k.st, k.cols
        meas, out = (tab.y, tab.var, tab.aux), (buf.xo, buf.Po, buf.nu, buf.rw)
        models = ((IMU_CODE, cols.imu, cols.imu_angle), (FLOW_CODE, cols.flow, cols.flow_angle))
        for code, kcols, angle in models:
            e = _first_event(ev, code)
            if e is not None and (code, len(kcols)) not in done:
                model_event(k.table, k.consts, ev.code[e], st.x, st.P, st.t, ev.t[e], ev.start[e],
                            ev.count[e], meas, kcols, angle, k.fs, out, buf.mh, buf.mH)  # fmt: skip
                done.add((code, len(kcols)))


def compile_range_steps(configs: Iterable[str], cfg: LocatorConfig | None = None) -> None:
    """Compile (or load) the range kernels of every configuration — plain or robust, for its
    range columns — by one range event of each synthetic run, with the event loop's types."""
    for name, smoothed, evidence in _runs(configs, cfg):
        k = _prepared(name, cfg, evidence, smoothed).kernel
        ev, tab, buf, st = k.ev, k.tab, k.buf, k.st
        e = _first_event(ev, int(ObsKind.RANGE))
        t, s, m = ev.t[e], ev.start[e], ev.count[e]
        consts = k.consts[int(ObsKind.RANGE)]
        out = (buf.xo, buf.Po, buf.nu, buf.rw)
        if k.rp is None:
            column_event(st.x, st.P, st.t, t, s, m, (tab.y, tab.var, tab.aux), consts, k.cols.range, None,
                         k.cols.range_angle, k.fs, out)  # fmt: skip
        else:
            robust_range_event(st.x, st.P, st.t, t, s, m, tab, consts, k.cols.range, k.fs, k.rp,
                               st.bad_streak, out, buf.scratch, k.offsets)  # fmt: skip


@dataclass(frozen=True)
class WarmUp:
    """The forked warm-up helper and the event the caller sets when its own share is compiled."""

    process: object  #: multiprocessing.Process
    range_done: object  #: multiprocessing.Event


def _helper(configs: tuple[str, ...], cfg: LocatorConfig | None, range_done, timeout_s: float) -> None:
    try:
        compile_model_steps(configs, cfg)
        # the loop loads its callees from the cache only once the caller's range kernels are in it
        range_done.wait(timeout_s)
        compile_locator(configs, cfg)
    except Exception:  # a warm-up only: the caller compiles whatever this missed
        pass


def start_locator_compile(configs: Iterable[str], cfg: LocatorConfig | None = None,
                          timeout_s: float = 900.0) -> WarmUp | None:  # fmt: skip
    """Fork the helper (module docstring): the IMU's and flow's kernels
    (:func:`compile_model_steps`), then — once the caller's :func:`compile_range_share` is done —
    the event loop itself (:func:`compile_locator`). Returns it, or None where the platform has
    no ``fork`` start method (nothing to gain from a spawned helper: it would import everything
    again)."""
    if "fork" not in mp.get_all_start_methods():
        return None
    registry.model_table()  # built once here (~0.5 s: numba compiles a typed-list append per model)
    ctx = mp.get_context("fork")
    range_done = ctx.Event()
    process = ctx.Process(target=_helper, args=(tuple(configs), cfg, range_done, timeout_s), daemon=True)
    process.start()
    return WarmUp(process, range_done)


def compile_range_share(configs: Iterable[str], cfg: LocatorConfig | None = None,
                        warm_up: WarmUp | None = None) -> None:  # fmt: skip
    """The caller's share of the warm-up, while the helper compiles the IMU's and flow's kernels:
    :func:`compile_range_steps`, silently (a failure here only leaves the kernels to compile when
    the locator first runs); then tells ``warm_up``'s helper that they are in the cache."""
    try:
        compile_range_steps(configs, cfg)
    except Exception:
        pass
    finally:
        if warm_up is not None:
            warm_up.range_done.set()


def join_locator_compile(helper, timeout_s: float = 900.0) -> None:
    """Wait for the helper of :func:`start_locator_compile` (a :class:`WarmUp`, a process, or
    None: nothing to wait for); one still running after ``timeout_s`` (a hung fork) is
    terminated: the caller compiles itself."""
    if helper is None:
        return
    process = helper.process if isinstance(helper, WarmUp) else helper
    process.join(timeout_s)
    if process.is_alive():
        process.terminate()
        process.join()
