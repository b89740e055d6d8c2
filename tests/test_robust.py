"""Tests of the robust UWB updates (forktrack.estimation.robust, docs/nlos.md): configuration
parsing, the χ² gate against scipy's quantiles, IRLS weights against hand computation, recovery
of the unbiased solution with one biased range, diagnostics, the oracle classifier hook, and an
end-to-end check on a short scenario-a campaign."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from forktrack.errors import DataError, ForktrackError
from forktrack.estimation import (
    SENSOR_CONFIGS,
    LinkEvidence,
    LocatorConfig,
    RangeStatus,
    RobustConfig,
    config_names,
    iekf_update,
    parse_config,
    run_locator,
)
from forktrack.estimation import observations as obs
from forktrack.estimation.column_update import STRIDE, make_range_scratch, range_columns, range_iekf
from forktrack.estimation.iekf import IekfSettings
from forktrack.estimation.range_robust import deletion_outlier, irls_rho2, irls_weight, range_irls
from forktrack.estimation.robust import RobustParams, make_scratch, robust_range_update
from forktrack.streams import Anchors, RangeStream

ANCHORS_XYZ = np.array(
    [[0.0, 0, 2.5], [20, 0, 2.5], [20, 20, 2.5], [0, 20, 2.5], [10, -2, 2.5], [22, 10, 2.5]]
)
TAG_Z = 1.5
SIGMA = 0.1


def _prior(p=(8.0, 7.0), pos_sd=0.3):
    x = np.zeros(8)
    x[:2] = p
    P = np.diag([pos_sd**2, pos_sd**2, 1, 1, 1, 1, 1, 1]).astype(float)
    return x, P


def _update(x, P, y, var, *, gate=False, loo=False, mode=0, cls=False, p_soft=None, p_hard=None,
            force_open=False, rc=RobustConfig(), anchors=ANCHORS_XYZ):  # fmt: skip
    """Call the numba robust update on one cycle; returns (x, P, status, weight, (it, conv, nis, n_fail))."""
    m = y.shape[0]
    gate_thr, loo_thr = rc.thresholds()
    kc = rc.huber_k if mode == 1 else rc.cauchy_c
    rp = RobustParams(
        True,
        cls,
        gate,
        loo,
        mode,
        gate_thr,
        loo_thr,
        rc.loo_min_ranges,
        kc,
        rc.hard_reject_probability,
        rc.soft_var_scale,
        rc.hard_var_scale,
        rc.reopen_cycles,
    )
    xo, Po = np.zeros(8), np.zeros((8, 8))
    status, weight, nu = np.zeros(m, np.int64), np.zeros(m), np.zeros(m)
    ps = np.zeros(m) if p_soft is None else np.asarray(p_soft, float)
    ph = np.zeros(m) if p_hard is None else np.asarray(p_hard, float)
    consts = np.array([TAG_Z])
    aux = np.ascontiguousarray(anchors, float)
    res = robust_range_update(
        x, P, (y, var, aux), 0, m, consts, range_columns(consts, 8), IekfSettings(50, 1e-4), (ps, ph), rp,
        force_open, (xo, Po, nu), (status, weight), make_scratch(m, 3, 8), make_range_scratch(m, 8), None,
    )  # fmt: skip
    return xo, Po, status, weight, res


def _ranges_at(p, anchors=ANCHORS_XYZ):
    x = np.zeros(8)
    x[:2] = p
    return obs.range_h(x, anchors, TAG_Z)


# ------------------------------------------------------------------------------ configuration names


def test_parse_config_splits_sensors_and_strategy():
    assert parse_config("uwb") == (SENSOR_CONFIGS["uwb"], None)
    sensors, strat = parse_config("uwb+imu+flow+nlos")
    assert sensors == SENSOR_CONFIGS["uwb+imu+flow"] and strat.name == "nlos"
    sensors, strat = parse_config("uwb+imu+gate+cauchy")
    assert sensors == SENSOR_CONFIGS["uwb+imu"] and strat.gate and strat.irls == "cauchy" and not strat.loo
    for bad in ("uwb+foo", "imu", "uwb+huber+cauchy", "lidar+gate"):
        with pytest.raises(ForktrackError):
            parse_config(bad)
    names = config_names()
    assert "uwb+nlos" in names and "uwb+imu+flow+loo" in names and "uwb+imu" in names


def test_campaign_accepts_robust_configs():
    from forktrack.campaign import validate_configs

    assert validate_configs(["uwb", "uwb+nlos", "uwb+imu+flow+gate"]) == (
        "uwb",
        "uwb+nlos",
        "uwb+imu+flow+gate",
    )
    with pytest.raises(ForktrackError):
        validate_configs(["uwb+bogus"])


# ------------------------------------------------------------------------------------------ gating


def test_gate_threshold_is_chi2_one_dof_quantile():
    rc = RobustConfig(gate_probability=0.99, loo_probability=0.95)
    gate, loo = rc.thresholds()
    assert gate == pytest.approx(stats.chi2.ppf(0.99, 1))
    assert loo == pytest.approx(stats.chi2.ppf(0.95, 1))
    assert RobustConfig().thresholds()[0] == pytest.approx(stats.chi2.ppf(0.997, 1))


def test_gate_uses_each_ranges_own_innovation_variance():
    """Known innovations: range l is offset by c_l · √S_ll; it must be rejected iff c_l² > χ²₁(p)."""
    x, P = _prior()
    P[0, 1] = P[1, 0] = 0.03  # correlated position prior: S_ll differs per anchor
    a = ANCHORS_XYZ[:4]
    h, H = obs.eval_model(0, x, anchors_xyz=a, tag_z_m=TAG_Z)
    var = np.full(4, SIGMA**2)
    S_ll = np.einsum("ij,jk,ik->i", H, P, H) + var
    thr = stats.chi2.ppf(0.997, 1)
    c = np.array([0.5, math.sqrt(thr) * 0.99, math.sqrt(thr) * 1.01, 4.0])
    y = h + c * np.sqrt(S_ll)
    _, _, status, weight, res = _update(x, P, y, var, gate=True, anchors=a)
    np.testing.assert_array_equal(status, [0, 0, RangeStatus.REJECTED_GATE, RangeStatus.REJECTED_GATE])
    np.testing.assert_array_equal(weight[2:], [0.0, 0.0])
    assert res[3] == 2  # n_fail


def test_gate_is_evaluated_but_not_applied_when_the_track_is_lost():
    x, P = _prior()
    y = _ranges_at((8.0, 7.0))[:4] + np.array([0.0, 0, 0, 5.0])
    _, _, status, _, res = _update(x, P, y, np.full(4, SIGMA**2), gate=True, force_open=True,
                                   anchors=ANCHORS_XYZ[:4])  # fmt: skip
    assert np.all(status == 0) and res[3] == 1


def test_all_ranges_gated_keeps_the_prior():
    x, P = _prior(pos_sd=0.05)
    y = _ranges_at((12.0, 12.0))[:4]
    xo, Po, status, _, res = _update(x, P, y, np.full(4, SIGMA**2), gate=True, anchors=ANCHORS_XYZ[:4])
    assert np.all(status == RangeStatus.REJECTED_GATE) and res[0] == 0
    np.testing.assert_array_equal(xo, x)
    np.testing.assert_array_equal(Po, P)


# ------------------------------------------------------------------------------------------ IRLS


@pytest.mark.parametrize("e", [0.0, 0.5, 1.345, 2.0, -3.0, 10.0])
def test_irls_weights_by_hand(e):
    k, c = 1.345, 2.385
    huber = 1.0 if abs(e) <= k else k / abs(e)
    cauchy = 1.0 / (1.0 + (e / c) ** 2)
    assert irls_weight(1, e, k) == pytest.approx(huber)
    assert irls_weight(2, e, c) == pytest.approx(cauchy)
    assert irls_weight(0, e, k) == 1.0
    # 2ρ and ψ(e)/e = ρ'(e)/e are consistent (finite differences of ρ)
    for mode, kc in ((1, k), (2, c)):
        d = 1e-6
        rho_prime = (irls_rho2(mode, e + d, kc) - irls_rho2(mode, e - d, kc)) / (4 * d)
        if abs(e) > 1e-3 and abs(abs(e) - k) > 1e-3:
            assert rho_prime / e == pytest.approx(irls_weight(mode, e, kc), rel=1e-5)


def test_irls_mode_zero_equals_the_plain_iekf():
    """IRLS_NONE without the leave-one-out test is the plain range update bit for bit, and the
    generic IEKF kernel's result to rounding."""
    rng = np.random.default_rng(3)
    x, P = _prior()
    y = _ranges_at((8.2, 6.9)) + rng.normal(0, SIGMA, 6)
    var = np.full(6, SIGMA**2)
    consts, cols = np.array([TAG_Z]), (0, 1)
    xo, Po, nu, w, r = np.zeros(8), np.zeros((8, 8)), np.zeros(6), np.zeros(6), np.zeros(6)
    it, conv, nis, _, loo = range_irls(
        x, P, y, var, ANCHORS_XYZ, 6, consts, cols, IekfSettings(50, 1e-4), np.int64(0), 1.0, -1.0,
        (xo, Po, nu), w, r, make_range_scratch(6, 8), None,
    )  # fmt: skip
    xp_, Pp_, nu_ = np.zeros(8), np.zeros((8, 8)), np.zeros(6)
    ref = range_iekf(x, P, y, var, ANCHORS_XYZ, 0, 6, consts, cols, 50, 1e-4, xp_, Pp_, nu_,
                     make_range_scratch(6, 8))  # fmt: skip
    assert loo == -1 and (it, conv, nis) == ref
    np.testing.assert_array_equal(xo, xp_)
    np.testing.assert_array_equal(Po, Pp_)
    np.testing.assert_array_equal(nu, nu_)
    gen = iekf_update(x, P, y, var, 0, anchors_xyz=ANCHORS_XYZ, tag_z_m=TAG_Z)
    np.testing.assert_allclose(xo, gen.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Po, gen.P, rtol=1e-9, atol=1e-15)
    assert (it, conv, nis) == (gen.iterations, gen.converged, pytest.approx(gen.nis))


