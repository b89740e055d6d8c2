"""Monte Carlo campaigns (paper §6.3): replays × sensor configurations × scenarios, in parallel.

Each run replays the scenario's route once — fresh actuation and sensor noise from the seed tree —
simulates the streams once and feeds the *same* streams to every locator configuration, as the
paper's second step did with its recorded ROS logs.

Seed tree: run r of scenario s draws from ``SeedSequence(seed, spawn_key=(crc32(s), r))``: the
streams of a run depend only on the campaign seed, the scenario name and the run index — not on
the number of runs, the other scenarios or the number of worker processes.

Evaluation: :func:`forktrack.evaluation.score` with the ``uwb-updates`` rule — every configuration
is scored at the same instants, the UWB cycles after the locator has initialised (the estimate
right after each UWB update), against truth interpolated there; so a configuration that updates
more often is not scored on more (easier) samples. Coverage is pooled over runs (covered truth
stamps / truth stamps in the range log's span). MAE and its 95 %
CI follow :func:`forktrack.metrics.summarize` (pooled MAE; Student-t interval of the per-run MAEs).

Robust configurations (``<sensors>+<strategy>``, docs/nlos.md) run on the same streams. Their range
screening is scored against the truth ``link_class`` column (:func:`screening_summary`): the
fraction of NLOS-hard ranges *caught* (rejected, or weight < DOWNWEIGHT_LEVEL) and of LOS ranges
wrongly caught. ``+oracle`` configurations feed the truth classes as classifier evidence (an
oracle classifier: an upper bound, not a deployable result) and correct NLOS-soft ranges with the
profile's NLOS-soft offset curve instead of the LOS one.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .channel import ChannelProfile, invert_offset
from .errors import ForktrackError
from .estimation import (
    SENSOR_CONFIGS,
    LinkEvidence,
    LocatorConfig,
    ObsKind,
    RangeStatus,
    parse_config,
    run_locator,
)
from .estimation.robust import DOWNWEIGHT_LEVEL, ROBUST_STRATEGIES
from .estimation.smoother import smooth
from .evaluation import UWB_UPDATES, Coverage, Track, score
from .locator_config import locator_config_for
from .metrics import RunMetrics, summarize
from .precompile import compile_range_share, join_locator_compile, start_locator_compile
from .scenario import LoadedScenario, load_scenario
from .simulation import SimulatedRun, simulate_run
from .streams import LINK_CLASS_NAMES, LinkClass, RangeStream

#: configurations whose state observes the heading (UWB alone cannot: paper §7; the truck's speed
#: along its heading ties the heading to the UWB velocity)
HEADING_SENSORS = frozenset({"imu", "flow", "odom"})
#: the evaluation rule of simulated runs (forktrack.evaluation): the paper's UWB cycles
SIMULATED_RULE = UWB_UPDATES


def stream_span(stream) -> tuple[float, float]:
    """(first, last) stamp [s] of a stream's rows (its ``t_s`` need not be sorted)."""
    t = np.asarray(stream.t_s, dtype=float)
    if t.shape[0] == 0:
        raise ForktrackError("the range log has no rows", field="ranges")
    return float(t.min()), float(t.max())


def run_seed_sequence(seed: int, scenario_name: str, run: int) -> np.random.SeedSequence:
    """The seed of one replay: independent of run count, scenario order and worker count."""
    return np.random.SeedSequence(seed, spawn_key=(zlib.crc32(scenario_name.encode("utf-8")), run))


def correct_range_bias(ranges: RangeStream, profile: ChannelProfile) -> RangeStream:
    """Paper §4.2 range-bias correction: each range r is replaced by the distance L that solves
    L + offset_LOS(L) = r on the profile's LOS curve (the locator does not know a link's class,
    so every range is corrected as LOS — what a deployed system does)."""
    if len(ranges) == 0:
        return ranges
    los = np.full(len(ranges), int(LinkClass.LOS))
    corrected = invert_offset(profile, los, ranges.range_m)
    bad = ~np.isfinite(corrected)
    corrected = np.where(bad, ranges.range_m, corrected)
    return dataclasses.replace(ranges, range_m=np.asarray(corrected, dtype=float))


