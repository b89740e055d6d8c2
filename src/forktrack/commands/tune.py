"""``forktrack tune``: choose the locator's noise and robust parameters on tuning seeds only.

Protocol (issue 11, "parameters are never tuned on the seed a reported figure comes from"):

1. **Seeds.** A replay r of scenario s under root seed S draws its streams from
   ``SeedSequence(S, spawn_key=(crc32(s), r))`` (:func:`forktrack.campaign.run_seed_sequence`).
   The *reserved* roots are the paper campaign's seed (2019), every given scenario's
   ``campaign.seed`` and the held-out seed; tuning seeds must avoid them, and
   :func:`check_disjoint` verifies it on the generated states: no tuning replay's 128-bit
   SeedSequence state equals the state of any reserved replay r < :data:`RESERVED_RUNS` — checked,
   not hoped.
2. **Objective.** For a parameter set θ, each (scenario, config) cell is the pooled position MAE
   [m] over the tuning replays (every configuration scored at the UWB cycles, as the campaign does;
   :func:`forktrack.campaign.evaluate_config`). ``objective="mean"`` minimises the mean of the
   cells [m]; ``objective="relative"`` the mean of each cell's MAE divided by the defaults' MAE on
   the same replays, so that every cell weighs alike (a 0.3 m cell of NLOS-dominated A no longer
   outweighs a 0.05 m cell of B). The reported tuning scores are the mean MAE [m] either way.
3. **Search.** optuna's TPE sampler (seeded, sequential trials, so the same arguments give the
   same trials) over the table :data:`SEARCH_SPACE` of ``LocatorConfig`` / ``RobustConfig`` fields
   (log-uniform for scales, integers for counts; χ² probabilities as −log₁₀(1 − p)). The first
   trial is the current defaults, so the result is never worse than them on the tuning seeds.
4. **Held-out.** The best θ and the defaults are both scored on ``holdout_runs`` replays of the
   held-out seed (default 2019: the reporting campaign's own replays, which tuning never saw).

With ``calibrate=True`` the noise parameters are not searched: before the search they are
calibrated for consistency on replay 0 of the same tuning seeds
(:mod:`forktrack.commands.noise_calibration`: measured at the truth, or matched so that the NIS
and NEES per degree of freedom are 1), and the search runs over the remaining (robust) fields on
top of them; the calibrated fields are refused in ``params``.

The output is a ``locator:`` YAML mapping (``LocatorConfig`` field → value, nested ``robust:`` for
``RobustConfig``) with the provenance in comments, and a JSON report next to it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..campaign import (
    correct_range_bias,
    evaluate_config,
    locator_config_for,
    run_seed_sequence,
    validate_configs,
)
from ..errors import ForktrackError
from ..estimation import LocatorConfig, RobustConfig, parse_config
from ..io.atomic import atomic_write_text
from ..scenario import load_scenario
from ..simulation import simulate_run
from .noise_calibration import CALIBRATED_FIELDS, CONSISTENCY_SCENARIO, Calibration, calibrate_noise

#: the paper campaign's root seed (README, ``forktrack paper``): reserved for reporting
PAPER_SEED = 2019
#: tuning objectives (module docstring, step 2)
OBJECTIVES = ("mean", "relative")
#: reserved replays per reserved root seed that the disjointness check enumerates
RESERVED_RUNS = 1000


@dataclass(frozen=True)
class Param:
    """One tuned field: ``robust.huber_k`` is a RobustConfig field. ``kind``: "log" (log-uniform
    float), "float", "int", or "prob" (a probability p searched as −log₁₀(1 − p) in [low, high])."""

    name: str
    kind: str
    low: float
    high: float
    robust_only: bool = False
    sensor: str = "uwb"  #: tuned only when a configuration uses this sensor


SEARCH_SPACE: tuple[Param, ...] = (
    Param("range_sigma_m", "log", 0.03, 0.5),
    Param("jerk_sigma", "log", 0.02, 4.0),
    Param("yaw_accel_density", "log", 1e-4, 1.0, sensor="imu"),
    Param("imu_accel_sigma_mps2", "log", 0.02, 2.0, sensor="imu"),
    Param("imu_yaw_sigma_rad", "log", 0.002, 0.3, sensor="imu"),
    Param("imu_gyro_sigma_radps", "log", 2e-4, 0.05, sensor="imu"),
    Param("flow_velocity_sigma_mps", "log", 0.001, 0.3, sensor="flow"),
    Param("flow_yaw_rate_sigma_radps", "log", 1e-3, 0.2, sensor="flow"),
    Param("flow_angular_sigma_rad", "log", 2e-4, 5e-3, sensor="flow"),
    Param("flow_min_quality", "int", 1, 160, sensor="flow"),
    Param("flow_outlier_sigmas", "float", 2.0, 8.0, sensor="flow"),
    Param("robust.huber_k", "float", 1.0, 4.0, robust_only=True),
    Param("robust.loo_probability", "prob", 1.0, 5.0, robust_only=True),
    Param("robust.gate_probability", "prob", 1.0, 5.0, robust_only=True),
    Param("robust.reopen_cycles", "int", 1, 20, robust_only=True),
)


def _field_names(cls) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def search_space(
    names: Sequence[str] | None,
    robust: bool,
    sensors: frozenset[str] = frozenset({"uwb", "imu", "flow"}),
    calibrated: Sequence[str] = (),
) -> tuple[Param, ...]:
    """The tuned parameters: ``names``, or by default those of :data:`SEARCH_SPACE` that matter to
    the configurations (robust ones when one has a robust strategy, IMU / flow ones when one uses
    that sensor) and are not ``calibrated``. Unknown or calibrated names raise ``ForktrackError``."""
    table = {p.name: p for p in SEARCH_SPACE}
    if names is None:
        wanted = [p for p in SEARCH_SPACE if (robust or not p.robust_only) and p.sensor in sensors]
        chosen = [p for p in wanted if p.name not in calibrated]
    else:
        unknown = [n for n in names if n not in table]
        if unknown:
            raise ForktrackError(f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(table)}",
                                 field="--params")  # fmt: skip
        clash = [n for n in names if n in calibrated]
        if clash:
            raise ForktrackError(f"{', '.join(clash)} are calibrated for consistency (--calibrate), "
                                 "not searched", field="--params")  # fmt: skip
        chosen = [table[n] for n in names]
    for p in chosen:  # the table must follow the locator's dataclasses
        cls, field = (RobustConfig, p.name[7:]) if p.name.startswith("robust.") else (LocatorConfig, p.name)
        if field not in _field_names(cls):
            raise ForktrackError(f"{p.name} is not a field of {cls.__name__}", field="--params")
    return tuple(chosen)


def default_value(p: Param) -> float:
    """The current default of a tuned field (LocatorConfig(), its ``robust`` for robust.*)."""
    if p.name.startswith("robust."):
        return getattr(LocatorConfig().robust, p.name[7:])
    return getattr(LocatorConfig(), p.name)


def apply_params(base: LocatorConfig, values: dict[str, float]) -> LocatorConfig:
    """``base`` with the tuned fields replaced (``robust.<field>`` goes to the RobustConfig)."""
    top = {k: v for k, v in values.items() if not k.startswith("robust.")}
    rob = {k[7:]: v for k, v in values.items() if k.startswith("robust.")}
    robust = dataclasses.replace(base.robust, **rob) if rob else base.robust
    return dataclasses.replace(base, **top, robust=robust)


def check_disjoint(
    tuning_seeds: Sequence[int], runs: int, reserved_seeds: Sequence[int], scenario_names: Sequence[str]
) -> None:
    """Raise ``ForktrackError`` if a tuning replay shares a root seed or a generated seed state with
    any reserved replay (root in ``reserved_seeds``, run index < :data:`RESERVED_RUNS`)."""
    clash = sorted(set(tuning_seeds) & set(reserved_seeds))
    if clash:
        raise ForktrackError(f"tuning seed(s) {clash} are reserved for reporting (reserved: "
                             f"{sorted(set(reserved_seeds))})", field="--seeds")  # fmt: skip
    reserved = {
        tuple(run_seed_sequence(s, name, r).generate_state(4))
        for s in set(reserved_seeds)
        for name in scenario_names
        for r in range(RESERVED_RUNS)
    }
    for s in tuning_seeds:
        for name in scenario_names:
            for r in range(runs):
                if tuple(run_seed_sequence(s, name, r).generate_state(4)) in reserved:
                    raise ForktrackError(f"tuning replay {r} of seed {s} ({name}) draws the streams of a "
                                         "reserved replay", field="--seeds")  # fmt: skip


@lru_cache(maxsize=256)
def _replay(scenario: str, seed: int, run: int):
    """One simulated replay and its bias-corrected ranges (memoised: every trial reuses them)."""
    loaded = load_scenario(scenario)
    sim = simulate_run(loaded, run_seed_sequence(seed, loaded.name, run))
    return loaded, sim, correct_range_bias(sim.ranges, sim.profile)


def replay_errors(scenario: str, seed: int, run: int, config: str, cfg: LocatorConfig) -> np.ndarray:
    """Position errors [m] of ``config`` with locator parameters ``cfg`` on one replay."""
    loaded, sim, ranges = _replay(scenario, seed, run)
    cfg = locator_config_for(loaded.scenario, cfg)
    return evaluate_config(sim, ranges, config, cfg, False).errors_m


def score(
    scenarios: Sequence[str],
    configs: Sequence[str],
    seeds: Sequence[int],
    runs: int,
    cfg: LocatorConfig,
    pool: Executor | None = None,
) -> tuple[float, dict[str, dict[str, float]]]:
    """(mean over scenario × config of the pooled MAE, {scenario: {config: MAE}}); the replays run
    in ``pool`` if given (results do not depend on it)."""
    tasks = [(s, seed, r, c) for s in scenarios for c in configs for seed in seeds for r in range(runs)]
    args = [list(col) for col in zip(*tasks, strict=True)] + [[cfg] * len(tasks)]
    errs = list(pool.map(replay_errors, *args)) if pool is not None else list(map(replay_errors, *args))
    table: dict[str, dict[str, float]] = {}
    per_cell = len(seeds) * runs
    for i, (s, _, _, c) in enumerate(tasks[::per_cell]):
        cell = errs[i * per_cell : (i + 1) * per_cell]
        table.setdefault(load_scenario(s).name, {})[c] = float(np.concatenate(cell).mean())
    return float(np.mean([v for row in table.values() for v in row.values()])), table


def _suggest(trial, p: Param) -> float:
    if p.kind == "log":
        return trial.suggest_float(p.name, p.low, p.high, log=True)
    if p.kind == "float":
        return trial.suggest_float(p.name, p.low, p.high)
    if p.kind == "int":
        return trial.suggest_int(p.name, int(p.low), int(p.high))
    return 1.0 - 10.0 ** -trial.suggest_float(p.name, p.low, p.high)  # "prob"


def _as_trial_value(p: Param, v: float) -> float:
    """A default value in the sampler's coordinates (for the enqueued first trial)."""
    if p.kind == "prob":
        return float(np.clip(-math.log10(max(1.0 - v, 1e-12)), p.low, p.high))
    return float(np.clip(v, p.low, p.high)) if p.kind != "int" else int(np.clip(v, p.low, p.high))


