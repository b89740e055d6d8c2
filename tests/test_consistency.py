"""The NIS band for autocorrelated series (forktrack.consistency), checked on synthetic χ²₃ series
whose autocorrelation is known in closed form: x_t = Σ_{i<3} z_{i,t}² with z an AR(1) Gaussian of
coefficient φ (stationary N(0, 1)), so corr(x_t, x_{t+k}) = φ^{2k} and τ = (1 + φ²) / (1 − φ²)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import chi2

from forktrack.consistency import chi2_mean_band, integrated_autocorrelation_time, nis_mean_band
from forktrack.errors import ForktrackError


def correlated_chi2(rng: np.random.Generator, phi: float, series: int, n: int, dof: int = 3) -> np.ndarray:
    """(series, n) χ²_dof series with lag-k autocorrelation φ^{2k}."""
    e = rng.standard_normal((series, dof, n)) * np.sqrt(1.0 - phi * phi)
    z0 = rng.standard_normal((series, dof, 1))
    z = lfilter([1.0], [1.0, -phi], e, axis=-1, zi=phi * z0)[0]
    return np.sum(z * z, axis=1)


def test_tau_of_a_known_autocorrelation():
    rng = np.random.default_rng(1)
    phi = 0.7
    x = correlated_chi2(rng, phi, 100, 30000)
    est = np.mean([integrated_autocorrelation_time(s) for s in x])
    assert est == pytest.approx((1 + phi**2) / (1 - phi**2), rel=0.1)
    assert integrated_autocorrelation_time(correlated_chi2(rng, 0.0, 1, 30000)[0]) < 1.2


def test_band_of_one_draw_is_the_chi2_quantiles():
    assert chi2_mean_band(3, 1) == pytest.approx(tuple(chi2.ppf([0.025, 0.975], 3)))
    lo, hi = chi2_mean_band(3, 1500)
    assert lo < 3 < hi and hi - lo == pytest.approx(2 * 1.96 * np.sqrt(6 / 1500), rel=0.02)


def test_effective_band_covers_95_percent_where_the_naive_band_does_not():
    """500 series of 1500 correlated χ²₃ values (φ = 0.75, τ = 3.6, as the flow NIS of a run): the
    naive band holds the mean far less than 95 % of the time, the n_eff band about 95 %."""
    rng = np.random.default_rng(7)
    x = correlated_chi2(rng, 0.75, 500, 1500)
    lo, hi = chi2_mean_band(3, 1500)
    means = x.mean(axis=1)
    naive = np.mean((means >= lo) & (means <= hi))
    bands = np.array([nis_mean_band(s, 3)[1:] for s in x])
    effective = np.mean((means >= bands[:, 0]) & (means <= bands[:, 1]))
    assert naive < 0.8
    assert 0.9 <= effective <= 0.99


def test_bad_input_is_a_forktrack_error():
    with pytest.raises(ForktrackError):
        integrated_autocorrelation_time(np.array([1.0, np.nan] * 100))
    with pytest.raises(ForktrackError):
        integrated_autocorrelation_time(np.ones(10))
    with pytest.raises(ForktrackError):
        chi2_mean_band(3, 0.0)
