"""Consistency statistics of a filter's normalised errors (NIS, NEES) for *autocorrelated* series.

If the filter is consistent, each NIS value ν_kᵀ S_k⁻¹ ν_k of a d-dimensional update is χ²_d
(mean d, variance 2d). The textbook 95 % band of the mean of n values treats them as independent:
n·mean ~ χ²_{d n}, band [χ²_{dn}(0.025), χ²_{dn}(0.975)] / n. Along one run they are not
independent — a prior error persists over many updates, so consecutive NIS values are positively
correlated, and the mean varies more than the naive band allows: Var(mean) = 2d·τ/n with the
integrated autocorrelation time τ = 1 + 2 Σ_{k≥1} ρ_k (τ = 1 for an independent series). The
band that accounts for it replaces n by the effective sample size n_eff = n / τ:
[χ²_{d n_eff}(0.025), χ²_{d n_eff}(0.975)] / n_eff.

τ is estimated from the series itself by **batch means**: split it into B contiguous batches of b
values (the remainder at the end dropped), τ̂ = b · Var(batch means) / Var(x) (both sample
variances), floored at 1 (the band never becomes narrower than the naive one). The estimator is
consistent for b ≫ τ and B ≫ 1; :data:`DEFAULT_BATCHES` = 30 keeps both large for the ~1500 flow
updates of a run with correlation times of a few tens of updates.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from .errors import ForktrackError

#: number of batches of the batch-means estimator
DEFAULT_BATCHES = 30


def integrated_autocorrelation_time(x: np.ndarray, batches: int = DEFAULT_BATCHES) -> float:
    """τ̂ = b · Var(batch means) / Var(x) ≥ 1 for the series ``x`` (module docstring)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or not np.all(np.isfinite(x)):
        raise ForktrackError("expected a 1-D series of finite values", field="x")
    b = x.size // batches
    if batches < 2 or b < 2:
        raise ForktrackError(f"{x.size} values are too few for {batches} batches of >= 2", field="x")
    means = x[: b * batches].reshape(batches, b).mean(axis=1)
    var = x.var(ddof=1)
    if var == 0:
        return 1.0
    return max(1.0, float(b * means.var(ddof=1) / var))


def chi2_mean_band(dof: int, n: float, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided ``probability`` band of the mean of ``n`` independent χ²_dof values (n may be an
    effective, non-integer sample size)."""
    if not n > 0 or dof < 1:
        raise ForktrackError(f"need n > 0 and dof >= 1, got n={n}, dof={dof}", field="n")
    tail = (1.0 - probability) / 2.0
    lo, hi = chi2.ppf([tail, 1.0 - tail], dof * n) / n
    return float(lo), float(hi)


def nis_mean_band(
    nis: np.ndarray, dof: int, probability: float = 0.95, batches: int = DEFAULT_BATCHES
) -> tuple[float, float, float]:
    """(n_eff, low, high): the band of the mean NIS of the series ``nis`` (d = ``dof``) with the
    effective sample size n / τ̂ (module docstring)."""
    nis = np.asarray(nis, dtype=float)
    n_eff = nis.size / integrated_autocorrelation_time(nis, batches)
    lo, hi = chi2_mean_band(dof, n_eff, probability)
    return n_eff, lo, hi
