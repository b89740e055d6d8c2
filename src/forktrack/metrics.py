"""Accuracy metrics of a locator against truth (paper §6.3, §7: MAE with 95 % CI, ECDF).

Pure functions on numpy arrays; no I/O, no plotting. Units are SI: positions and position errors
in metres, angles in radians, times in seconds.

Per sample i of one run (estimate at time t_i), against truth linearly interpolated at t_i:

    e_i = ‖p̂_i − p(t_i)‖₂ = √((x̂_i − x(t_i))² + (ŷ_i − y(t_i))²)          position error [m]
    η_i = |wrap(θ̂_i − θ(t_i))|,  wrap to (−π, π], θ(t) interpolated unwrapped   heading error [rad]

Samples whose time lies outside the truth span [t_0, t_K−1] are *dropped*, never extrapolated:
:func:`position_errors` and :func:`heading_errors` return the errors of the kept samples together
with the boolean mask of which estimates were kept.

Campaign statistics (:func:`summarize`) follow the evo rule: pooled statistics are computed from
the pooled errors of all runs (e.g. RMSE = √(mean of all squared errors)), never as averages of
per-run RMSEs or percentiles. Only the confidence interval of the MAE is built from the per-run
MAEs, because the runs (Monte Carlo replays) are the independent replicates while the samples
within a run are strongly autocorrelated.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Literal, NamedTuple

import numpy as np
from scipy.special import stdtrit

from forktrack.errors import DataError
from forktrack.geometry import wrap_angles

#: tolerance [s] on the truth span: an estimate stamped this close outside it is still kept
SPAN_TOLERANCE_S = 1e-9


class SampleErrors(NamedTuple):
    """Errors of the kept samples and the mask of kept estimates (unpacks as ``errors, mask``).

    ``errors`` has ``mask.sum()`` entries, in the order of the kept estimates; ``mask`` has one
    entry per input estimate, False where the estimate's time lies outside the truth span.
    """

    errors: np.ndarray
    mask: np.ndarray


def _truth_times(truth_t: np.ndarray) -> np.ndarray:
    t = np.asarray(truth_t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise DataError("truth needs at least two samples to interpolate", field="t_s")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise DataError("truth times must be finite and strictly increasing", field="t_s")
    return t


def _check_same_length(name: str, *arrays: np.ndarray) -> None:
    n = {np.shape(a) for a in arrays}
    if len(n) != 1 or len(next(iter(n))) != 1:
        raise ValueError(f"{name}: arrays must be 1-D and equally long, got shapes {sorted(n)}")


def _in_span(t_est: np.ndarray, truth_t: np.ndarray) -> np.ndarray:
    return (t_est >= truth_t[0] - SPAN_TOLERANCE_S) & (t_est <= truth_t[-1] + SPAN_TOLERANCE_S)


def position_errors(
    t_est: np.ndarray,
    x_est: np.ndarray,
    y_est: np.ndarray,
    truth_t: np.ndarray,
    truth_x: np.ndarray,
    truth_y: np.ndarray,
) -> SampleErrors:
    """2-D Euclidean position error [m] of each estimate against truth interpolated at its time.

    e_i = √((x̂_i − x(t_i))² + (ŷ_i − y(t_i))²), with x(t), y(t) linear interpolation of the truth
    samples (``np.interp``). Estimates with t_i outside [truth_t[0], truth_t[-1]] (±1 ns) are
    dropped; the returned mask says which were kept. Truth times must be strictly increasing
    (:class:`~forktrack.errors.DataError` otherwise). Non-finite estimates give non-finite errors
    (they are not dropped: a diverged filter must show, not vanish).
    """
    t_est, x_est, y_est = (np.asarray(a, dtype=float) for a in (t_est, x_est, y_est))
    _check_same_length("estimates", t_est, x_est, y_est)
    tt = _truth_times(truth_t)
    tx, ty = np.asarray(truth_x, dtype=float), np.asarray(truth_y, dtype=float)
    _check_same_length("truth", tt, tx, ty)
    mask = _in_span(t_est, tt)
    t = np.clip(t_est[mask], tt[0], tt[-1])
    dx = x_est[mask] - np.interp(t, tt, tx)
    dy = y_est[mask] - np.interp(t, tt, ty)
    return SampleErrors(np.hypot(dx, dy), mask)


def heading_errors(
    t_est: np.ndarray, yaw_est: np.ndarray, truth_t: np.ndarray, truth_yaw: np.ndarray
) -> SampleErrors:
    """Absolute heading error [rad] in [0, π] of each estimate: η_i = |wrap(θ̂_i − θ(t_i))|.

    θ(t) interpolates ``np.unwrap(truth_yaw)`` linearly, so a truth crossing ±π between two samples
    is interpolated through the short way round; ``wrap`` maps to (−π, π]. Same span rule and
    mask as :func:`position_errors`.
    """
    t_est, yaw_est = np.asarray(t_est, dtype=float), np.asarray(yaw_est, dtype=float)
    _check_same_length("estimates", t_est, yaw_est)
    tt = _truth_times(truth_t)
    tyaw = np.asarray(truth_yaw, dtype=float)
    _check_same_length("truth", tt, tyaw)
    mask = _in_span(t_est, tt)
    t = np.clip(t_est[mask], tt[0], tt[-1])
    yaw_truth = np.interp(t, tt, np.unwrap(tyaw))
    return SampleErrors(np.abs(wrap_angles(yaw_est[mask] - yaw_truth)), mask)


@dataclass(frozen=True)
class RunMetrics:
    """Statistics of one run's errors e_1..e_n [m].

    mae_m = (1/n) Σ e_i; rmse_m = √((1/n) Σ e_i²); p50_m, p95_m = numpy ``linear`` percentiles
    (rank (n − 1)·q interpolated); max_m = max e_i; n = number of samples.
    """

    mae_m: float
    rmse_m: float
    p50_m: float
    p95_m: float
    max_m: float
    n: int

    @classmethod
    def from_errors(cls, errors: np.ndarray) -> RunMetrics:
        e = _finite_errors(errors, "errors")
        p50, p95 = np.percentile(e, [50.0, 95.0])
        return cls(
            mae_m=float(e.mean()),
            rmse_m=float(np.sqrt(np.mean(e * e))),
            p50_m=float(p50),
            p95_m=float(p95),
            max_m=float(e.max()),
            n=int(e.shape[0]),
        )

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def _finite_errors(errors: np.ndarray, name: str) -> np.ndarray:
    e = np.asarray(errors, dtype=float)
    if e.ndim != 1 or e.shape[0] == 0:
        raise ValueError(f"{name}: need a non-empty 1-D array of errors, got shape {e.shape}")
    bad = int(np.count_nonzero(~np.isfinite(e)))
    if bad:
        raise ValueError(f"{name}: {bad} of {e.shape[0]} errors are not finite (diverged estimate?)")
    return e


def mean_ci_t(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """Student-t interval of the mean of R values: m̄ ± t_{(1+c)/2, R−1} · s / √R.

    s is the sample standard deviation (ddof = 1). With R = 1 the spread cannot be estimated and
    the degenerate interval [m̄, m̄] is returned.
    """
    v = _finite_errors(values, "values")
    m = float(v.mean())
    if v.shape[0] == 1:
        return m, m
    t_q = stdtrit(v.shape[0] - 1, 0.5 + confidence / 2.0)  # the t quantile (what scipy.stats.t.ppf calls)
    half = float(t_q * v.std(ddof=1) / np.sqrt(v.shape[0]))
    return m - half, m + half


def mean_ci_bootstrap(
    values: np.ndarray,
    confidence: float = 0.95,
    *,
    n_boot: int = 10_000,
    seed: int | np.random.SeedSequence = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of R values.

    B = ``n_boot`` resamples of R values drawn with replacement (generator from
    ``SeedSequence(seed)``, so the interval is reproducible); the interval is the numpy ``linear``
    percentiles (1 − c)/2 and (1 + c)/2 of the B resample means. R = 1 gives [m̄, m̄].
    """
    v = _finite_errors(values, "values")
    m = float(v.mean())
    if v.shape[0] == 1:
        return m, m
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    rng = np.random.default_rng(ss)
    means = v[rng.integers(0, v.shape[0], size=(n_boot, v.shape[0]))].mean(axis=1)
    lo, hi = np.percentile(means, [50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)])
    return float(lo), float(hi)