@dataclass(frozen=True)
class TuneResult:
    params: dict[str, float]  #: best values by field name (``robust.<field>`` for RobustConfig)
    config: LocatorConfig
    tuning_score_m: float
    default_tuning_score_m: float
    holdout_score_m: float
    default_holdout_score_m: float
    holdout_table: dict[str, dict[str, float]]
    default_holdout_table: dict[str, dict[str, float]]
    trials: list[dict]
    provenance: dict
    calibration: Calibration | None = None  #: the noise calibration (``calibrate=True``)


def tune(
    scenarios: Sequence[str],
    *,
    configs: Sequence[str],
    trials: int,
    seeds: Sequence[int],
    runs: int = 1,
    holdout_seed: int = PAPER_SEED,
    holdout_runs: int = 10,
    sampler_seed: int = 0,
    params: Sequence[str] | None = None,
    workers: int = 1,
    objective: str = "mean",
    progress: Callable[[int, int, float], None] | None = None,
    calibrate: bool = False,
) -> TuneResult:
    """Run the protocol of the module docstring and return the best parameters with both scores."""
    if trials < 1 or runs < 1 or holdout_runs < 1:
        raise ForktrackError("trials, runs and holdout runs must be >= 1", field="--trials")
    if objective not in OBJECTIVES:
        raise ForktrackError(
            f"must be one of {', '.join(OBJECTIVES)}, got {objective!r}", field="--objective"
        )
    if not seeds:
        raise ForktrackError("no tuning seed given", field="--seeds")
    configs = validate_configs(configs)
    loaded = [load_scenario(s) for s in scenarios]
    names = [ls.name for ls in loaded]
    reserved = {PAPER_SEED, holdout_seed, *(ls.scenario.campaign.seed for ls in loaded)}
    check_disjoint(seeds, runs, sorted(reserved), names)
    parsed = [parse_config(c) for c in configs]
    used = frozenset().union(*(sensors for sensors, _ in parsed))
    robust = any(strategy is not None for _, strategy in parsed)
    space = search_space(
        params, robust=robust, sensors=used, calibrated=CALIBRATED_FIELDS if calibrate else ()
    )
    cal = None
    start = LocatorConfig()
    if calibrate:
        stage2 = CONSISTENCY_SCENARIO if CONSISTENCY_SCENARIO in names else scenarios[0]
        cal = calibrate_noise(scenarios, seeds, consistency_scenario=stage2)
        start = dataclasses.replace(start, **cal.values)
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        base = score(scenarios, configs, seeds, runs, start, pool) if objective == "relative" else None

        def evaluate(cfg: LocatorConfig) -> tuple[float, float]:
            mae, table = score(scenarios, configs, seeds, runs, cfg, pool)
            if base is None:
                return mae, mae
            ratios = [v / base[1][s][c] for s, row in table.items() for c, v in row.items()]
            return float(np.mean(ratios)), mae

        study = _run_study(space, trials, sampler_seed, evaluate, progress, start)
        best = {**(cal.values if cal else {}), **study.best_trial.user_attrs["values"]}
        cfg = apply_params(LocatorConfig(), best)
        hold, hold_table = score(scenarios, configs, [holdout_seed], holdout_runs, cfg, pool)
        dhold, dhold_table = score(scenarios, configs, [holdout_seed], holdout_runs, LocatorConfig(), pool)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    history = [{"number": t.number, "objective": t.value, "score_m": t.user_attrs.get("mae_m", math.inf),
                **t.user_attrs.get("values", {})} for t in study.trials]  # fmt: skip
    prov = dict(scenarios=names, configs=list(configs), trials=trials, tuning_seeds=list(seeds),
                runs_per_seed=runs, holdout_seed=holdout_seed, holdout_runs=holdout_runs, objective=objective,
                sampler="optuna TPE", sampler_seed=sampler_seed, reserved_seeds=sorted(reserved),
                calibrated=sorted(cal.values) if cal else [])  # fmt: skip
    tuned_mae, default_mae = study.best_trial.user_attrs["mae_m"], study.trials[0].user_attrs["mae_m"]
    return TuneResult(best, cfg, float(tuned_mae), float(default_mae), hold, dhold, hold_table, dhold_table,
                      history, prov, cal)  # fmt: skip


