"""Learn a channel profile from measurements: per-class heteroscedastic MLPs chosen by optuna TPE.

As the paper (§3): for each link class, networks of the distance d [m] give the range offset, the
range σ, the RSS mean and the RSS σ; their architecture (layers, neurons, activation) and
regularisation (L2 weight ``lam``) are chosen by Bayesian optimisation. Here, per class and per
quantity y ∈ {range error r − d [m], RSS [dBm]}, one optuna study (TPE sampler, median pruner)
minimises the **grouped cross-validated Gaussian negative log-likelihood** [nats/sample] of the
model y | d ~ N(μ(d), σ(d)²) of :mod:`.mlp` (a mean network, then a log-variance network fitted to
log squared residuals and rescaled to the mean squared residual: the σ curves follow the data's
spread). Folds are drawn by *group* (static set-up), so repeated samples of one placement never
sit on both sides of a fold. The best trial is refitted on all training rows.

Grid tables (profile step, ``linear`` interpolation): offset_c(L) = μ(L) (0 for NLOS-hard by
default, as the paper: the tracer's bounce path supplies the excess; ``path``: μ is the residual
over the path length the replica's tracer gives each NDP placement, :mod:`.replica_paths`); σ, RSS
mean and RSS σ are sampled at L' as the sensor looks them up: value(L') = fit(L' − offset(L'))
(first-order inverse of
L' = L + offset(L)). Outside the data's span the curves are plateaus. ``min_power_dbm`` is the
0.1 % quantile of the measured RSS (floored to 0.5 dB), ``max_range_m`` the longest measured
distance. Classes without data take the ``base`` profile's curves (listed in ``notes``).

Deterministic for a seed: the holdout split, subsampling, TPE and every MLP's initialisation are
seeded from it, trials run sequentially. scikit-learn and optuna are imported only here, lazily.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import DataError
from ..streams import LINK_CLASS_NAMES
from .datasets import MeasurementTable
from .mlp import LOG_VAR_CLIP, gaussian_nll, grid_tables, hetero_predict, net_to_dict
from .profile import CLASS_KEYS, ChannelProfile

QUANTITIES = ("range", "rss")
#: NLOS-hard offset modes: paper's 0 | fitted excess over the direct distance | residual over the
#: traced path (the table's NLOS-hard distances are path lengths, :mod:`.replica_paths`)
NLOS_HARD_OFFSETS = ("zero", "fit", "path")
MIN_CLASS_ROWS = 20
INNER_FOLDS = 3  #: grouped folds of the out-of-group residuals behind the variance network
_LOG_EPS = 1e-4  # added to squared standardised residuals before the log
_ACTIVATIONS = ("tanh", "relu", "logistic")
LAM_MAX = 100.0  #: strongest L2 weight searched (≈ constant curves)
#: the first trial of every study: a small, strongly regularised net (≈ a constant Gaussian), so the
#: chosen model is never worse in CV than the simplest one
SIMPLE_TRIAL = {f"{pre}{k}": v for pre in ("mean_", "var_")
                for k, v in (("layers", 1), ("units", 2), ("activation", "tanh"), ("lam", 10.0))}  # fmt: skip
#: the only trial of ``nlos_hard_curve="constant"``: the strongest L2 weight, constant curves
CONSTANT_TRIAL = {**SIMPLE_TRIAL, "mean_lam": LAM_MAX, "var_lam": LAM_MAX}
Progress = Callable[[str, int, int], None]  # (description, trials done, trials in all) → None


@dataclass(frozen=True)
class FitConfig:
    """Settings of :func:`fit_profile` (distances in m, powers in dBm)."""

    seed: int = 0
    trials: int = 12  #: optuna trials per (class, quantity)
    folds: int = 4  #: grouped CV folds (fewer if a class has fewer groups)
    max_samples: int = 200_000  #: training rows per class (seeded subsample; all if fewer)
    step_m: float = 0.1  #: grid step of the written profile [m]
    max_layers: int = 2
    max_units: int = 16
    max_iter: int = 100  #: L-BFGS iterations per network (more rarely helps: see docs)
    workers: int = 1  #: processes running the (class, quantity) studies
    nlos_hard_offset: str = "zero"  #: "zero" (paper), "fit" (excess over d) or "path" (over traced L)
    path_rule: str = "strongest"  #: with "path": the tracer's rule for the traced L (strongest | first)
    base: str | None = "gtec-2020"  #: profile for classes without data (None: error)
    holdout: float = 0.25  #: fraction of each class's groups held out for `validate`
    min_power_dbm: float | None = None  #: override of the data-derived power floor [dBm]
    max_range_m: float | None = None  #: override of the data-derived usable range [m]
    link_offsets: bool = True  #: two-level model: per-link persistent offset + noise (.link_fit)
    link_correlation_m: float = 1.0  #: correlation length of the per-link field [m]
    #: with "path": NLOS-hard links losing more than a learned threshold timed through the walls
    through_wall: bool = False
    #: NLOS-hard curves: "mlp" (chosen by TPE as the other classes) or "constant" (one strongly
    #: regularised net per quantity, ≈ a constant excess and spread: no dependence on L)
    nlos_hard_curve: str = "mlp"


def _sub_seed(seed: int, *keys: int) -> int:
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1)[0] % (2**31 - 1))


def holdout_groups(table: MeasurementTable, fraction: float, seed: int) -> list[str]:
    """Groups held out of fitting: per class a seeded ⌈fraction · n_groups⌉ (classes with < 4
    groups keep all). Sorted list of group names."""
    held: set[str] = set()
    if fraction <= 0:
        return []
    for c in range(3):
        groups = np.unique(table.group[table.link_class == c])
        if len(groups) < 4:
            continue
        k = min(len(groups) - 2, max(1, math.ceil(fraction * len(groups))))
        rng = np.random.default_rng(_sub_seed(seed, 1, c))
        held.update(str(g) for g in rng.choice(groups, size=k, replace=False))
    return sorted(held)


def _suggest(trial: Any, prefix: str, cfg: FitConfig) -> dict[str, Any]:
    return {
        "layers": trial.suggest_int(f"{prefix}layers", 1, cfg.max_layers),
        "units": trial.suggest_int(f"{prefix}units", 2, cfg.max_units, log=True),
        "activation": trial.suggest_categorical(f"{prefix}activation", _ACTIVATIONS),
        "lam": trial.suggest_float(f"{prefix}lam", 1e-6, LAM_MAX, log=True),
    }


def _mlp(p: dict[str, Any], seed: int, cfg: FitConfig, n: float) -> Any:
    """An MLPRegressor for hyper-parameters ``p``. sklearn divides the L2 term by the sum of the
    sample weights ``n``; ``alpha = lam · n`` makes the penalty ½·lam·‖W‖² independent of n."""
    from sklearn.neural_network import MLPRegressor

    return MLPRegressor(
        hidden_layer_sizes=(int(p["units"]),) * int(p["layers"]),
        activation=p["activation"],
        alpha=float(p["lam"]) * n,
        solver="lbfgs",
        max_iter=cfg.max_iter,
        tol=1e-5,
        random_state=seed,
    )


def _by_point(x: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique (key, x) points: their x, row counts, and the inverse index of every row."""
    _, first, inv, counts = np.unique(
        np.stack([keys, x.astype(str)]) if keys.dtype.kind in "US" else np.stack([keys, x]),
        axis=1, return_index=True, return_inverse=True, return_counts=True,
    )  # fmt: skip
    return x[first], counts.astype(float), inv.ravel()


