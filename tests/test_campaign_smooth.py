"""Campaigns score ``<config>+smooth``: the RTS-smoothed track of ``<config>`` at the same instants."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.campaign import (
    SIMULATED_RULE,
    correct_range_bias,
    run_campaign,
    run_seed_sequence,
    split_smooth,
    stream_span,
    validate_configs,
)
from forktrack.errors import ForktrackError
from forktrack.estimation import run_locator
from forktrack.estimation.smoother import smooth
from forktrack.evaluation import Track, score
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def test_split_smooth_takes_only_a_final_suffix():
    assert split_smooth("uwb+imu+nlos+smooth") == ("uwb+imu+nlos", True)
    assert split_smooth("uwb+imu") == ("uwb+imu", False)
    assert validate_configs(["uwb+smooth", "uwb"]) == ("uwb+smooth", "uwb")
    with pytest.raises(ForktrackError, match="smooth"):
        validate_configs(["uwb+smooth+imu"])


@pytest.fixture(scope="module")
def campaign():
    return run_campaign(["scenario-b"], runs=2, configs=["uwb+imu", "uwb+imu+smooth"], seed=5, workers=1)


def test_smoothed_config_equals_smoothing_the_filter_by_hand(campaign):
    loaded = load_scenario("scenario-b")
    run = simulate_run(loaded, run_seed_sequence(5, loaded.name, 1))
    ranges = correct_range_bias(run.ranges, run.profile)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, "uwb+imu", locator_config_for(loaded.scenario),
                      keep_covariance=True)  # fmt: skip
    scored = score(Track.from_estimate(smooth(est), with_yaw=True), run.truth, rule=SIMULATED_RULE,
                   span_s=stream_span(run.ranges))  # fmt: skip
    got = campaign.scenarios["scenario-b"].runs[1].configs["uwb+imu+smooth"].errors_m
    np.testing.assert_allclose(got, scored.errors_m, rtol=0, atol=1e-12)


def test_smoothing_uses_the_future_and_lowers_the_error(campaign):
    res = campaign.scenarios["scenario-b"]
    for r in res.runs:
        plain, smoothed = r.configs["uwb+imu"].errors_m, r.configs["uwb+imu+smooth"].errors_m
        assert plain.shape == smoothed.shape  # the same instants are scored
        assert np.mean(smoothed) < 0.9 * np.mean(plain)
