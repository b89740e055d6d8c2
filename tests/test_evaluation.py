"""The one evaluation rule (forktrack.evaluation): hand-computed cases for both rules, coverage,
yaw on the circle, and the real Hanyang recordings scored by an independent loop."""

from __future__ import annotations

import bisect
import math
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import shared_data
from forktrack.errors import DataError
from forktrack.evaluation import TRUTH_STAMPS, UWB_UPDATES, EvaluationResult, Track, score
from forktrack.metrics import position_errors

HANYANG = shared_data("hanyang-outdoor-dynamic")


def _truth(t, x, y, yaw=None):
    t = np.asarray(t, float)
    return SimpleNamespace(
        t_s=t,
        x_m=np.asarray(x, float),
        y_m=np.asarray(y, float),
        yaw_rad=np.full(t.shape, np.nan) if yaw is None else np.asarray(yaw, float),
    )


LINE = _truth([0, 1, 2, 3], [0, 1, 2, 3], [0, 0, 0, 0])


def test_truth_stamps_interpolate_the_estimate_and_count_coverage():
    # estimate 1 m to the left of the line at t = 0.5 and 2.5: at truth stamps 1 and 2 it is (1, 1), (2, 1)
    track = Track(np.array([0.5, 2.5]), np.array([0.5, 2.5]), np.array([1.0, 1.0]))
    s = score(track, LINE, rule=TRUTH_STAMPS, span_s=(0.0, 3.0))
    assert s.t_s.tolist() == [1.0, 2.0]
    assert s.errors_m == pytest.approx([1.0, 1.0])
    assert s.estimate_xy.tolist() == [[1.0, 1.0], [2.0, 1.0]]
    c = s.coverage
    assert (c.truth_in_span, c.covered, c.fraction) == (4, 2, 0.5)
    assert c.estimate_span_s == (0.5, 2.5) and c.largest_estimate_gap_s == 2.0


def test_range_span_limits_the_instants_and_the_coverage_denominator():
    track = Track(
        np.array([0.0, 3.0]), np.array([0.0, 3.0]), np.array([0.0, 3.0])
    )  # y = t: error t at stamp t
    s = score(track, LINE, rule=TRUTH_STAMPS, span_s=(0.5, 2.0))
    assert s.t_s.tolist() == [1.0, 2.0] and s.errors_m == pytest.approx([1.0, 2.0])
    assert (s.coverage.truth_in_span, s.coverage.covered) == (2, 2)
    r = EvaluationResult.of(s).position
    assert r.rmse_m == pytest.approx(math.sqrt(2.5)) and r.mae_m == pytest.approx(1.5) and r.n == 2


def test_yaw_interpolated_on_the_circle():
    # 3.0 rad → −3.0 rad is a 0.283 rad turn through π, not 6 rad the long way: at t = 1 it is at π
    track = Track(np.array([0.0, 2.0]), np.zeros(2), np.zeros(2), np.array([3.0, -3.0]))
    truth = _truth([1.0, 1.5], [0, 0], [0, 0], [-math.pi + 0.05, -math.pi + 0.05])
    s = score(track, truth, rule=TRUTH_STAMPS)
    assert s.heading_errors_rad[0] == pytest.approx(0.05, abs=1e-12)
    # at t = 1.5: 3.0 + 0.75·(2π − 6) wraps to −π + 0.75·(2π − 6) − (π − 3) ... computed directly:
    expect = abs((3.0 + 0.75 * (2 * math.pi - 6.0) - (-math.pi + 0.05) + math.pi) % (2 * math.pi) - math.pi)
    assert s.heading_errors_rad[1] == pytest.approx(expect, abs=1e-12)