def test_irls_final_weights_match_the_residuals_at_the_solution():
    x, P = _prior()
    truth = (8.1, 7.1)
    y = _ranges_at(truth) + np.array([0.05, -0.08, 0.02, 0.0, 0.03, 2.0])
    var = np.full(6, SIGMA**2)
    rc = RobustConfig()
    for mode, kc in ((1, rc.huber_k), (2, rc.cauchy_c)):
        xo, _, status, weight, _ = _update(x, P, y, var, mode=mode)
        e = (y - obs.range_h(xo, ANCHORS_XYZ, TAG_Z)) / SIGMA
        expected = np.array([irls_weight(mode, v, kc) for v in e])
        np.testing.assert_allclose(weight, expected, rtol=2e-2, atol=2e-3)
        assert weight[5] < 0.2 and np.all(status == 0)


# --------------------------------------------------------------- one biased range: recovered solution


@pytest.mark.parametrize("strategy", ["gate", "loo", "huber", "cauchy"])
def test_robust_update_recovers_the_unbiased_solution(strategy):
    """Six noise-free ranges, one with +3 m bias (an NLOS-hard bounce): the robust update lands on
    the solution without that range; the plain update is pulled away by decimetres."""
    x, P = _prior((8.0, 7.0), pos_sd=0.5)
    truth = (8.3, 6.8)
    y = _ranges_at(truth)
    y_bad = y.copy()
    y_bad[2] += 3.0
    var = np.full(6, SIGMA**2)
    clean = iekf_update(x, P, np.delete(y, 2), np.delete(var, 2), 0, anchors_xyz=np.delete(ANCHORS_XYZ, 2, 0),
                        tag_z_m=TAG_Z)  # fmt: skip
    plain = iekf_update(x, P, y_bad, var, 0, anchors_xyz=ANCHORS_XYZ, tag_z_m=TAG_Z)
    kw = {"gate": strategy == "gate", "loo": strategy == "loo",
          "mode": {"huber": 1, "cauchy": 2}.get(strategy, 0)}  # fmt: skip
    xo, _, status, weight, _ = _update(x, P, y_bad, var, **kw)
    assert np.linalg.norm(plain.x[:2] - clean.x[:2]) > 0.2
    # rejection is exact; Huber keeps a bounded influence, Cauchy a small one (w ≈ (c σ / 3 m)²)
    tol = {"huber": 0.1, "cauchy": 0.02}.get(strategy, 1e-6)
    assert np.linalg.norm(xo[:2] - clean.x[:2]) < tol
    assert np.linalg.norm(xo[:2] - np.array(truth)) < (0.1 if strategy == "huber" else 0.05)
    if strategy in ("gate", "loo"):
        assert status[2] in (RangeStatus.REJECTED_GATE, RangeStatus.REJECTED_LOO)
        assert np.all(np.delete(status, 2) == 0)
    else:
        assert weight[2] < 0.1 and np.all(np.delete(weight, 2) > 0.9)


