"""The anchor-offset block (estimation/anchor_offsets.py): its transition, the sequential range
update against a dense reference, the locator's wiring, and the errors a user can meet.

The reference here is independent of the kernels: a dense Gauss–Newton IEKF on the whole state
with H by central finite differences of h(x) = ‖(p_tag, z̄) − a‖ + b + o_k, the transition as the
matrices D P Dᵀ + Q."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from forktrack.errors import DataError, ForktrackError
from forktrack.estimation import LocatorConfig
from forktrack.estimation.anchor_offsets import (
    anchor_offsets,
    decay_offset,
    offset_range_update,
    with_anchor_offsets,
)
from forktrack.estimation.augmented import anchor_offset_track
from forktrack.estimation.column_update import make_range_scratch
from forktrack.estimation.locator import run_locator
from forktrack.estimation.motion import StateLayout
from forktrack.estimation.online import OnlineLocator, run_online
from forktrack.estimation.robust import RangeStatus
from forktrack.estimation.smoother import smooth
from forktrack.streams import Anchors, RangeStream

TAG_Z, LX, LY = 1.5, 0.3, -0.2
RB = 8  # the common range offset b
OB = 9  # o_0: three anchors' offsets at 9, 10, 11
N = 12
ANCHORS = np.array([[0.0, 0.0, 3.0], [12.0, 1.0, 2.5], [5.0, 10.0, 3.2]])


def random_prior(rng):
    x = np.zeros(N)
    x[:2] = (4.0, 3.0)
    x[2:6] = rng.normal(0, 0.3, 4)
    x[6] = 0.7
    x[RB] = 0.05
    x[OB:] = rng.normal(0, 0.03, 3)
    A = rng.normal(0, 1, (N, N))
    P = A @ A.T * 1e-3 + np.diag([0.04, 0.04, 0.1, 0.1, 0.2, 0.2, 0.01, 0.05, 0.01, 0.003, 0.003, 0.003])
    return x, P


def h_full(x, a):
    c, s = np.cos(x[6]), np.sin(x[6])
    p = np.array([x[0] + LX * c - LY * s, x[1] + LX * s + LY * c, TAG_Z])
    return np.linalg.norm(p - a)


def reference_update(x, P, y, r, a, oi):
    """Dense IEKF of one range: x_{i+1} = x⁻ + K_i (y − h(x_i) − H_i (x⁻ − x_i)) to convergence,
    P = (I − K H) P⁻ at the last iterate; NIS at the prior."""

    def h(v):
        return h_full(v, a) + v[RB] + v[oi]

    def jac(v):
        J = np.zeros(N)
        for i in range(N):
            e = np.zeros(N)
            e[i] = 1e-6
            J[i] = (h(v + e) - h(v - e)) / 2e-6
        return J

    H0 = jac(x)
    nis = (y - h(x)) ** 2 / (H0 @ P @ H0 + r)
    xi = x.copy()
    for _ in range(100):
        H = jac(xi)
        K = P @ H / (H @ P @ H + r)
        xn = x + K * (y - h(xi) - H @ (x - xi))
        done = np.max(np.abs(xn - xi)) < 1e-13
        xi = xn
        if done:
            break
    H = jac(xi)
    K = P @ H / (H @ P @ H + r)
    return xi, (np.eye(N) - np.outer(K, H)) @ P, nis


def test_decay_is_the_transition_D_P_D_plus_Q():
    rng = np.random.default_rng(3)
    x, P = random_prior(rng)
    phi, var = 0.6, 0.05**2
    D = np.eye(N)
    D[10, 10] = phi
    want_x, want_P = D @ x, D @ P @ D.T
    want_P[10, 10] += var * (1 - phi**2)
    decay_offset(x, P, 10, phi, var)
    np.testing.assert_allclose(x, want_x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(P, want_P, rtol=0, atol=1e-15)


def test_a_stationary_offset_stays_stationary():
    """From its stationary variance σ_o², any chain of transitions keeps Var o = σ_o²."""
    x, P = np.zeros(1), np.array([[0.056**2]])
    for phi in (0.9, 0.1, 0.5, 1.0, 0.0):
        decay_offset(x, P, 0, phi, 0.056**2)
        assert P[0, 0] == pytest.approx(0.056**2, rel=1e-14)


def test_sequential_update_equals_the_dense_reference():
    """Three ranges of one batch: anchor 0 first seen (no transition), anchors 1 and 2 seen before
    at known distances (transition by exp(−|Δd|/ℓ)); state, covariance, NIS and the distance
    memory against the dense reference."""
    rng = np.random.default_rng(11)
    x, P = random_prior(rng)
    length, var = 0.3, 0.056**2
    d_prev = np.array([np.nan, h_full(x, ANCHORS[1]) - 0.12, h_full(x, ANCHORS[2]) + 0.05])
    y = np.array([h_full(x, a) for a in ANCHORS]) + x[RB] + x[OB:] + np.array([0.08, -0.05, 0.03])
    r = np.array([0.04, 0.05, 0.03]) ** 2
    aux = np.column_stack([ANCHORS, np.arange(3.0)])
    consts = np.array([TAG_Z, LX, LY, RB, OB], float)

    xr, Pr, nis_r = x.copy(), P.copy(), 0.0
    d_ref = d_prev.copy()
    for k in range(3):
        if np.isfinite(d_ref[k]):
            phi = np.exp(-abs(h_full(xr, ANCHORS[k]) - d_ref[k]) / length)
            D = np.eye(N)
            D[OB + k, OB + k] = phi
            xr, Pr = D @ xr, D @ Pr @ D.T
            Pr[OB + k, OB + k] += var * (1 - phi**2)
        xr, Pr, nis = reference_update(xr, Pr, y[k], r[k], ANCHORS[k], OB + k)
        nis_r += nis
        d_ref[k] = h_full(xr, ANCHORS[k])

    off = anchor_offsets(OB, 3, np.sqrt(var), length)
    off.d_last[:] = d_prev
    xo, Po, nu = np.zeros(N), np.zeros((N, N)), np.zeros(4)
    w = make_range_scratch(4, N)
    it, conv, nis = offset_range_update(x, P, y, r, aux, 0, 3, consts, (0, 1, 6, RB), -1, off, 50, 1e-12,
                                        xo, Po, nu, w)  # fmt: skip
    assert conv and it >= 3
    np.testing.assert_allclose(x, xr, rtol=0, atol=1e-8)
    np.testing.assert_allclose(P, Pr, rtol=0, atol=1e-9)
    assert nis == pytest.approx(nis_r, rel=1e-6)
    np.testing.assert_allclose(off.d_last, d_ref, rtol=0, atol=1e-8)


def test_prior_appends_independent_offsets():
    x0, P0 = np.arange(3.0), np.diag([1.0, 2.0, 3.0])
    x, P = with_anchor_offsets(x0, P0, 2, 0.05)
    np.testing.assert_array_equal(x, [0, 1, 2, 0, 0])
    np.testing.assert_array_equal(P, np.diag([1.0, 2.0, 3.0, 0.05**2, 0.05**2]))


def static_log(offsets_m, seed=5, cycles=400, one_at_a_time=False):
    """A tag parked at (6, 4) ranging four anchors at 10 Hz; each anchor's range carries a
    constant offset plus white noise of 0.03 m."""
    rng = np.random.default_rng(seed)
    xyz = np.array([[0.0, 0.0, 3.0], [12.0, 0.0, 3.0], [12.0, 9.0, 3.0], [0.0, 9.0, 3.0]])
    anchors = Anchors(np.array(["A", "B", "C", "D"]), xyz[:, 0], xyz[:, 1], xyz[:, 2])
    d = np.linalg.norm(np.array([6.0, 4.0, 1.5]) - xyz, axis=1)
    t = np.repeat(np.arange(cycles) * 0.1, 4) + np.tile(np.arange(4) * 1e-3, cycles)
    aid = np.tile(anchors.anchor_id, cycles)
    r = np.tile(d + offsets_m, cycles) + rng.normal(0, 0.03, 4 * cycles)
    seq = np.arange(4 * cycles) if one_at_a_time else np.repeat(np.arange(cycles), 4)
    n = r.shape[0]
    return anchors, RangeStream(t, aid, r, np.full(n, -80.0), seq, np.zeros(n, np.int64))


def test_parked_tag_learns_its_anchors_constant_offsets_consistently():
    """A parked tag never changes its distances (φ = 1): each o_k is a constant the filter keeps
    learning. Two of the four offsets' combinations look like a position shift; the others (the
    common offset among them) are what the ranges tell apart, so the offsets' NEES stays within
    χ²₄'s 99.9 % bound and Σ o_k's σ falls below half its prior (2 σ_o)."""
    true = np.array([0.10, -0.05, 0.08, 0.02])
    anchors, ranges = static_log(true)
    cfg = LocatorConfig(estimate_anchor_offsets=True, anchor_offset_white_sigma_m=0.03,
                        anchor_offset_sigma_m=0.1, anchor_offset_length_m=0.05)  # fmt: skip
    est = run_locator(anchors, ranges, None, None, "uwb", cfg, keep_covariance=True)
    assert est.layout == StateLayout(anchor_offsets=4)
    values, sigma = anchor_offset_track(est)
    assert values.shape == (len(est), 4) and np.all(values[0] == 0)
    assert sigma[0] == pytest.approx([0.1] * 4)
    e = values[-1] - true
    assert e @ np.linalg.solve(est.P[-1, 8:, 8:], e) < 18.47  # χ²₄ 99.9 %
    assert np.sqrt(est.P[-1, 8:, 8:].sum()) < 0.5 * 2 * 0.1


def test_offsets_redrawn_at_every_range_are_white_noise():
    """ℓ → 0: every observation of an anchor finds its offset decorrelated (φ = 0), a fresh
    N(0, σ_o²) draw — the plain filter's white range of σ² = σ_w² + σ_o², marginally. With one
    range per batch (sequential and joint updates are then one update) and the IEKF run to
    convergence, the paper's 8 states and the NIS are the plain filter's."""
    anchors, ranges = static_log(np.zeros(4), one_at_a_time=True)
    common = dict(tol=1e-14, max_iter=50)
    plain = run_locator(anchors, ranges, None, None, "uwb", LocatorConfig(range_sigma_m=0.05, **common))
    cfg = LocatorConfig(estimate_anchor_offsets=True, anchor_offset_white_sigma_m=0.03,
                        anchor_offset_sigma_m=0.04, anchor_offset_length_m=1e-12, **common)  # fmt: skip
    est = run_locator(anchors, ranges, None, None, "uwb", cfg)
    # (to rounding: the iterations differ in their coordinates; positions agree to ~1e-8 m)
    np.testing.assert_allclose(est.state[:, :2], plain.state[:, :2], rtol=0, atol=1e-7)
    np.testing.assert_allclose(est.state[:, :8], plain.state, rtol=0, atol=1e-6)
    np.testing.assert_allclose(est.nis, plain.nis, rtol=0, atol=1e-6, equal_nan=True)


def test_online_equals_batch_with_offsets():
    anchors, ranges = static_log(np.array([0.1, 0.0, -0.1, 0.05]), cycles=100)
    cfg = LocatorConfig(estimate_anchor_offsets=True)
    est = run_locator(anchors, ranges, None, None, "uwb", cfg)
    on = run_online(anchors, ranges, None, None, "uwb", cfg)
    np.testing.assert_allclose(on.state[-1], est.state[-1], rtol=1e-9, atol=1e-12)


def test_smoother_and_anchor_changes_are_refused_clearly():
    anchors, ranges = static_log(np.zeros(4), cycles=50)
    cfg = LocatorConfig(estimate_anchor_offsets=True)
    est = run_locator(anchors, ranges, None, None, "uwb", cfg, keep_covariance=True)
    with pytest.raises(ForktrackError, match="estimate_anchor_offsets: the RTS smoother"):
        smooth(est)
    loc = OnlineLocator(anchors, "uwb", cfg)
    three = Anchors(anchors.anchor_id[:3], anchors.x_m[:3], anchors.y_m[:3], anchors.z_m[:3])
    with pytest.raises(DataError, match=r"anchor_id: the anchor list changed \(4 → 3 anchors"):
        loc.set_anchors(three)
    shuffled = Anchors(anchors.anchor_id[::-1], anchors.x_m[::-1], anchors.y_m[::-1], anchors.z_m[::-1])
    with pytest.raises(DataError, match="the anchor list changed"):
        loc.set_anchors(shuffled)
    moved = Anchors(anchors.anchor_id, anchors.x_m + 0.1, anchors.y_m, anchors.z_m)
    loc.set_anchors(moved)  # the same anchors, surveyed again: kept
    empty = Anchors(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros(0))
    with pytest.raises(DataError, match="estimate_anchor_offsets: needs the anchors"):
        OnlineLocator(empty, "uwb", cfg)


@pytest.mark.parametrize(
    "key", ["anchor_offset_sigma_m", "anchor_offset_length_m", "anchor_offset_white_sigma_m"]
)
def test_levels_must_be_positive(key):
    with pytest.raises(ForktrackError, match=f"{key}: must be > 0"):
        dataclasses.replace(LocatorConfig(), **{key: 0.0})


def test_ros_pipeline_takes_the_offsets_with_a_fixed_anchor_list_only(tmp_path):
    from forktrack.ros.pipeline import Pipeline, Settings

    (tmp_path / "loc.yaml").write_text("estimate_anchor_offsets: true\n")
    (tmp_path / "anchors.csv").write_text("anchor_id,x_m,y_m,z_m\nA,0,0,3\nB,12,0,3\nC,12,9,3\nD,0,9,3\n")
    loc_yaml, csv = str(tmp_path / "loc.yaml"), str(tmp_path / "anchors.csv")
    with pytest.raises(
        ForktrackError, match="--locator-config: estimate_anchor_offsets needs a fixed anchor list"
    ):
        Pipeline(Settings(locator_config=loc_yaml))
    pipe = Pipeline(Settings(locator_config=loc_yaml, anchors_csv=csv, config="uwb"))
    assert pipe.make_locator().layout == StateLayout(anchor_offsets=4)


def test_gate_with_offsets_on_clean_ranges_is_the_plain_offset_filter():
    """A gate that rejects nothing leaves the robust update the plain IEKF (range_irls without
    IRLS and leave-one-out is range_iekf): `uwb+gate` and `uwb` with the offsets give one track."""
    anchors, ranges = static_log(np.array([0.05, -0.03, 0.02, 0.0]), cycles=200)
    cfg = LocatorConfig(estimate_anchor_offsets=True, anchor_offset_white_sigma_m=0.03)
    plain = run_locator(anchors, ranges, None, None, "uwb", cfg)
    gated = run_locator(anchors, ranges, None, None, "uwb+gate", cfg)
    assert gated.counts["ranges_rejected_gate"] == 0
    np.testing.assert_allclose(gated.state, plain.state, rtol=0, atol=1e-12)


def test_robust_offsets_reject_an_outlier_and_online_matches_batch():
    """`nlos` with the offsets is gate + Huber + classifier (leave-one-out has no batch to
    compare, anchor_offsets.per_range_strategy): one range +5 m off (a multipath spike) fails
    the gate and is not used, the track is unmoved by it, and the online locator gives the
    batch's states. `loo` alone becomes the gate too."""
    anchors, ranges = static_log(np.zeros(4), cycles=200)
    r = ranges.range_m.copy()
    bad = 4 * 120 + 2
    r[bad] += 5.0
    spiky = dataclasses.replace(ranges, range_m=r)
    cfg = LocatorConfig(estimate_anchor_offsets=True, anchor_offset_white_sigma_m=0.03)
    est = run_locator(anchors, spiky, None, None, "uwb+nlos", cfg)
    assert est.range_status[bad] == RangeStatus.REJECTED_GATE
    assert est.counts["ranges_rejected_gate"] == 1
    clean = run_locator(anchors, ranges, None, None, "uwb+nlos", cfg)
    assert np.max(np.hypot(est.x_m - clean.x_m, est.y_m - clean.y_m)) < 0.02
    loo = run_locator(anchors, spiky, None, None, "uwb+loo", cfg)
    assert loo.range_status[bad] == RangeStatus.REJECTED_GATE and loo.counts["ranges_rejected_loo"] == 0
    on = run_online(anchors, spiky, None, None, "uwb+nlos", cfg)
    np.testing.assert_allclose(on.state[-1], est.state[-1], rtol=1e-9, atol=1e-12)
