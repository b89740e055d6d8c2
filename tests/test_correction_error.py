"""The corrected range's error model (channel/correction_error.py): the correlation length on
fields whose autocorrelation is known in closed form, the split into white and field parts on a
profile without offsets (where the correction is exact), and the locator defaults it gives."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.channel import get_profile
from forktrack.channel.correction_error import correction_error_model, correlation_length
from forktrack.estimation import LocatorConfig
from forktrack.streams import LinkClass


def test_correlation_length_of_a_cosine():
    """ρ(Δ) = cos(2πΔ/λ) falls to 1/e at Δ = λ·acos(1/e)/(2π)."""
    x = np.arange(0, 200.0, 0.005)
    want = 1.0 * np.arccos(np.exp(-1)) / (2 * np.pi)
    assert correlation_length(np.cos(2 * np.pi * x / 1.0), 0.005) == pytest.approx(want, rel=0.01)


def test_correlation_length_of_a_gauss_markov_sequence():
    """An AR(1) sequence with φ = exp(−h/ℓ) has ρ(Δ) = exp(−Δ/ℓ)."""
    rng = np.random.default_rng(1)
    h, ell, n = 0.005, 0.05, 400_000
    phi = np.exp(-h / ell)
    w = rng.normal(0, np.sqrt(1 - phi**2), n)
    f = np.zeros(n)
    for i in range(1, n):
        f[i] = phi * f[i - 1] + w[i]
    assert correlation_length(f, h) == pytest.approx(ell, rel=0.05)


def test_white_field_has_no_length_beyond_a_step_and_a_constant_none():
    rng = np.random.default_rng(2)
    assert correlation_length(rng.normal(size=20_000), 0.01) < 0.01
    assert correlation_length(np.ones(100), 0.01) == 0.0


def test_profile_without_offsets_leaves_white_noise_only():
    """gtec-2019 has no offset curves: g(L) = L, the correction is exact, and the error is the
    sensor's own σ_c(L) z — white σ = RMS of the table's σ over the span, the field only the
    Monte Carlo noise of the mean (≈ σ/√draws)."""
    p = get_profile("gtec-2019")
    m = correction_error_model(p, int(LinkClass.LOS), (4.0, 12.0), draws=400)
    L = np.arange(4.0, 12.0, 0.005)
    sigma = np.asarray(p.curves(np.zeros(L.shape, int), L)[1], float)
    assert m.white_sigma_m == pytest.approx(np.sqrt(np.mean(sigma**2)), rel=0.02)
    assert m.field_sigma_m < 1.5 * np.sqrt(np.mean(sigma**2) / 400)
    assert abs(m.field_mean_m) < 0.002


def test_gtec_2020_los_gives_the_locator_defaults():
    """The anchor-offset defaults are this computation's figures for gtec-2020 LOS over its
    measured span, rounded (estimation/config.py)."""
    m = correction_error_model(get_profile("gtec-2020"))
    cfg = LocatorConfig()
    assert m.span_m == (4.0, 12.0)
    assert m.white_sigma_m == pytest.approx(cfg.anchor_offset_white_sigma_m, abs=0.0005)
    assert m.field_sigma_m == pytest.approx(cfg.anchor_offset_sigma_m, abs=0.0005)
    assert m.length_m == pytest.approx(cfg.anchor_offset_length_m, abs=0.0005)
    assert abs(m.field_mean_m) < 0.005
    # the inversion amplifies the sensor's noise where g⁻¹ has several branches
    L = np.arange(4.0, 12.0, 0.005)
    sigma = np.asarray(get_profile("gtec-2020").curves(np.zeros(L.shape, int), L)[1], float)
    assert m.white_sigma_m > 1.3 * np.sqrt(np.mean(sigma**2))
    assert correction_error_model(get_profile("gtec-2020")) == m  # seeded: the same figures


def test_bad_arguments_are_refused():
    p = get_profile("gtec-2020")
    with pytest.raises(ValueError, match="span_m"):
        correction_error_model(p, span_m=(5.0, 4.0))
    with pytest.raises(ValueError, match="fewer than 4"):
        correction_error_model(p, span_m=(4.0, 4.01))