def fit_net(p: dict, seed: int, cfg: FitConfig, x: np.ndarray, t: np.ndarray, groups: np.ndarray) -> Any:
    """An MLP fitted to targets t (n,) at x (n,): on the per-point means, weighted by counts."""
    from sklearn.exceptions import ConvergenceWarning

    xp, w, inv = _by_point(x, groups)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return _mlp(p, seed, cfg, float(len(x))).fit(xp[:, None], np.bincount(inv, t) / w, sample_weight=w)


def fit_hetero(
    d: np.ndarray, y: np.ndarray, params: dict[str, dict], seed: int, cfg: FitConfig, groups: np.ndarray
) -> dict:
    """Fit the mean and log-variance networks (``params["mean"]``, ``params["log_var"]``) to
    (d [m], y); return the stored model (:mod:`.mlp` format).

    Rows of one group at one distance share x, so each network is fitted to the per-point means
    weighted by the row counts — the same least-squares objective as on the raw rows, in a
    fraction of the time. The log-variance network is fitted to *out-of-group* residuals (mean
    networks refitted on inner grouped folds), so σ(d) is the spread of a new placement about
    μ(d) — within-placement noise plus placement-to-placement (multipath) variation — rather
    than only the within-placement noise that an interpolating mean would leave."""
    x0, sx = float(np.mean(d)), float(np.std(d)) or 1.0
    y0, sy = float(np.mean(y)), float(np.std(y)) or 1.0
    xs, ys = (d - x0) / sx, (y - y0) / sy
    f = fit_net(params["mean"], seed, cfg, xs, ys, groups)
    r = np.empty_like(ys)
    if len(np.unique(groups)) >= 2:
        for tr, te in _folds(groups, INNER_FOLDS):
            fi = fit_net(params["mean"], seed, cfg, xs[tr], ys[tr], groups[tr])
            r[te] = ys[te] - fi.predict(xs[te, None])
    else:
        r = ys - f.predict(xs[:, None])
    g = fit_net(params["log_var"], seed + 1, cfg, xs, np.log(r**2 + _LOG_EPS), groups)
    gx = np.clip(g.predict(xs[:, None]), *LOG_VAR_CLIP)
    gain = float(np.mean(r**2 / np.exp(gx)))
    return {
        "span_m": [float(np.min(d)), float(np.max(d))],
        "x_shift": x0, "x_scale": sx, "y_shift": y0, "y_scale": sy,
        "var_gain": gain if np.isfinite(gain) and gain > 0 else 1.0,
        "mean": net_to_dict(f), "log_var": net_to_dict(g),
    }  # fmt: skip