def test_loo_needs_four_ranges_and_a_significant_reduction():
    x, P = _prior(pos_sd=0.5)
    y = _ranges_at((8.3, 6.8))[:3]
    y[1] += 3.0
    _, _, status, _, _ = _update(x, P, y, np.full(3, SIGMA**2), loo=True, anchors=ANCHORS_XYZ[:3])
    assert np.all(status == 0)  # 3 ranges: no leave-one-out
    rng = np.random.default_rng(0)
    y = _ranges_at((8.3, 6.8)) + rng.normal(0, SIGMA, 6)
    _, _, status, _, _ = _update(x, P, y, np.full(6, SIGMA**2), loo=True)
    assert np.all(status == 0)  # consistent ranges: nothing rejected


# ------------------------------------------------------------------------------- classifier hook


def test_classifier_rejects_hard_and_inflates_soft():
    x, P = _prior()
    y = _ranges_at((8.0, 7.0))
    var = np.full(6, SIGMA**2)
    rc = RobustConfig(soft_var_scale=4.0, hard_var_scale=100.0, hard_reject_probability=0.5)
    ps = np.array([0, 1.0, 0, 0.2, 0, 0])
    ph = np.array([0, 0, 1.0, 0.3, 0, 0])
    _, _, status, weight, _ = _update(x, P, y, var, cls=True, p_soft=ps, p_hard=ph, rc=rc)
    assert status[2] == RangeStatus.REJECTED_CLASSIFIER and weight[2] == 0
    assert weight[1] == pytest.approx(0.25)
    assert weight[3] == pytest.approx(1 / (1 + 0.2 * 3 + 0.3 * 99))
    assert np.all(status[[0, 1, 3, 4, 5]] == 0)