def test_no_heading_unless_both_sides_have_yaw():
    track = Track(np.array([0.0, 3.0]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert score(track, LINE, rule=TRUTH_STAMPS).heading_errors_rad is None  # truth yaw NaN
    assert (
        score(
            Track(track.t_s, track.x_m, track.y_m), _truth([0, 3], [0, 0], [0, 0], [0, 0]), rule=TRUTH_STAMPS
        ).heading_errors_rad
        is None
    )


def test_rows_sharing_a_stamp_keep_the_last():
    track = Track(np.array([0.0, 2.0, 2.0]), np.array([0.0, 9.0, 2.0]), np.zeros(3))
    s = score(track, LINE, rule=TRUTH_STAMPS)
    assert s.errors_m == pytest.approx([0.0, 0.0, 0.0])  # (9, 0) at t = 2 is superseded by (2, 0)


def test_uwb_updates_rule_scores_the_uwb_rows_against_interpolated_truth():
    t = np.array([0.25, 0.5, 1.5, 2.0, 4.0])
    x = np.array([0.25, 9.0, 1.0, 9.0, 4.0])
    uwb = np.array([True, False, True, False, True])
    s = score(Track(t, x, np.zeros(5), uwb=uwb), LINE, rule=UWB_UPDATES, span_s=(0.0, 4.0))
    assert s.t_s.tolist() == [0.25, 1.5]  # t = 4 lies beyond the truth: dropped, never extrapolated
    assert s.errors_m == pytest.approx([0.0, 0.5])
    ref, _ = position_errors(t[uwb], x[uwb], np.zeros(3), LINE.t_s, LINE.x_m, LINE.y_m)
    assert np.array_equal(ref, s.errors_m)  # the campaign's numbers are exactly metrics.position_errors'


def test_empty_track_gives_no_scores_and_zero_coverage():
    s = score(Track(np.zeros(0), np.zeros(0), np.zeros(0)), LINE, rule=TRUTH_STAMPS)
    r = EvaluationResult.of(s)
    assert r.position is None and r.coverage.fraction == 0.0 and r.coverage.truth_in_span == 4
    assert r.metrics_dict()["position"] is None


def test_bad_inputs():
    with pytest.raises(DataError, match="non-decreasing"):
        Track(np.array([1.0, 0.0]), np.zeros(2), np.zeros(2))
    with pytest.raises(DataError, match="strictly increasing"):
        score(Track(np.zeros(1), np.zeros(1), np.zeros(1)), _truth([0, 0], [0, 0], [0, 0]), rule=TRUTH_STAMPS)
    with pytest.raises(ValueError, match="unknown evaluation rule"):
        score(Track(np.zeros(1), np.zeros(1), np.zeros(1)), LINE, rule="nearest")


def _independent_rmse(est_t, est_x, est_y, tru_t, tru_x, tru_y, span):
    """The rule written as a plain loop: bisect each truth stamp into the estimate, interpolate."""
    lo, hi = max(span[0], est_t[0]), min(span[1], est_t[-1])
    sq = []
    for tk, xk, yk in zip(tru_t, tru_x, tru_y, strict=True):
        if not lo <= tk <= hi:
            continue
        j = min(max(bisect.bisect_right(est_t, tk) - 1, 0), len(est_t) - 2)
        while est_t[j + 1] == est_t[j] and j > 0:
            j -= 1
        f = (tk - est_t[j]) / (est_t[j + 1] - est_t[j])
        ex = est_x[j] + f * (est_x[j + 1] - est_x[j])
        ey = est_y[j] + f * (est_y[j + 1] - est_y[j])
        sq.append((ex - xk) ** 2 + (ey - yk) ** 2)
    return math.sqrt(sum(sq) / len(sq)), len(sq)


@pytest.mark.skipif(HANYANG is None, reason="shared data not present")
@pytest.mark.parametrize("who", ["ls", "eskf"])
def test_authors_estimates_on_a_real_recording(who):
    from forktrack.commands.score import score_files
    from forktrack.io.log_readers import read_ranges_csv, read_truth_csv

    d = HANYANG / "los_traja_case_1"
    doc = score_files(d / f"authors_{who}.csv", d / "truth.csv", d / "ranges.csv")
    est, tru = read_truth_csv(d / f"authors_{who}.csv"), read_truth_csv(d / "truth.csv")
    r, _ = read_ranges_csv(d / "ranges.csv")
    rmse, n = _independent_rmse(
        list(est.t_s), est.x_m, est.y_m, tru.t_s, tru.x_m, tru.y_m, (r.t_s.min(), r.t_s.max())
    )
    p = doc["metrics"]["position"]
    assert p["n"] == n and p["rmse_m"] == pytest.approx(rmse, rel=1e-12)
    # the ranges stop 2.4 s before the truth: those stamps are outside the reference span
    assert doc["metrics"]["coverage"]["truth_in_span"] < len(tru)
    assert 0.5 < p["rmse_m"] < 2.0  # the authors publish 1.04 (LS) / 1.12 (ESKF) by their own rule