def _folds(groups: np.ndarray, k: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from sklearn.model_selection import GroupKFold

    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise DataError(f"grouped cross-validation needs ≥ 2 groups (set-ups), got {n_groups}")
    idx = np.arange(len(groups))
    return list(GroupKFold(n_splits=min(k, n_groups)).split(idx, idx, groups))


def cv_nll(d, y, groups, folds, params, seed, cfg, trial=None) -> float:
    """Pooled held-out Gaussian NLL [nats/sample] over ``folds``; reports to an optuna ``trial``
    after each fold (pruning on the running mean)."""
    total, n = 0.0, 0
    for i, (tr, te) in enumerate(folds):
        model = fit_hetero(d[tr], y[tr], params, seed, cfg, groups[tr])
        total += gaussian_nll(y[te], *hetero_predict(model, d[te])) * len(te)
        n += len(te)
        if trial is not None:
            import optuna

            trial.report(total / n, i)
            if trial.should_prune():
                raise optuna.TrialPruned()
    return total / n


def baseline_cv_nll(y: np.ndarray, folds) -> float:
    """Pooled held-out NLL of a constant Gaussian (training fold mean and σ) [nats/sample]."""
    total = sum(gaussian_nll(y[te], np.mean(y[tr]), np.std(y[tr]) or 1e-6) * len(te) for tr, te in folds)
    return total / sum(len(te) for _, te in folds)


def _study(d, y, groups, seed: int, cfg: FitConfig, tick: Callable[[], None],
           constant: bool = False) -> dict[str, Any]:  # fmt: skip
    """One TPE study; the refitted best model with its scores (``constant``: the one trial
    :data:`CONSTANT_TRIAL`)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    folds = _folds(groups, cfg.folds)

    def objective(trial):
        params = {"mean": _suggest(trial, "mean_", cfg), "log_var": _suggest(trial, "var_", cfg)}
        value = cv_nll(d, y, groups, folds, params, seed, cfg, trial)
        return value if np.isfinite(value) else 1e6

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        sampler = optuna.samplers.TPESampler(
            seed=seed, multivariate=True, n_startup_trials=min(6, cfg.trials)
        )
    study = optuna.create_study(
        direction="minimize", sampler=sampler, pruner=optuna.pruners.MedianPruner(n_startup_trials=3)
    )
    study.enqueue_trial(CONSTANT_TRIAL if constant else SIMPLE_TRIAL)
    study.optimize(objective, n_trials=1 if constant else cfg.trials, callbacks=[lambda s, t: tick()])
    bp = study.best_params
    params = {k: {f: bp[f"{pre}{f}"] for f in ("layers", "units", "activation", "lam")}
              for k, pre in (("mean", "mean_"), ("log_var", "var_"))}  # fmt: skip
    states = [t.state.name for t in study.trials]
    return {
        "cv_nll": float(study.best_value),
        "baseline_cv_nll": float(baseline_cv_nll(y, folds)),
        "folds": len(folds),
        "trials": {"complete": states.count("COMPLETE"), "pruned": states.count("PRUNED")},
        "params": params,
        "model": fit_hetero(d, y, params, seed, cfg, groups),
    }


def _study_job(job: tuple, cfg: FitConfig, queue: Any = None) -> dict[str, Any]:
    """Run one study (worker entry point); one BLAS thread (tiny matrices: threads only cost)."""
    from threadpoolctl import threadpool_limits

    key, d, y, groups, seed = job
    constant = key[0] == "nlos_hard" and cfg.nlos_hard_curve == "constant"
    with threadpool_limits(1):
        return _study(
            d, y, groups, seed, cfg, (lambda: queue.put(key)) if queue is not None else lambda: None,
            constant,
        )


def _run_jobs(jobs: list[tuple], cfg: FitConfig, progress: Progress | None) -> list[dict[str, Any]]:
    """All studies, sequentially or in ``cfg.workers`` processes; results in job order (the same
    either way: each study is seeded on its own)."""
    total, done = len(jobs) * cfg.trials, 0

    def report(key) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(f"fit {key[0]} {key[1]}", done, total)

    if cfg.workers <= 1 or len(jobs) == 1:
        q = _LocalQueue(report)
        return [_study_job(j, cfg, q) for j in jobs]
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager, ProcessPoolExecutor(min(cfg.workers, len(jobs)), mp_context=ctx) as ex:
        q = manager.Queue()
        futures = [ex.submit(_study_job, j, cfg, q) for j in jobs]
        while not all(f.done() for f in futures) or not q.empty():
            try:
                report(q.get(timeout=0.2))
            except queue_mod.Empty:
                pass
        return [f.result() for f in futures]


class _LocalQueue:
    def __init__(self, fn) -> None:
        self.put = fn


def _class_jobs(t: MeasurementTable, c: int, cfg: FitConfig) -> tuple[dict[str, Any], list[tuple]]:
    """Summary fields of class c's training rows and its two study jobs (range error, RSS)."""
    rng = np.random.default_rng(_sub_seed(cfg.seed, 2, c))
    idx = np.arange(len(t))
    if len(idx) > cfg.max_samples:
        idx = np.sort(rng.choice(idx, size=cfg.max_samples, replace=False))
    info: dict[str, Any] = {"rows": len(t), "rows_used": len(idx), "groups": len(np.unique(t.group)),
                            "span_m": [float(t.true_dist_m.min()), float(t.true_dist_m.max())]}  # fmt: skip
    jobs = []
    for qi, q in enumerate(QUANTITIES):
        y_all = t.error_m if q == "range" else t.rss_dbm
        sel = idx[np.isfinite(y_all[idx])]
        if len(sel) < MIN_CLASS_ROWS:
            raise DataError(f"class {LINK_CLASS_NAMES[c]}: only {len(sel)} rows with finite {q}")
        key = (LINK_CLASS_NAMES[c], q)
        jobs.append((key, t.true_dist_m[sel], y_all[sel], t.group[sel], _sub_seed(cfg.seed, 3, c, qi)))
    fp = t.fp_dbm - t.rss_dbm
    info["fp_power_offset_db"] = float(np.nanmedian(fp)) if np.isfinite(fp).any() else None
    return info, jobs


def _score_holdout(res: dict[str, Any], held: MeasurementTable, q: str) -> None:
    yh = held.error_m if q == "range" else held.rss_dbm
    ok = np.isfinite(yh)
    res["holdout_rows"] = int(ok.sum())
    res["holdout_nll"] = (
        gaussian_nll(yh[ok], *hetero_predict(res["model"], held.true_dist_m[ok])) if ok.any() else None
    )


def power_floor(t: MeasurementTable, cfg: FitConfig) -> float:
    if cfg.min_power_dbm is not None:
        return float(cfg.min_power_dbm)
    rss = t.rss_dbm[np.isfinite(t.rss_dbm)]
    return math.floor(float(np.quantile(rss, 0.001)) * 2.0) / 2.0


def fit_profile(
    train: MeasurementTable,
    cfg: FitConfig,
    *,
    name: str,
    held: MeasurementTable | None = None,
    held_groups: list[str] | None = None,
    progress: Progress | None = None,
    nlos_hard_geometry: dict[str, Any] | None = None,
    rss_floor_dbm: float | None = None,
) -> ChannelProfile:
    """Fit a :class:`ChannelProfile` to the training rows (``held``: held-out rows, scored only).
    ``nlos_hard_geometry`` (with ``nlos_hard_offset="path"``: the rows' distances are traced path
    lengths) describes that geometry; it is stored in ``extras.nlos_hard_geometry``.
    ``rss_floor_dbm``: the power floor of the measured RSS when ``train``'s RSS is not the measured
    one (fitted net of the interaction loss); default :func:`power_floor` of ``train``."""
    import optuna
    import sklearn

    from .. import __version__
    from . import get_profile

    if cfg.nlos_hard_curve not in ("mlp", "constant"):
        raise DataError(f"must be mlp or constant, got {cfg.nlos_hard_curve!r}", field="--nlos-hard-curve")
    if cfg.nlos_hard_offset not in NLOS_HARD_OFFSETS:
        raise DataError(f"nlos_hard_offset must be zero, fit or path, got {cfg.nlos_hard_offset!r}")
    held = held if held is not None else train.select(np.zeros(len(train), bool))
    present = [c for c in range(3) if np.sum(train.link_class == c) >= MIN_CLASS_ROWS]
    missing = [c for c in range(3) if c not in present]
    if not present:
        raise DataError(f"no class has ≥ {MIN_CLASS_ROWS} measurements")
    if missing and cfg.base is None:
        raise DataError(f"class {LINK_CLASS_NAMES[missing[0]]}: fewer than {MIN_CLASS_ROWS} measurements "
                        "and no base profile for it")  # fmt: skip
    base = get_profile(cfg.base) if missing else None
    fits, jobs = {}, []
    for c in present:
        fits[c], class_jobs = _class_jobs(train.of_class(c), c, cfg)
        jobs += class_jobs
    for job, res in zip(jobs, _run_jobs(jobs, cfg, progress), strict=True):
        c = LINK_CLASS_NAMES.index(job[0][0])
        _score_holdout(res, held.of_class(c), job[0][1])
        fits[c][job[0][1]] = res
    fitted = train.select(np.isin(train.link_class, present))
    max_range = cfg.max_range_m or math.ceil(float(fitted.true_dist_m.max()) / cfg.step_m) * cfg.step_m
    grid = np.arange(round((max_range + 1.0) / cfg.step_m) + 1) * cfg.step_m
    tabs, fp = grid_tables(fits, base, grid, nlos_hard_zero=cfg.nlos_hard_offset == "zero")
    notes = [f"{LINK_CLASS_NAMES[c]}: no data, curves of base profile {cfg.base}" for c in missing]
    if 2 in present and cfg.nlos_hard_offset == "zero":
        notes.append("nlos_hard: offset 0 (paper §3); the fitted excess is in extras.classes.nlos_hard.range")
    if 2 in present and cfg.nlos_hard_offset == "path":
        notes.append("nlos_hard: curves of the traced path length L (replica geometry, order 2 + "
                     "diffraction); offset = residual r − L; use with scene.max_bounces 2, "
                     "scene.diffraction true")  # fmt: skip
    classes = {CLASS_KEYS[c]: fits[c] for c in present}
    for c in missing:
        classes[CLASS_KEYS[c]] = {"from_base": cfg.base}
    spans = [fits[c]["span_m"] for c in present]
    extras = {
        "valid_span_m": [min(s[0] for s in spans), max(s[1] for s in spans)],
        "fit": {
            "tool": "forktrack channel fit",
            "forktrack": __version__,
            "scikit_learn": sklearn.__version__,
            "optuna": optuna.__version__,
            "objective": "grouped-CV Gaussian NLL [nats/sample]",
            "config": {k: v for k, v in asdict(cfg).items() if k != "workers"},  # workers: same result
            "data": [dict(p) for p in train.provenance],
            "holdout_groups": list(held_groups or []),
        },
        "classes": classes,
    }  # fmt: skip
    if nlos_hard_geometry is not None:
        extras["nlos_hard_geometry"] = nlos_hard_geometry
    link = None
    if cfg.link_offsets:  # two-level block; adds the training-only check to fits[c]["link_offsets"]
        from .link_fit import profile_link_offsets

        link = profile_link_offsets(train, fits, present, cfg, nlos_hard_geometry)
    return ChannelProfile(
        name=name, grid_m=grid, max_range_m=float(max_range),
        min_power_dbm=power_floor(fitted, cfg) if rss_floor_dbm is None else rss_floor_dbm,
        interpolation="linear", source="forktrack channel fit: " + ", ".join(sorted(set(train.source))),
        notes=tuple(notes), fp_power_offset_db=fp, extras=extras, **tabs,
        link_offsets=link,
    )  # fmt: skip