def test_link_evidence_constructors_and_validation():
    ev = LinkEvidence.from_classes(np.array([0, 1, 2, 3]))
    np.testing.assert_array_equal(ev.p_soft, [0, 1, 0, 0])
    np.testing.assert_array_equal(ev.p_hard, [0, 0, 1, 0])
    ev = LinkEvidence.from_probabilities(np.array([[0.7, 0.2, 0.1]]))
    assert ev.p_soft[0] == pytest.approx(0.2) and ev.p_hard[0] == pytest.approx(0.1)
    with pytest.raises(ForktrackError):
        LinkEvidence(np.array([0.8]), np.array([0.5]))


# ------------------------------------------------------------------------------ locator end to end


def _stream(n_cycles=300, hard_from=100, hard_to=200, seed=1):
    """Static-ish tag on a slow line, 4 corner anchors, anchor 2 biased +3 m in a window (class 2)."""
    rng = np.random.default_rng(seed)
    a = ANCHORS_XYZ[:4]
    t = np.arange(n_cycles) * 0.1
    px, py = 6 + 0.3 * t, 8 + 0.1 * t
    d = np.sqrt(
        (px[:, None] - a[None, :, 0]) ** 2 + (py[:, None] - a[None, :, 1]) ** 2 + (TAG_Z - a[None, :, 2]) ** 2
    )
    r = d + rng.normal(0, 0.05, d.shape)
    cls = np.zeros(d.shape, np.int64)
    cls[hard_from:hard_to, 2] = 2
    r[hard_from:hard_to, 2] += 3.0
    anchors = Anchors(np.arange(4), a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy())
    rs = RangeStream(np.repeat(t, 4), np.tile(np.arange(4), n_cycles), r.reshape(-1), np.zeros(4 * n_cycles),
                     np.repeat(np.arange(n_cycles), 4), cls.reshape(-1))  # fmt: skip
    return anchors, rs, (t, px, py)