def summarize(
    per_run_errors: Sequence[np.ndarray],
    confidence: float = 0.95,
    *,
    method: Literal["t", "bootstrap"] = "t",
    per_run_heading_errors: Sequence[np.ndarray] | None = None,
    n_boot: int = 10_000,
    seed: int | np.random.SeedSequence = 0,
) -> dict:
    """Campaign statistics of one configuration over R runs (JSON-ready, stable keys).

    With run r holding errors e_{r,1..n_r} and N = Σ n_r pooled samples:

    - ``mae_m`` = (1/N) Σ_r Σ_i e_{r,i}, the pooled mean (equals the mean of the per-run MAEs
      when all runs have the same number of samples, the usual case for replays of one route);
    - ``mae_ci95_m`` = [lo, hi], interval at level ``confidence`` of the mean of the per-run MAEs
      m_r = (1/n_r) Σ_i e_{r,i}: ``method="t"`` gives m̄ ± t_{(1+c)/2, R−1} · s_m / √R
      (:func:`mean_ci_t`), ``method="bootstrap"`` a seeded percentile bootstrap over runs
      (:func:`mean_ci_bootstrap`). R = 1 gives [mae, mae] (no spread between runs to estimate).
      The key keeps its name whatever ``confidence`` is; ``ci_level`` and ``ci_method`` say which;
    - ``rmse_m`` = √((1/N) Σ e²) from the pooled squared errors (not a mean of per-run RMSEs);
    - ``p50_m``, ``p95_m`` numpy ``linear`` percentiles and ``max_m`` of the pooled errors;
    - ``mae_run_mean_m`` = m̄ and ``mae_run_sd_m`` = s_m (ddof = 1, 0 for R = 1), the per-run MAE
      spread behind the interval;
    - ``runs`` = R, ``samples`` = N;
    - ``heading_mae_rad`` = pooled mean of ``per_run_heading_errors`` [rad] when given, else None.

    Every run must be non-empty with finite errors (ValueError otherwise).
    """
    if method not in ("t", "bootstrap"):
        raise ValueError(f"method must be 't' or 'bootstrap', got {method!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if len(per_run_errors) == 0:
        raise ValueError("summarize needs at least one run")
    runs = [_finite_errors(e, f"run {r}") for r, e in enumerate(per_run_errors)]
    pooled = np.concatenate(runs)
    run_mae = np.array([e.mean() for e in runs])
    if method == "t":
        lo, hi = mean_ci_t(run_mae, confidence)
    else:
        lo, hi = mean_ci_bootstrap(run_mae, confidence, n_boot=n_boot, seed=seed)
    p50, p95 = np.percentile(pooled, [50.0, 95.0])
    heading = None
    if per_run_heading_errors is not None:
        h = [_finite_errors(e, f"heading run {r}") for r, e in enumerate(per_run_heading_errors)]
        heading = float(np.concatenate(h).mean())
    return {
        "mae_m": float(pooled.mean()),
        "mae_ci95_m": [float(lo), float(hi)],
        "ci_level": float(confidence),
        "ci_method": method,
        "rmse_m": float(np.sqrt(np.mean(pooled * pooled))),
        "p50_m": float(p50),
        "p95_m": float(p95),
        "max_m": float(pooled.max()),
        "mae_run_mean_m": float(run_mae.mean()),
        "mae_run_sd_m": float(run_mae.std(ddof=1)) if len(runs) > 1 else 0.0,
        "runs": len(runs),
        "samples": int(pooled.shape[0]),
        "heading_mae_rad": heading,
    }


def ecdf(errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Empirical CDF of errors: x = sorted errors, F_i = i/n for i = 1..n (right-continuous steps).

    F(x) = #{e_j ≤ x} / n, evaluated at the sorted samples (ties repeat x with increasing F; the
    last of a tie carries the CDF value). Empty input gives two empty arrays; non-finite errors
    raise ValueError.
    """
    e = np.asarray(errors, dtype=float).ravel()
    if e.shape[0] == 0:
        return np.zeros(0), np.zeros(0)
    x = np.sort(_finite_errors(e, "errors"))
    return x, np.arange(1, x.shape[0] + 1, dtype=float) / x.shape[0]
