"""Compile the locator's numba kernels in a helper process, beside the simulation's.

On an empty numba cache the first replay of a campaign compiles two independent sets of kernels:
the simulation's (vehicle, link tracer) and the locator's (the filter core: event loop, IEKF,
measurement models). Compiled one after the other they take the sum of their compile times; on
two cores they can take the larger one. :func:`start_locator_compile` forks a helper that runs
every configuration of the campaign on :func:`synthetic_streams` — a few seconds of a tag at rest
among four anchors, with IMU and flow — so that numba compiles the locator's kernels *and saves
them to its cache*, while the caller simulates; after :func:`join_locator_compile` the caller's
own locator calls load those kernels from the cache instead of compiling them. The kernels depend
on the argument types only (dtypes, dimensions, layouts), never on the values, and the synthetic
streams go through the same :func:`~forktrack.estimation.run_locator` code as a simulated run's,
so they reach the same specialisations (``tests/test_precompile.py`` checks this).

Nothing here changes a result: the helper's output is discarded. Where it cannot help (no
``fork`` start method, no writable numba cache) the caller simply compiles as before; a failure in
the helper is silent for the same reason. With a warm cache the helper only loads the kernels
(well under a second, in parallel with the caller's own loading).
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterable

import numpy as np

from .estimation import LinkEvidence, LocatorConfig, parse_config, run_locator
from .estimation.models import registry
from .estimation.smoother import smooth
from .streams import Anchors, FlowStream, ImuStream, RangeStream

#: suffix of a smoothed configuration (as :func:`forktrack.campaign.split_smooth`)
SMOOTH_SUFFIX = "+smooth"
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


def compile_locator(configs: Iterable[str], cfg: LocatorConfig | None = None) -> None:
    """Run every configuration (``+smooth`` ones through the smoother too) once on
    :func:`synthetic_streams`, in this process: numba compiles (or loads) their kernels."""
    anchors, ranges, imu, flow = synthetic_streams()
    zeros = np.zeros(len(ranges))
    evidence = LinkEvidence(zeros, zeros)  # what the classifier configurations receive
    for config in dict.fromkeys(configs):
        smoothed = config.endswith(SMOOTH_SUFFIX)
        name = config[: -len(SMOOTH_SUFFIX)] if smoothed else config
        strategy = parse_config(name)[1]
        ev = evidence if strategy is not None and strategy.classifier else None
        est = run_locator(anchors, ranges, imu, flow, name, cfg, keep_covariance=smoothed, evidence=ev)
        if smoothed:
            smooth(est)


def _compile_quietly(configs: tuple[str, ...], cfg: LocatorConfig | None) -> None:
    try:
        compile_locator(configs, cfg)
    except Exception:  # a warm-up only: the caller compiles whatever this missed
        pass


def start_locator_compile(configs: Iterable[str], cfg: LocatorConfig | None = None):
    """Fork a helper running :func:`compile_locator` (module docstring); returns it, or None
    where the platform has no ``fork`` start method (nothing to gain from a spawned helper: it
    would import everything again)."""
    if "fork" not in mp.get_all_start_methods():
        return None
    registry.model_table()  # built once here (~0.5 s: numba compiles a typed-list append per model)
    helper = mp.get_context("fork").Process(target=_compile_quietly, args=(tuple(configs), cfg), daemon=True)
    helper.start()
    return helper


def join_locator_compile(helper, timeout_s: float = 900.0) -> None:
    """Wait for the helper of :func:`start_locator_compile` (None: nothing to wait for); one
    still running after ``timeout_s`` (a hung fork) is terminated: the caller compiles itself."""
    if helper is None:
        return
    helper.join(timeout_s)
    if helper.is_alive():
        helper.terminate()
        helper.join()
