"""The optional range-offset state b (run_locator(..., estimate_range_bias=True)): every range
observes ‖p − a‖ + b. Analytic checks: the range model's Jacobian in b by finite differences, a
known constant offset of +0.3 m recovered within 2σ by the batch locator (plain and robust) and
the online locator, and a run without the state ignoring column 8 entirely."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forktrack.estimation import LocatorConfig, run_locator
from forktrack.estimation.models import registry
from forktrack.estimation.models.builtin import ObsKind
from forktrack.estimation.motion import RANGE_BIAS
from forktrack.estimation.online import run_online
from forktrack.streams import Anchors, RangeStream

ANCHORS = Anchors(
    np.array([10, 11, 12, 13]), np.array([0.0, 20, 20, 0]), np.array([0.0, 0, 20, 20]), np.full(4, 2.5)
)
TAG_Z = 1.5
OFFSET = 0.3
SIGMA = 0.1


def circle_ranges(seed: int, duration: float = 60.0) -> tuple[RangeStream, np.ndarray]:
    """Ranges at 10 Hz to the four anchors from a 5 m circle at 1 m/s, + OFFSET + N(0, SIGMA²)."""
    t = np.arange(0.0, duration, 0.1)
    th = 0.2 * t
    pos = np.column_stack([10 + 5 * np.sin(th), 10 - 5 * np.cos(th)])
    a = ANCHORS.positions()
    p3 = np.column_stack([pos, np.full(t.shape[0], TAG_Z)])
    d = np.linalg.norm(p3[:, None, :] - a[None], axis=2)
    d = d + OFFSET + SIGMA * np.random.default_rng(seed).standard_normal(d.shape)
    n, m = d.shape
    rs = RangeStream(
        np.repeat(t, m), np.tile(ANCHORS.anchor_id, n), d.reshape(-1), np.zeros(n * m),
        np.repeat(np.arange(n), m), np.zeros(n * m, dtype=np.int64),
    )  # fmt: skip
    return rs, pos


def test_range_model_jacobian_in_b_and_no_column_8_without_it():
    mdl = registry.model(ObsKind.RANGE)
    x9 = np.array([3.0, 4.0, 0.5, -0.2, 0.1, 0.0, 0.3, 0.05, 0.25])
    aux = ANCHORS.positions()
    consts = np.array([TAG_Z])
    h9, H9 = mdl.h_and_jacobian(x9, aux, consts)
    h8, H8 = mdl.h_and_jacobian(x9[:8], aux, consts)
    np.testing.assert_array_equal(h9 - 0.25, h8)  # exact: h = d + b
    assert H8.shape == (4, 8) and np.all(H8[:, 2:] == 0)
    eps = 1e-6
    for k in range(9):
        e = np.zeros(9)
        e[k] = eps
        fd = (mdl.h_and_jacobian(x9 + e, aux, consts)[0] - mdl.h_and_jacobian(x9 - e, aux, consts)[0]) / (
            2 * eps
        )
        np.testing.assert_allclose(H9[:, k], fd, atol=1e-7)


@pytest.mark.parametrize("config", ["uwb", "uwb+nlos"])
def test_known_offset_recovered_within_two_sigma(config):
    cfg = LocatorConfig(tag_z_m=TAG_Z, range_sigma_m=SIGMA, range_bias_rw_density=0.0)
    for seed in range(3):
        ranges, _ = circle_ranges(seed)
        est = run_locator(ANCHORS, ranges, None, None, config, cfg, estimate_range_bias=True)
        assert est.state.shape[1] == RANGE_BIAS + 1
        b, s = est.range_bias_m[-1], est.range_bias_sigma_m[-1]
        assert 0 < s < 0.05
        assert abs(b - OFFSET) < 2 * s, (seed, b, s)
        plain = run_locator(ANCHORS, ranges, None, None, config, cfg)
        assert plain.range_bias_m is None and plain.state.shape[1] == RANGE_BIAS


def test_offset_state_lowers_the_error_and_online_matches_batch():
    cfg = LocatorConfig(tag_z_m=TAG_Z, range_sigma_m=SIGMA)
    ranges, pos = circle_ranges(7)
    t = np.arange(0.0, 60.0, 0.1)
    errs = []
    for on in (False, True):
        est = run_locator(ANCHORS, ranges, None, None, "uwb", cfg, estimate_range_bias=on)
        i = np.searchsorted(t, est.t_s - 1e-9)
        half = est.t_s > 30.0
        errs.append(np.sqrt(np.mean(np.sum((np.column_stack([est.x_m, est.y_m]) - pos[i]) ** 2, 1)[half])))
    # an unmodelled common +0.3 m offset pushes the fix radially off the anchors' centroid
    # (0.128 m RMS on this run); estimating b removes most of it (0.045 m)
    assert errs[1] < 0.5 * errs[0], errs
    batch = run_locator(ANCHORS, ranges, None, None, "uwb+nlos", cfg, estimate_range_bias=True)
    online = run_online(ANCHORS, ranges, None, None, "uwb+nlos", cfg, estimate_range_bias=True)
    np.testing.assert_allclose(online.state, batch.state, rtol=0, atol=1e-9)
    np.testing.assert_allclose(online.range_bias_sigma_m, batch.range_bias_sigma_m, rtol=1e-9)


def test_bias_settings_validated():
    from forktrack.errors import ForktrackError

    with pytest.raises(ForktrackError, match="range_bias_rw_density"):
        dataclasses.replace(LocatorConfig(), range_bias_rw_density=-1.0)
    with pytest.raises(ForktrackError, match="range_bias_sigma_m"):
        dataclasses.replace(LocatorConfig(), range_bias_sigma_m=0.0)