@dataclass(frozen=True)
class ConfigRun:
    """One configuration's result on one run."""

    errors_m: np.ndarray  #: position errors at the evaluation instants
    heading_errors_rad: np.ndarray | None
    metrics: RunMetrics
    trajectory_xy: np.ndarray | None  #: (K, 2) estimates at the evaluation instants (kept runs only)
    counts: dict[str, int]
    coverage: Coverage  #: truth stamps in the range log's span covered by the estimate


@dataclass(frozen=True)
class RunResult:
    scenario: str
    run: int
    link_counts: np.ndarray  #: (4,) link-cycles per class over all anchors
    configs: dict[str, ConfigRun]
    truth_xy: np.ndarray | None  #: (K, 2) truth at the simulation step (kept runs only)


#: screening counters per link class added to ConfigRun.counts of robust configurations
SCREEN_KEYS = ("used", "rejected", "caught")


def _oracle_inputs(run: SimulatedRun, ranges: RangeStream, bias_correction: bool):
    """Truth classes as classifier evidence (oracle); NLOS-soft ranges bias-corrected as NLOS-soft."""
    evidence = LinkEvidence.from_classes(ranges.link_class)
    soft = ranges.link_class == int(LinkClass.NLOS_SOFT)
    return _soft_bias_corrected(run, ranges, soft, bias_correction), evidence


def _soft_bias_corrected(
    run: SimulatedRun, ranges: RangeStream, soft: np.ndarray, enabled: bool
) -> RangeStream:
    """Ranges whose rows ``soft`` are re-corrected on the profile's NLOS-soft offset curve (from the
    raw simulated range) instead of the LOS one; unchanged where the inversion has no solution."""
    if not enabled or not np.any(soft):
        return ranges
    r = np.array(ranges.range_m, dtype=float)
    nlos_soft = np.full(int(soft.sum()), int(LinkClass.NLOS_SOFT))
    corrected = invert_offset(run.profile, nlos_soft, run.ranges.range_m[soft])
    r[soft] = np.where(np.isfinite(corrected), corrected, r[soft])
    return dataclasses.replace(ranges, range_m=r)


def _classifier_inputs(run: SimulatedRun, ranges: RangeStream, bias_correction: bool, cache: dict | None):
    """Evidence of the shipped link classifier (:func:`forktrack.nlos.default_model`) from the
    simulated device features (RSS, first-path power, raw range); ranges it calls NLOS-soft (most
    probable class) are bias-corrected with the NLOS-soft offset curve, as the oracle does. Also
    returns the classifier's confusion counts against the truth link classes (``cls_<true>_<pred>``)."""
    if cache is not None and "cls" in cache:
        proba = cache["cls"]
    else:
        from .nlos import ALL_FEATURES, default_model, feature_matrix

        model = default_model()
        if run.fp_dbm is None:
            raise ForktrackError("the classifier needs first-path power; the run has none", field="config")
        X = feature_matrix(run.ranges.rss_dbm, run.fp_dbm, run.ranges.range_m)
        proba = model.predict_proba(X[:, [ALL_FEATURES.index(f) for f in model.features]])
        if cache is not None:
            cache["cls"] = proba
    evidence = LinkEvidence.from_probabilities(proba)
    ok = np.all(np.isfinite(proba), axis=1)
    pred = np.where(ok, np.argmax(np.where(ok[:, None], proba, 0.0), axis=1), -1)
    soft = pred == int(LinkClass.NLOS_SOFT)
    ranges = _soft_bias_corrected(run, ranges, soft, bias_correction)
    counts = {}
    for a, an in enumerate(LINK_CLASS_NAMES[:3]):
        for b, bn in enumerate(LINK_CLASS_NAMES[:3]):
            counts[f"cls_{an}_{bn}"] = int(np.count_nonzero((ranges.link_class == a) & (pred == b)))
    return ranges, evidence, counts