def _mae(est, truth):
    t, px, py = truth
    at = est.sensor == 0
    return float(np.mean(np.hypot(est.x_m[at] - np.interp(est.t_s[at], t, px),
                                  est.y_m[at] - np.interp(est.t_s[at], t, py))))  # fmt: skip


def test_locator_robust_configs_reject_the_biased_anchor_and_record_it():
    anchors, rs, truth = _stream()
    cfg = LocatorConfig(range_sigma_m=0.05, tag_z_m=TAG_Z)
    plain = run_locator(anchors, rs, None, None, "uwb", cfg)
    assert plain.range_status is not None and np.all(plain.range_status[4:] == RangeStatus.USED)
    assert np.all(plain.range_status[:4] == RangeStatus.INIT)
    assert "ranges_rejected_gate" not in plain.counts  # base configurations keep their counts
    hard = rs.link_class == 2
    huber = run_locator(anchors, rs, None, None, "uwb+huber", cfg)
    # Huber alone bounds the influence but does not reject: a persistent 3 m bias drags the track
    # slowly, and the residuals then stay small (docs/nlos.md); it is combined with leave-one-out
    assert _mae(huber, truth) < _mae(plain, truth)
    for name in ("uwb+gate", "uwb+loo", "uwb+cauchy", "uwb+nlos"):
        est = run_locator(anchors, rs, None, None, name, cfg)
        assert _mae(est, truth) < 0.1 * _mae(plain, truth), name
        caught = (est.range_status[hard] > 0) | (est.range_weight[hard] < 0.5)
        assert caught.mean() > 0.95, name
        los = ~hard & (est.range_status != RangeStatus.INIT)
        assert ((est.range_status[los] > 0) | (est.range_weight[los] < 0.5)).mean() < 0.05, name
        assert est.rejected.shape == est.t_s.shape and est.downweighted.shape == est.t_s.shape
        assert int(est.rejected.sum()) == int(np.count_nonzero(np.isin(est.range_status, [1, 2, 3])))
        n_rej = est.counts["ranges_rejected_gate"] + est.counts["ranges_rejected_loo"]
        assert n_rej == int(est.rejected.sum())


def test_locator_oracle_classifier_hook():
    """Oracle: the truth link classes as classifier evidence (labelled as such, an upper bound)."""
    anchors, rs, truth = _stream()
    cfg = LocatorConfig(range_sigma_m=0.05, tag_z_m=TAG_Z)
    est = run_locator(
        anchors, rs, None, None, "uwb+oracle", cfg, evidence=LinkEvidence.from_classes(rs.link_class)
    )
    hard = rs.link_class == 2
    assert np.all(est.range_status[hard] == RangeStatus.REJECTED_CLASSIFIER)
    assert est.counts["ranges_rejected_classifier"] == int(hard.sum())
    assert _mae(est, truth) < 0.05
    with pytest.raises(DataError):
        run_locator(anchors, rs, None, None, "uwb+oracle", cfg)
    with pytest.raises(DataError):
        run_locator(
            anchors, rs, None, None, "uwb+nlos", cfg, evidence=LinkEvidence.from_classes(rs.link_class[:5])
        )


