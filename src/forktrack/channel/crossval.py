"""K-fold cross-validation over placements: fold assignment, pooled out-of-fold statistics and
their noise floor (what a model that *is* the truth would score on samples of the same shape).

**Folds.** Every placement (static anchor–tag set-up) carries a stratum (its data-set label and
whether it has rangings). Within each stratum, in sorted order of the strata, the placements are
permuted by a generator seeded with ``SeedSequence([seed, i])`` (i the stratum's rank) and dealt
round-robin into K folds, the deal continuing from stratum to stratum: every placement lies in
exactly one fold, fold sizes differ by at most one, every stratum is spread evenly (counts per fold
differ by at most one), and the placements with rangings are dealt first, so K ≤ their number
leaves no fold without data. Fold k's model is fitted on the other K − 1 folds only.

**Pooled out-of-fold statistics.** For realisation s (seed) every held-out placement p gets a
simulated sample y_s,p from the model of its fold, as many values as were measured. Per label the
measured values of all placements are pooled (x), and so are the simulated ones (y_s):

- KS_s = sup |F_x − F_{y_s}| and W₁,s = ∫ |F_x − F_{y_s}| dx, over s (median, 5 / 95 %), and the
  share of realisations with KS_s ≤ the target;
- the **noise floor**: KS(y_s, y_{s+1}) between two independent simulations — the distribution of
  KS_s if the measurements were one more realisation of the model (same placements, same sample
  sizes, the per-placement clumps included);
- the **predictive KS**: KS(x, ∪_s y_s) against the pooled simulations, and its parametric
  bootstrap band KS(y_r, ∪_{s≠r} y_s) over r; Monte Carlo p-value
  p = (1 + #{r: KS(y_r, ∪_{s≠r} y_s) ≥ KS(x, ∪_s y_s)}) / (R + 1).

**Per placement** (the diagnosis): measured mean error, the simulated means over realisations
(median, 5 / 95 %), the probability integral transform PIT = share of realisations whose
simulated mean lies below the measured one (uniform on (0, 1) across placements for a correct
model; near 0 or 1: the placement sits outside the model's spread), and the predictive KS of the
placement's label with that placement left out (how much of the pooled KS it carries).

Units: whatever the samples are in (range errors r − d [m] in :mod:`forktrack.commands.channel_cv`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import DataError
from .validate import ks_statistic, wasserstein1

#: the issue's target for the NLOS-hard range-error KS
KS_TARGET = 0.30


def placement_folds(strata: Mapping[Hashable, Hashable], k: int, seed: int) -> list[list[Hashable]]:
    """K folds of the placements in ``strata`` (placement → stratum key; strata dealt in sorted
    order, members in sorted order before the seeded permutation). Deterministic for a seed."""
    if k < 2:
        raise DataError(f"need at least 2 folds, got {k}", field="--folds")
    if k > len(strata):
        raise DataError(f"{k} folds for {len(strata)} placements", field="--folds")
    folds: list[list[Hashable]] = [[] for _ in range(k)]
    turn = 0
    for i, key in enumerate(sorted(set(strata.values()))):
        members = sorted((p for p, s in strata.items() if s == key), key=str)
        rng = np.random.default_rng(np.random.SeedSequence([seed, i]))
        for j in rng.permutation(len(members)):
            folds[turn % k].append(members[j])
            turn += 1
    return folds


def run_folds(folds: Sequence[Sequence[Hashable]], fit: Callable, simulate: Callable,
              seeds: Sequence[int]) -> tuple[list[Any], list[dict[Hashable, np.ndarray]]]:  # fmt: skip
    """Fit fold k's model on the other folds (``fit(train, test)``, both placement lists) and draw,
    for every seed s, the held-out placements' samples (``simulate(model, test, s, k)`` → dict
    placement → sample; placements it leaves out have no simulation). Returns the K models and per
    seed the out-of-fold samples of all placements."""
    models = []
    for k, test in enumerate(folds):
        train = [p for j, f in enumerate(folds) if j != k for p in f]
        models.append(fit(train, list(test)))
    sims: list[dict[Hashable, np.ndarray]] = [{} for _ in seeds]
    for k, (model, test) in enumerate(zip(models, folds, strict=True)):
        for i, s in enumerate(seeds):
            sims[i].update(simulate(model, list(test), s, k))
    return models, sims


def fold_seed(seed: int, fold: int) -> int:
    """The simulation seed of one fold in one realisation (independent streams per fold)."""
    return int(np.random.SeedSequence([seed, fold]).generate_state(1)[0])


def _q(a: np.ndarray) -> dict[str, float]:
    return {"median": float(np.median(a)), "p05": float(np.quantile(a, 0.05)),
            "p95": float(np.quantile(a, 0.95))}  # fmt: skip


def _pool(samples: Mapping[Hashable, np.ndarray], keys: Sequence[Hashable]) -> np.ndarray:
    parts = [np.asarray(samples[p], float) for p in keys if p in samples]
    out = np.concatenate(parts) if parts else np.empty(0)
    return out[np.isfinite(out)]


Samples = Mapping[Hashable, np.ndarray]  #: placement → sample


def pooled_statistics(measured: Samples, sims: Sequence[Samples], keys: Sequence[Hashable],
                      target: float = KS_TARGET) -> dict[str, Any] | None:  # fmt: skip
    """The statistics of the module docstring for the placements ``keys`` of one label; ``sims``
    has R + 1 ≥ 3 realisations (the last only as the partner of the noise floor's pairs). None
    when there are no measured or no simulated values."""
    if len(sims) < 3:
        raise DataError(f"need at least 2 realisations, got {len(sims) - 1}", field="--realisations")
    x = _pool(measured, keys)
    ys = [_pool(s, keys) for s in sims]
    if x.size == 0 or any(y.size == 0 for y in ys):
        return None
    ref = ys[:-1]
    ks = np.array([ks_statistic(x, y) for y in ref])
    w1 = np.array([wasserstein1(x, y) for y in ref])
    floor_ks = np.array([ks_statistic(a, b) for a, b in itertools.pairwise(ys)])
    floor_w1 = np.array([wasserstein1(a, b) for a, b in itertools.pairwise(ys)])
    pooled = np.concatenate(ref)
    pred = ks_statistic(x, pooled)
    boot = np.array([ks_statistic(y, np.concatenate([z for j, z in enumerate(ref) if j != r]))
                     for r, y in enumerate(ref)])  # fmt: skip
    return {
        "placements": sum(1 for p in keys if p in measured),
        "simulated_placements": sum(1 for p in keys if p in sims[0]),
        "n_measured": int(x.size), "n_simulated": int(ys[0].size), "realisations": len(ref),
        "ks": _q(ks), "wasserstein_m": _q(w1), "ks_at_most_target": float(np.mean(ks <= target)),
        "target": target, "ks_noise_floor": _q(floor_ks), "wasserstein_noise_floor_m": _q(floor_w1),
        "ks_predictive": pred, "wasserstein_predictive_m": wasserstein1(x, pooled),
        "ks_predictive_noise_floor": _q(boot),
        "ks_predictive_p_value": float((1 + np.sum(boot >= pred)) / (len(ref) + 1)),
    }  # fmt: skip


def placement_diagnosis(measured: Samples, sims: Sequence[Samples],
                        keys: Sequence[Hashable]) -> dict[Hashable, dict[str, Any]]:  # fmt: skip
    """Per placement of ``keys``: measured mean / σ, simulated means over the realisations, PIT
    and the label's predictive KS without that placement (None where undefined)."""
    ref = sims[:-1] if len(sims) > 1 else sims
    x_all = _pool(measured, keys)
    out: dict[Hashable, dict[str, Any]] = {}
    for p in keys:
        if p not in measured:
            continue
        x = np.asarray(measured[p], float)
        d: dict[str, Any] = {"n": int(x.size), "measured_mean": float(x.mean()),
                             "measured_std": float(x.std())}  # fmt: skip
        ys = [y for y in (_pool(s, [p]) for s in ref) if y.size]  # simulated values left (RSS floor)
        d["simulated_kept"] = float(sum(y.size for y in ys) / (x.size * len(ref))) if p in ref[0] else 0.0
        if ys:
            means = np.array([y.mean() for y in ys])
            d |= {"simulated_mean": _q(means), "pit": float(np.mean(means < d["measured_mean"])),
                  "simulated_within_std": float(np.median([y.std() for y in ys]))}  # fmt: skip
        rest = [q for q in keys if q != p]
        xr = _pool(measured, rest)
        yr = np.concatenate([_pool(s, rest) for s in ref])
        d["ks_predictive_without"] = ks_statistic(xr, yr) if xr.size and yr.size and x_all.size else None
        out[p] = d
    return out