def _screening_counts(est, link_class: np.ndarray) -> dict[str, int]:
    """Per link class: ranges the robust update saw, rejected, and caught (rejected or weight <
    DOWNWEIGHT_LEVEL). Ranges of the initial fix and unused rows are not counted."""
    st = est.range_status
    seen = (st >= int(RangeStatus.USED)) & (st != int(RangeStatus.INIT))
    rejected = seen & (st != int(RangeStatus.USED))
    caught = rejected | (seen & (est.range_weight < DOWNWEIGHT_LEVEL))
    out = {}
    for code, name in enumerate(LINK_CLASS_NAMES[:3]):
        c = link_class == code
        for key, mask in zip(SCREEN_KEYS, (seen, rejected, caught), strict=True):
            out[f"screen_{name}_{key}"] = int(np.count_nonzero(mask & c))
    return out


#: the suffix that scores a configuration's RTS-smoothed track (forktrack.estimation.smoother)
SMOOTH_SUFFIX = "+smooth"


def split_smooth(config: str) -> tuple[str, bool]:
    """``"uwb+imu+nlos+smooth"`` → (``"uwb+imu+nlos"``, True); any other name → (name, False).
    ``+smooth`` may only end a name: the filter configuration comes first, the smoother runs over
    its whole pass afterwards."""
    if config.endswith(SMOOTH_SUFFIX):
        return config[: -len(SMOOTH_SUFFIX)], True
    return config, False


def evaluate_config(
    run: SimulatedRun,
    ranges: RangeStream,
    config: str,
    cfg: LocatorConfig,
    keep: bool,
    *,
    bias_correction: bool = True,
    cache: dict | None = None,
) -> ConfigRun:
    """Run one locator configuration on a run's streams and score it against truth.

    ``+cls`` configurations get the shipped classifier's evidence (:func:`_classifier_inputs`;
    ``cache``, one dict per run, computes it once for all configurations). ``<config>+smooth``
    scores the RTS-smoothed track of ``<config>`` at the same instants."""
    config, smoothed = split_smooth(config)
    sensors, strategy = parse_config(config)
    evidence = None
    cls_counts: dict[str, int] = {}
    if strategy is not None and strategy.truth_oracle:
        ranges, evidence = _oracle_inputs(run, ranges, bias_correction)
    elif strategy is not None and strategy.evidence_required:
        ranges, evidence, cls_counts = _classifier_inputs(run, ranges, bias_correction, cache)
    odom = run.odom if "odom" in sensors else None
    est = run_locator(run.anchors, ranges, run.imu, run.flow, config, cfg, evidence=evidence, odom=odom,
                      keep_covariance=smoothed)  # fmt: skip
    if not np.any(est.sensor == int(ObsKind.RANGE)):
        raise ForktrackError(f"configuration {config!r} never initialised (no usable window of 3 anchors)")
    if smoothed:
        est = smooth(est)
    track = Track.from_estimate(est, with_yaw=bool(sensors & HEADING_SENSORS))
    scored = score(track, run.truth, rule=SIMULATED_RULE, span_s=stream_span(run.ranges))
    traj = scored.estimate_xy if keep else None
    counts = dict(est.counts)
    if strategy is not None:
        counts.update(_screening_counts(est, ranges.link_class))
        counts.update({f"screen_{k}": v for k, v in cls_counts.items()})
    metrics = RunMetrics.from_errors(scored.errors_m)
    return ConfigRun(scored.errors_m, scored.heading_errors_rad, metrics, traj, counts, scored.coverage)


@lru_cache(maxsize=16)
def _load(scenario: str) -> LoadedScenario:
    return load_scenario(scenario)


def run_one(
    scenario: str, run_index: int, seed: int, configs: tuple[str, ...], bias_correction: bool, keep: bool
) -> RunResult:
    """Simulate replay ``run_index`` of ``scenario`` and evaluate every configuration on it."""
    return evaluate_replay(scenario, run_index, simulate_replay(scenario, run_index, seed), configs,
                           bias_correction, keep)  # fmt: skip


def simulate_replay(scenario: str, run_index: int, seed: int) -> SimulatedRun:
    """The simulated streams of replay ``run_index`` of ``scenario`` (module docstring's seed tree)."""
    loaded = _load(scenario)
    return simulate_run(loaded, run_seed_sequence(seed, loaded.name, run_index))