def test_robust_strategy_without_outliers_matches_plain_filter():
    anchors, rs, _ = _stream(hard_from=0, hard_to=0)
    cfg = LocatorConfig(range_sigma_m=0.05, tag_z_m=TAG_Z)
    plain = run_locator(anchors, rs, None, None, "uwb", cfg)
    loo = run_locator(anchors, rs, None, None, "uwb+loo", cfg)
    if loo.counts["ranges_rejected_loo"] == 0:
        np.testing.assert_array_equal(loo.state, plain.state)


# ------------------------------------------------------------------------- short scenario-a campaign


def test_short_scenario_a_campaign_mitigated_uwb_beats_unmitigated():
    from forktrack.campaign import run_campaign

    res = run_campaign(
        ["scenario-a"], runs=2, configs=["uwb", "uwb+nlos", "uwb+oracle"], seed=2019, keep_runs=0
    )
    sr = res.scenarios["scenario-a"]
    plain, nlos, oracle = (sr.config_summary(c)["mae_m"] for c in ("uwb", "uwb+nlos", "uwb+oracle"))
    assert nlos < plain and oracle < plain
    scr = sr.screening_summary("uwb+nlos")
    assert scr["nlos_hard_caught_fraction"] > 0.9 and scr["los_caught_fraction"] < 0.1
    assert sr.screening_summary("uwb") is None


def _deletion_statistic(y, var, m, h, H, cols, P_hat):
    """deletion_outlier on rows h, compact H (m × len(cols)) laid out as the range kernels' scratch."""
    oh = 8
    w = np.zeros(oh + (STRIDE + 1) * m)
    w[oh : oh + m] = h
    for j in range(m):
        w[oh + m + STRIDE * j : oh + m + STRIDE * j + len(cols)] = H[j]
    return deletion_outlier(y, var, m, w, oh, oh + m, cols, P_hat)


def _map_cost(x, x_prior, P_prior, y, var, lin_H):
    e = y - lin_H @ x
    d = x - x_prior
    return float(e @ (e / var) + d @ np.linalg.solve(P_prior, d))


def test_deletion_statistic_is_the_cost_reduction_of_leaving_a_measurement_out():
    """For a linear model the leave-one-out test's closed form D_l = ê_l²/(R_l − H_l P̂ H_lᵀ) at the
    all-measurements solution equals Γ − Γ₋ₗ, the drop of the minimum MAP cost when measurement l
    is left out — each minimum found here by its own update (a linear h: the IEKF is exact)."""
    rng = np.random.default_rng(5)
    m = 5
    lin_H = np.zeros((m, 8))
    lin_H[:, :2] = rng.normal(size=(m, 2))
    lin_H[:, 4] = rng.normal(size=m)
    x_prior = rng.normal(size=8)
    A = rng.normal(size=(8, 8))
    P_prior = A @ A.T + np.eye(8)
    var = rng.uniform(0.05, 0.3, m)
    y = lin_H @ (x_prior + rng.normal(size=8)) + rng.normal(0, 0.2, m)
    y[3] += 4.0  # one gross outlier: the largest statistic
    code = int(obs.ObsKind.LINEAR)
    full = iekf_update(x_prior, P_prior, y, var, code, lin_H=lin_H, tol=1e-12)
    gam = _map_cost(full.x, x_prior, P_prior, y, var, lin_H)
    drops = []
    for leave in range(m):
        keep = np.arange(m) != leave
        sub = iekf_update(x_prior, P_prior, y[keep], var[keep], code, lin_H=lin_H[keep], tol=1e-12)
        drops.append(gam - _map_cost(sub.x, x_prior, P_prior, y[keep], var[keep], lin_H[keep]))
    cols = (0, 1, 4)
    best_l, best = _deletion_statistic(y, var, m, lin_H @ full.x, lin_H[:, cols], cols, full.P)
    assert best_l == int(np.argmax(drops)) == 3
    assert best == pytest.approx(max(drops), rel=1e-8)