def _run_study(space, trials: int, sampler_seed: int, objective_of_cfg, progress, start: LocatorConfig):
    """A seeded TPE study over ``space`` on top of ``start``; trial 0 is the current defaults of the
    searched fields. ``objective_of_cfg(cfg)`` gives (value minimised, mean MAE [m])."""
    try:
        import optuna
    except ImportError:
        raise ForktrackError("forktrack tune needs optuna: install the 'fit' extra") from None

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=sampler_seed))
    study.enqueue_trial({p.name: _as_trial_value(p, default_value(p)) for p in space})

    def objective(trial) -> float:
        values = {p.name: _suggest(trial, p) for p in space}
        trial.set_user_attr("values", values)
        try:
            cfg = apply_params(start, values)
        except ForktrackError:
            return float("inf")
        value, mae = objective_of_cfg(cfg)
        trial.set_user_attr("mae_m", mae)
        if progress:
            progress(trial.number + 1, trials, mae)
        return value

    study.optimize(objective, n_trials=trials)
    return study


def locator_yaml(result: TuneResult) -> str:
    """The ``locator:`` YAML of a tuning result (field → value, nested ``robust:``), provenance in
    comments."""
    import yaml

    top = {k: _plain(v) for k, v in result.params.items() if not k.startswith("robust.")}
    rob = {k[7:]: _plain(v) for k, v in result.params.items() if k.startswith("robust.")}
    body = dict(top, robust=rob) if rob else top
    p = result.provenance
    head = [
        "# Locator parameters chosen by `forktrack tune` (optuna TPE) on tuning seeds only.",
        f"# scenarios: {', '.join(p['scenarios'])}; configurations: {', '.join(p['configs'])}",
        f"# tuning seeds {p['tuning_seeds']} x {p['runs_per_seed']} replays, {p['trials']} trials, "
        f"objective {p['objective']}, sampler seed {p['sampler_seed']}; reserved (never tuned on): "
        f"{p['reserved_seeds']}",
        f"# tuning MAE {result.tuning_score_m:.4f} m (defaults {result.default_tuning_score_m:.4f} m); "
        f"held-out seed {p['holdout_seed']} x {p['holdout_runs']} replays: {result.holdout_score_m:.4f} m "
        f"(defaults {result.default_holdout_score_m:.4f} m)",
    ]
    cal = result.calibration
    if cal is not None:
        c = cal.consistency
        head += [
            f"# calibrated for consistency on replay 0 of seeds {cal.seeds} (not searched): "
            f"{', '.join(sorted(cal.values))}",
            f"# per degree of freedom at the result: NIS range {c['range_per_dof']:.3f}, flow "
            f"{c['flow_per_dof']:.3f}, IMU {c['imu_per_dof']:.3f}; NEES accel {c['accel_per_dof']:.3f}, "
            f"vel {c['vel_per_dof']:.3f}, pos {c['pos_per_dof']:.2f}",
        ]
    return "\n".join(head) + "\n" + yaml.safe_dump({"locator": body}, sort_keys=True)


def _plain(v):
    return int(v) if isinstance(v, int | np.integer) else float(v)


def write_tune_outputs(result: TuneResult, out: Path) -> Path:
    """Write the ``locator:`` YAML to ``out`` and the JSON report next to it (``<out>.json``)."""
    atomic_write_text(out, locator_yaml(result))
    report = out.with_name(out.name + ".json")
    atomic_write_text(report, json.dumps(report_dict(result), indent=2) + "\n")
    return report


def report_dict(result: TuneResult) -> dict:
    return dict(
        provenance=result.provenance,
        params={k: _plain(v) for k, v in result.params.items()},
        tuning_score_m=result.tuning_score_m,
        default_tuning_score_m=result.default_tuning_score_m,
        holdout_score_m=result.holdout_score_m,
        default_holdout_score_m=result.default_holdout_score_m,
        holdout_mae_m=result.holdout_table,
        default_holdout_mae_m=result.default_holdout_table,
        trials=result.trials,
        calibration=None if result.calibration is None else dataclasses.asdict(result.calibration),
    )