def evaluate_replay(
    scenario: str, run_index: int, run: SimulatedRun, configs: tuple[str, ...], bias_correction: bool,
    keep: bool,
) -> RunResult:  # fmt: skip
    """Every configuration evaluated on the simulated replay ``run`` of ``scenario``."""
    loaded = _load(scenario)
    ranges = correct_range_bias(run.ranges, run.profile) if bias_correction else run.ranges
    cfg = locator_config_for(loaded.scenario)
    cache: dict = {}
    results = {
        c: evaluate_config(run, ranges, c, cfg, keep, bias_correction=bias_correction, cache=cache)
        for c in configs
    }
    link_counts = np.bincount(run.links.link_class.ravel(), minlength=4).astype(np.int64)
    truth_xy = np.column_stack([run.truth.x_m, run.truth.y_m]) if keep else None
    return RunResult(loaded.name, run_index, link_counts, results, truth_xy)


@dataclass
class ScenarioResult:
    name: str
    loaded: LoadedScenario
    runs: list[RunResult] = field(default_factory=list)

    def link_time_fraction(self) -> dict[str, float]:
        total = np.sum([r.link_counts for r in self.runs], axis=0)
        return {n: float(c / total.sum()) for n, c in zip(LINK_CLASS_NAMES, total, strict=True)}

    def config_summary(self, config: str) -> dict:
        runs = [r.configs[config] for r in self.runs]
        headings = [c.heading_errors_rad for c in runs]
        out = summarize(
            [c.errors_m for c in runs],
            per_run_heading_errors=headings if all(h is not None for h in headings) else None,
        )
        covered = sum(c.coverage.covered for c in runs)
        in_span = sum(c.coverage.truth_in_span for c in runs)
        out["coverage"] = covered / in_span if in_span else 0.0
        return out

    def screening_summary(self, config: str) -> dict | None:
        """Range screening of a robust configuration against the truth link classes, pooled over
        runs: per class the ranges seen, rejected and caught, and the rates
        ``nlos_hard_caught_fraction``, ``nlos_hard_rejected_fraction``, ``los_caught_fraction``
        (wrongly caught LOS ranges), ``los_rejected_fraction``, ``nlos_soft_caught_fraction``.
        None for a configuration without a robust strategy."""
        if parse_config(split_smooth(config)[0])[1] is None:
            return None
        tot = {}
        for r in self.runs:
            for k, v in r.configs[config].counts.items():
                if k.startswith("screen_"):
                    tot[k[len("screen_") :]] = tot.get(k[len("screen_") :], 0) + v
        out: dict = {"counts": tot}
        for name in LINK_CLASS_NAMES[:3]:
            seen = tot.get(f"{name}_used", 0)
            for key in ("caught", "rejected"):
                out[f"{name}_{key}_fraction"] = tot.get(f"{name}_{key}", 0) / seen if seen else None
        cm = [[tot.get(f"cls_{a}_{b}", 0) for b in LINK_CLASS_NAMES[:3]] for a in LINK_CLASS_NAMES[:3]]
        n_cls = sum(map(sum, cm))
        if n_cls:  # classifier transfer: its calls on the simulated ranges vs the truth classes
            out["classifier_accuracy"] = sum(cm[i][i] for i in range(3)) / n_cls
            out["classifier_confusion"] = cm
        return out


@dataclass
class CampaignResult:
    seed: int
    configs: list[str]
    scenarios: dict[str, ScenarioResult]
    bias_correction: bool


def _known(config: str) -> bool:
    try:
        parse_config(split_smooth(config)[0])
    except ForktrackError:
        return False
    return True


