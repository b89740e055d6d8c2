"""Metrics against hand computations (position / heading errors, MAE CI, pooled RMSE, ECDF)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forktrack.errors import DataError
from forktrack.metrics import (
    RunMetrics,
    ecdf,
    heading_errors,
    mean_ci_bootstrap,
    mean_ci_t,
    position_errors,
    summarize,
)


def _circle_truth(n: int = 201) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 20.0, n)
    return t, 5.0 + 3.0 * np.cos(0.3 * t), 5.0 + 3.0 * np.sin(0.3 * t), wrap(0.3 * t + math.pi / 2)


def wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a)))


# ---- position errors ---------------------------------------------------------------------------


def test_constant_offset_gives_constant_error():
    t, x, y, _ = _circle_truth()
    # offset of 0.3 m in the direction (0.6, 0.8), estimates at the truth samples
    errors, mask = position_errors(t, x + 0.18, y + 0.24, t, x, y)
    assert mask.all()
    np.testing.assert_allclose(errors, 0.3, rtol=0, atol=1e-12)


def test_interpolation_at_mid_samples():
    truth_t = np.array([0.0, 1.0, 2.0])
    truth_x = np.array([0.0, 2.0, 2.0])
    truth_y = np.array([0.0, 0.0, 4.0])
    # at t = 0.5 truth is (1, 0); at t = 1.5 truth is (2, 2)
    t_est = np.array([0.5, 1.5])
    x_est, y_est = np.array([1.0, 5.0]), np.array([1.0, 6.0])
    errors, mask = position_errors(t_est, x_est, y_est, truth_t, truth_x, truth_y)
    assert mask.all()
    np.testing.assert_allclose(errors, [1.0, 5.0])  # (0, 1) and (3, 4)


def test_estimates_outside_truth_span_are_dropped_with_mask():
    truth_t = np.array([1.0, 2.0, 3.0])
    z = np.zeros(3)
    t_est = np.array([0.5, 1.0, 2.5, 3.0, 3.5])
    errors, mask = position_errors(t_est, np.ones(5), np.zeros(5), truth_t, z, z)
    np.testing.assert_array_equal(mask, [False, True, True, True, False])
    np.testing.assert_allclose(errors, [1.0, 1.0, 1.0])


def test_span_edges_tolerate_rounding():
    truth_t = np.array([0.0, 0.1, 0.2])
    z = np.zeros(3)
    _, mask = position_errors(np.array([0.1 + 0.2 - 0.1]), np.zeros(1), np.zeros(1), truth_t, z, z)
    assert mask.all()


def test_non_increasing_truth_times_are_a_data_error():
    z = np.zeros(3)
    with pytest.raises(DataError, match="strictly increasing"):
        position_errors(np.zeros(1), np.zeros(1), np.zeros(1), np.array([0.0, 1.0, 1.0]), z, z)


def test_mismatched_estimate_lengths_raise():
    t = np.array([0.0, 1.0])
    with pytest.raises(ValueError, match="equally long"):
        position_errors(t, np.zeros(3), np.zeros(2), t, np.zeros(2), np.zeros(2))


def test_nan_estimate_gives_nan_error_not_dropped():
    t = np.array([0.0, 1.0])
    errors, mask = position_errors(t, np.array([0.0, np.nan]), np.zeros(2), t, np.zeros(2), np.zeros(2))
    assert mask.all() and np.isnan(errors[1])


# ---- heading errors ----------------------------------------------------------------------------


def test_heading_wrap_across_pi():
    t = np.array([0.0, 1.0])
    errors, _ = heading_errors(np.array([0.5]), np.array([3.1]), t, np.array([-3.1, -3.1]))
    assert errors[0] == pytest.approx(2 * math.pi - 6.2, abs=1e-12)
    assert errors[0] == pytest.approx(0.0832, abs=1e-4)


def test_heading_truth_interpolated_on_unwrapped_angle():
    # truth goes 3.0 → −3.0 rad, i.e. +0.283 rad through π; midway it is ±π, not 0
    t = np.array([0.0, 1.0])
    errors, _ = heading_errors(np.array([0.5]), np.array([math.pi]), t, np.array([3.0, -3.0]))
    assert errors[0] == pytest.approx(0.0, abs=1e-12)
    errors, _ = heading_errors(np.array([0.5]), np.array([0.0]), t, np.array([3.0, -3.0]))
    assert errors[0] == pytest.approx(math.pi, abs=1e-12)


def test_heading_errors_lie_in_zero_pi():
    t, _, _, yaw = _circle_truth()
    rng = np.random.default_rng(np.random.SeedSequence(7))
    est = rng.uniform(-10, 10, t.shape[0])
    errors, _ = heading_errors(t, est, t, yaw)
    assert np.all((errors >= 0) & (errors <= math.pi))


# ---- per-run and pooled statistics -------------------------------------------------------------


def test_run_metrics_by_hand():
    m = RunMetrics.from_errors(np.array([1.0, 2.0, 3.0, 4.0]))
    assert m.mae_m == 2.5
    assert m.rmse_m == pytest.approx(math.sqrt(30 / 4))
    assert m.p50_m == 2.5  # linear: rank 1.5 → between 2 and 3
    assert m.p95_m == pytest.approx(3.85)  # rank 0.95·3 = 2.85 → 3 + 0.85·(4 − 3)
    assert m.max_m == 4.0 and m.n == 4
    assert m.as_dict()["n"] == 4


def test_t_interval_by_hand():
    lo, hi = mean_ci_t(np.array([1.0, 2.0, 3.0]))
    # mean 2, s = 1, t_{0.975, 2} = 4.302653 → ± 4.302653 / √3 = ± 2.484138
    assert lo == pytest.approx(2.0 - 2.484138, abs=1e-6)
    assert hi == pytest.approx(2.0 + 2.484138, abs=1e-6)


def test_summarize_ci_is_over_per_run_maes():
    runs = [np.full(10, 1.0), np.full(10, 2.0), np.full(10, 3.0)]
    s = summarize(runs)
    assert s["mae_m"] == pytest.approx(2.0)
    assert s["mae_ci95_m"] == pytest.approx([2.0 - 2.484138, 2.0 + 2.484138], abs=1e-6)
    assert s["runs"] == 3 and s["samples"] == 30
    assert s["mae_run_sd_m"] == pytest.approx(1.0)
    assert s["ci_method"] == "t" and s["ci_level"] == 0.95
    assert s["heading_mae_rad"] is None


def test_pooled_rmse_is_not_mean_of_run_rmses():
    runs = [np.array([1.0, 1.0]), np.array([3.0, 3.0])]
    s = summarize(runs)
    # per-run RMSEs 1 and 3 average to 2; the pooled RMSE is √((1 + 1 + 9 + 9) / 4) = √5
    assert s["rmse_m"] == pytest.approx(math.sqrt(5.0))
    assert s["rmse_m"] != pytest.approx(np.mean([RunMetrics.from_errors(r).rmse_m for r in runs]))


def test_pooled_percentiles_and_mae_with_unequal_runs():
    runs = [np.array([0.0, 1.0, 2.0]), np.array([10.0])]
    s = summarize(runs)
    assert s["mae_m"] == pytest.approx(13.0 / 4)  # pooled, sample-weighted
    assert s["mae_run_mean_m"] == pytest.approx((1.0 + 10.0) / 2)  # what the CI is centred on
    pooled = np.array([0.0, 1.0, 2.0, 10.0])
    assert s["p50_m"] == pytest.approx(1.5)
    assert s["p95_m"] == pytest.approx(np.percentile(pooled, 95))  # rank 2.85 → 2 + 0.85·8 = 8.8
    assert s["p95_m"] == pytest.approx(8.8)
    assert s["max_m"] == 10.0


def test_single_run_gives_degenerate_interval():
    s = summarize([np.array([0.1, 0.3])])
    assert s["mae_ci95_m"] == [pytest.approx(0.2), pytest.approx(0.2)]
    s = summarize([np.array([0.1, 0.3])], method="bootstrap")
    assert s["mae_ci95_m"] == [pytest.approx(0.2), pytest.approx(0.2)]


def test_bootstrap_deterministic_with_seed_and_sane():
    rng = np.random.default_rng(np.random.SeedSequence(3))
    runs = [rng.gamma(2.0, 0.1 * (1 + r % 5), 50) for r in range(30)]
    a = summarize(runs, method="bootstrap", seed=11)
    b = summarize(runs, method="bootstrap", seed=11)
    c = summarize(runs, method="bootstrap", seed=12)
    assert a["mae_ci95_m"] == b["mae_ci95_m"]
    assert a["mae_ci95_m"] != c["mae_ci95_m"]
    lo, hi = a["mae_ci95_m"]
    assert lo < a["mae_m"] < hi
    t_lo, t_hi = summarize(runs)["mae_ci95_m"]
    assert (hi - lo) == pytest.approx(t_hi - t_lo, rel=0.25)  # both estimate the same spread


def test_bootstrap_interval_by_hand_for_two_values():
    # resample means of (0, 1) with R = 2 are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4, so the
    # 5 % / 95 % percentiles are 0 and 1 and the 40 % / 60 % ones are both 0.5
    assert mean_ci_bootstrap(np.array([0.0, 1.0]), 0.9, n_boot=4000, seed=0) == (0.0, 1.0)
    assert mean_ci_bootstrap(np.array([0.0, 1.0]), 0.2, n_boot=4000, seed=0) == (0.5, 0.5)


def test_heading_mae_pooled():
    s = summarize([np.ones(2)], per_run_heading_errors=[np.array([0.1, 0.2]), np.array([0.6])])
    assert s["heading_mae_rad"] == pytest.approx(0.3)


def test_summarize_rejects_bad_input():
    with pytest.raises(ValueError, match="at least one run"):
        summarize([])
    with pytest.raises(ValueError, match="run 1"):
        summarize([np.ones(2), np.array([])])
    with pytest.raises(ValueError, match="not finite"):
        summarize([np.array([1.0, np.nan])])
    with pytest.raises(ValueError, match="method"):
        summarize([np.ones(2)], method="wald")  # type: ignore[arg-type]


# ---- ECDF --------------------------------------------------------------------------------------


def test_ecdf_steps():
    x, F = ecdf(np.array([0.3, 0.1, 0.2, 0.2]))
    np.testing.assert_array_equal(x, [0.1, 0.2, 0.2, 0.3])
    np.testing.assert_array_equal(F, [0.25, 0.5, 0.75, 1.0])


def test_ecdf_empty():
    x, F = ecdf(np.array([]))
    assert x.shape == F.shape == (0,)