def validate_configs(configs: Sequence[str]) -> tuple[str, ...]:
    """Configuration names: a sensor configuration (:data:`SENSOR_CONFIGS`), optionally followed
    by robust strategies (``uwb+nlos``, ``uwb+imu+gate``; docs/nlos.md)."""
    unknown = [c for c in configs if not _known(c)]
    if unknown:
        raise ForktrackError(
            f"unknown configuration(s) {', '.join(unknown)}; known: {', '.join(SENSOR_CONFIGS)}, each "
            f"optionally followed by +<strategy> ({', '.join(ROBUST_STRATEGIES)}) and a final +smooth",
            field="--configs",
        )
    if not configs:
        raise ForktrackError("no configuration given", field="--configs")
    return tuple(dict.fromkeys(configs))


def run_campaign(
    scenarios: Sequence[str],
    *,
    runs: int,
    configs: Sequence[str],
    seed: int,
    workers: int = 1,
    bias_correction: bool = True,
    keep_runs: int = 1,
    progress: Callable[[int, int], None] | None = None,
    dask: str | None = None,
) -> CampaignResult:
    """Run the campaign; ``progress(done, total)`` is called after each finished replay.

    ``workers`` > 1 uses a process pool; ``dask`` (a scheduler address or ``local``) runs the
    replays as Dask tasks instead (:mod:`forktrack.dask_exec`); results depend on neither.
    ``keep_runs`` replays per
    scenario keep their trajectories (for the trajectory figures)."""
    if runs < 1:
        raise ForktrackError(f"must be >= 1, got {runs}", field="--runs")
    configs = validate_configs(configs)
    loaded = {}
    for s in scenarios:
        ls = load_scenario(s)
        if ls.name in loaded:
            raise ForktrackError(f"scenario {ls.name!r} given twice", field="SCENARIO")
        loaded[ls.name] = (s, ls)
    tasks = [
        (ref, r, seed, configs, bias_correction, r < keep_runs)
        for ref, _ in loaded.values()
        for r in range(runs)
    ]
    results = {name: ScenarioResult(name, ls) for name, (_, ls) in loaded.items()}
    if dask is not None:
        from .dask_exec import map_on_dask

        executed = map_on_dask(run_one, tasks, dask, progress)
    else:
        executed = _execute(tasks, workers, progress)
    for res in executed:
        results[res.scenario].runs.append(res)
    for sr in results.values():
        sr.runs.sort(key=lambda r: r.run)
    return CampaignResult(seed, list(configs), results, bias_correction)


def _execute(tasks: list[tuple], workers: int, progress: Callable[[int, int], None] | None):
    total = len(tasks)
    if workers <= 1 or total == 1:
        for i, task in enumerate(tasks):
            yield run_one(*task)
            if progress:
                progress(i + 1, total)
        return
    # The first replay runs here, before the workers fork: it compiles every numba kernel of the
    # replay (or loads it from numba's cache) once, and the forked workers inherit them instead of
    # each compiling (cold) or loading (warm) the same kernels again. Meanwhile a helper compiles
    # the locator's IMU and flow kernels and then its event loop on the other core, while this
    # process compiles the range kernels and simulates (forktrack.precompile).
    scenario, run_index, seed, configs, bias_correction, keep = tasks[0]
    cfg = locator_config_for(_load(scenario).scenario)
    helper = start_locator_compile(configs, cfg)
    compile_range_share(configs, cfg, helper)
    run = simulate_replay(scenario, run_index, seed)
    join_locator_compile(helper)
    yield evaluate_replay(scenario, run_index, run, configs, bias_correction, keep)
    if progress:
        progress(1, total)
    tasks = tasks[1:]
    workers = min(workers, os.cpu_count() or 1, len(tasks))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_fork_context())
    try:
        pending: set[Future] = set()
        it = iter(tasks)
        for task in it:
            pending.add(pool.submit(run_one, *task))
            if len(pending) >= 4 * workers:
                break
        done_count = 1
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                yield fut.result()
                done_count += 1
                if progress:
                    progress(done_count, total)
                nxt = next(it, None)
                if nxt is not None:
                    pending.add(pool.submit(run_one, *nxt))
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _fork_context():
    """The ``fork`` start method where the platform has it (the workers then inherit the parent's
    compiled kernels; Python 3.14 no longer makes it the default on Linux), else the default."""
    if "fork" in mp.get_all_start_methods():
        return mp.get_context("fork")
    return None
