"""Two-level channel model: per-link persistent offset + per-ranging noise (profile block, field,
sensor, fit, simulator). Expected values are computed by hand in each test."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
import yaml
from scipy.special import ndtr

from forktrack.channel import get_profile, load_profile, save_profile
from forktrack.channel.link_offsets import ClassLinkOffsets, LinkOffsetModel, between_sigma, quantile_map
from forktrack.errors import ProfileError
from forktrack.sensors.link_field import LinkField
from forktrack.sensors.uwb import apparent_distance, simulate_ranges

LOS, HARD = 0, 2


def two_level(profile, **classes) -> object:
    return dataclasses.replace(profile, link_offsets=LinkOffsetModel(1.0, tuple(classes.items())))


def test_quantile_map_by_hand():
    v = (3.0, 0.0, 1.0)  # sorted 0, 1, 3 at p = 1/6, 1/2, 5/6
    u = np.array([0.01, 1 / 6, 1 / 3, 0.5, 2 / 3, 0.99])
    assert np.allclose(quantile_map(v, u), [0.0, 0.0, 0.5, 1.0, 2.0, 3.0])
    assert np.allclose(quantile_map((2.5,), u), 2.5)
    assert np.allclose(between_sigma([0.5, 0.05], 0.1), [np.sqrt(0.24), 0.0])


def test_field_is_a_unit_gaussian_field_with_the_stated_correlation():
    lam, delta = 1.5, np.array([0.0, 0.75, 1.5, 3.0])
    xy = np.c_[2.0 + delta, np.full(delta.size, -1.0)]  # points along x
    z = np.stack([LinkField(np.random.default_rng(s), 2, lam).at(xy)[0] for s in range(3000)])  # (R, 4, 2)
    a = z[:, :, 0]
    assert abs(a.mean()) < 0.05 and abs(a.var() - 1.0) < 0.06
    corr = np.array([np.corrcoef(a[:, 0], a[:, k])[0, 1] for k in range(delta.size)])
    assert np.allclose(corr, np.exp(-(delta**2) / (2 * lam**2)), atol=0.05)  # 1, .88, .61, .14
    assert abs(np.corrcoef(z[:, 1, 0], z[:, 1, 1])[0, 1]) < 0.06  # anchors independent
    f1, f2 = (LinkField(np.random.default_rng(7), 3, lam) for _ in range(2))
    assert np.array_equal(f1.at(xy), f2.at(xy))  # reproducible from the seed
    per_link = np.repeat(xy[:, None, :], 3, axis=1)
    assert np.array_equal(f1.at(xy), f1.at(per_link))
    with pytest.raises(ValueError, match="tag_xy"):
        f1.at(np.zeros((4, 2, 2)))


def test_sensor_draws_a_persistent_offset_and_small_noise():
    base = get_profile("gtec-2020")
    n, L = 4000, 6.0
    sig_t = float(base.curves(HARD, L + base.curves(HARD, L)[0])[1])  # σ at L' (offset 0 for NLOS-hard)
    m = ClassLinkOffsets(effects=(-1.0, 1.0), within_sigma_m=0.1, rss_effects=(-1.0, 1.0),
                         rss_within_sigma_db=0.05, rss_loss_slope=-0.2)  # fmt: skip
    prof = two_level(base, nlos_hard=m)
    lc, path = np.full((n, 2), HARD), np.full((n, 2), L)
    # anchor 0: z = 0 → u = ½ → Q = 0; anchor 1: z = 1 → u = 0.84 → Q = 1 (beyond p = ¾)
    link_z = np.zeros((2, n, 2))
    link_z[:, :, 1] = 1.0
    s = simulate_ranges(np.arange(n, dtype=float), np.array([0, 1]), lc, path, prof, np.random.default_rng(3),
                        link_z=link_z, loss_db=np.full((n, 2), 10.0))  # fmt: skip
    r = s.range_m.reshape(n, 2)
    tau = np.sqrt(sig_t**2 - 0.1**2)
    assert abs(r[:, 0].mean() - L) < 0.01 and abs(r[:, 1].mean() - (L + tau)) < 0.01
    assert np.allclose(r.std(axis=0), 0.1, rtol=0.05)  # within-placement noise, not σ_t
    rss = s.rss_dbm.reshape(n, 2)
    p_mean, p_sig = (float(v) for v in base.curves(HARD, L)[2:])
    assert p_sig > 0.1
    tau_p = np.sqrt(p_sig**2 - 0.05**2)
    assert abs(rss[:, 0].mean() - (p_mean - 2.0)) < 0.05  # s·ℓ = −0.2 × 10 dB
    assert abs(rss[:, 1].mean() - (p_mean - 2.0 + tau_p)) < 0.05
    # without the field values the block is ignored: the independent draws of the plain profile
    a = simulate_ranges(np.arange(n, dtype=float), np.array([0, 1]), lc, path, prof, np.random.default_rng(3))
    b = simulate_ranges(np.arange(n, dtype=float), np.array([0, 1]), lc, path, base, np.random.default_rng(3))
    assert np.array_equal(a.range_m, b.range_m) and np.array_equal(a.rss_dbm, b.rss_dbm)
    with pytest.raises(ValueError, match="link_z"):
        simulate_ranges(np.arange(n, dtype=float), np.array([0, 1]), lc, path, prof, np.random.default_rng(3),
                        link_z=np.zeros((2, n, 1)))  # fmt: skip


def test_marginal_spread_is_the_profile_sigma():
    """Over many links the two-level draws keep the σ curve's total spread (ζ with unit RMS)."""
    base = get_profile("gtec-2020")
    zeta = (-1.5, -0.5, 0.5, 1.5)
    zeta = tuple(np.array(zeta) / np.sqrt(np.mean(np.square(zeta))))
    prof = two_level(base, los=ClassLinkOffsets(zeta, 0.02, zeta, 0.3))
    n, L = 20000, 4.0
    link_z = np.random.default_rng(1).standard_normal((2, 1, n))
    s = simulate_ranges(np.arange(1, dtype=float), np.arange(n), np.zeros((1, n), int), np.full((1, n), L),
                        prof, np.random.default_rng(2), link_z=link_z)  # fmt: skip
    d_app = L + float(base.curves(LOS, L)[0])
    sig = float(base.curves(LOS, d_app)[1])
    # the 4-point Q (interpolated) has variance a little below 1: (1.5²·¼·2 + ...) by the p_i grid
    q = quantile_map(zeta, ndtr(np.random.default_rng(9).standard_normal(200000)))
    expected = np.sqrt((sig**2 - 0.02**2) * q.var() + 0.02**2)
    assert abs(s.range_m.std() - expected) < 0.02 * expected


def test_profile_file_round_trip_and_bad_blocks(tmp_path):
    m = ClassLinkOffsets((0.5, -1.0), 0.05, (1.0, -1.0), 0.4, -0.1)
    prof = two_level(get_profile("gtec-2020"), nlos_hard=m)
    save_profile(prof, tmp_path / "p.yaml")
    back = load_profile(tmp_path / "p.yaml")
    assert back == prof and back.link_offsets.of_class(HARD).effects == (-1.0, 0.5)
    assert back.link_offsets.of_class(LOS) is None
    assert pickle.loads(pickle.dumps(prof)) == prof  # campaign workers get the block too
    assert prof != get_profile("gtec-2020")
    doc = yaml.safe_load((tmp_path / "p.yaml").read_text())
    for edit, field in (
        (lambda d: d["link_offsets"]["classes"]["nlos_hard"].update(effects="x"), "nlos_hard"),
        (lambda d: d["link_offsets"]["classes"]["nlos_hard"].update(within_sigma_m=-1.0), "within_sigma_m"),
        (lambda d: d["link_offsets"]["classes"].update(wet={}), "wet"),
        (lambda d: d["link_offsets"].update(correlation_m=0), "correlation_m"),
        (lambda d: d["link_offsets"]["classes"]["nlos_hard"].pop("effects"), "missing"),
    ):
        bad = yaml.safe_load(yaml.safe_dump(doc))
        edit(bad)
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(ProfileError, match=field) as e:
            load_profile(tmp_path / "bad.yaml")
        assert "bad.yaml" in str(e.value) and "link_offsets" in str(e.value)


def test_placement_effects_by_hand():
    from forktrack.channel.fit import FitConfig
    from forktrack.channel.link_fit import placement_effects

    b = np.array([0.3, -0.2, 0.5, 0.0])  # true placement offsets; 10 rows each, noise ±0.05
    groups = np.repeat(np.array(["g0", "g1", "g2", "g3"]), 10)
    eps = np.tile([0.05, -0.05], 20)
    y = np.repeat(b, 10) + eps
    d = np.full(y.size, 3.0)  # one distance: the mean network is a constant, the others' mean
    params = {"mean": {"layers": 1, "units": 2, "activation": "tanh", "lam": 1e-6}}
    eff, within = placement_effects(d, y, groups, params, 0, FitConfig(max_iter=500))
    loo = np.array([b[i] - np.delete(b, i).mean() for i in range(4)])
    assert np.allclose(eff, loo, atol=0.01)
    assert np.isclose(within, np.sqrt(40 * 0.0025 / 36))  # pooled: Σ (y − ȳ_g)² / (N − G)


def test_loo_joint_nll_by_hand():
    """Three placements; leaving one out, the other two have equal ζ = 1, so G₋g is a point mass and
    the two-level NLL is a plain Gaussian sum at offset τ_g·1 (hand formula below)."""
    from forktrack.channel.link_fit import loo_joint_nll

    r = np.array([0.5, 0.6, 0.4, 0.5, 0.55, 0.45])
    groups = np.repeat(np.array(["a", "b", "c"]), 2)
    zeta, tau, sw, st = np.ones(3), np.array([0.5, 0.5, 0.5]), 0.05, 0.4
    ind, two = loo_joint_nll(r, groups, np.full(6, st), sw, zeta, tau)

    def nll(x, mu, s):
        return np.sum(0.5 * np.log(2 * np.pi * s**2) + (x - mu) ** 2 / (2 * s**2))

    assert np.isclose(ind, nll(r, 0.0, st) / 6)
    assert np.isclose(two, nll(r, 0.5, sw) / 6)
    assert two < ind  # clumps at their offset: the two-level model is far more likely


def test_standardised_offsets_have_unit_rms():
    from forktrack.channel.link_fit import standardised

    z = standardised(np.array([0.2, -0.4, 1.0]), np.array([0.5, 0.5, 1.0]), 0.3)
    tau = np.array([0.4, 0.4, np.sqrt(0.91)])
    raw = np.array([0.2, -0.4, 1.0]) / tau
    assert np.allclose(z, np.sort(raw / np.sqrt(np.mean(raw**2))))


def test_simulator_links_keep_their_offset_while_the_tag_stays_near(tmp_path):
    """scenario-b with a two-level LOS model (σ_w ≪ σ): the range error of one anchor is strongly
    correlated from cycle to cycle (the forklift moves ≤ 0.2 m per cycle, λ = 1 m: field correlation
    ≥ 0.98); reproducible from the seed; with the plain profile it is white."""
    from forktrack.scenario import load_scenario
    from forktrack.simulation import simulate_run

    base = get_profile("gtec-2020")
    zeta = (-1.2, -0.4, 0.4, 1.2)
    prof = two_level(base, los=ClassLinkOffsets(zeta, 0.001, zeta, 0.01))  # nearly all persistent
    loaded = load_scenario("scenario-b")
    runs = [simulate_run(loaded, 5, profile=p) for p in (prof, prof, base)]
    assert np.array_equal(runs[0].ranges.range_m, runs[1].ranges.range_m)

    def lag1(run) -> float:
        r = run.ranges
        a = r.anchor_id == r.anchor_id[0]
        cyc = np.searchsorted(run.cycle_t_s, r.t_s[a])
        j = list(run.anchors.anchor_id).index(r.anchor_id[0])
        lc = run.links.link_class[cyc, j]
        e = r.range_m[a] - apparent_distance(base, lc, run.links.path_m[cyc, j])
        return float(np.corrcoef(e[:-1], e[1:])[0, 1])

    assert lag1(runs[0]) > 0.9 and abs(lag1(runs[2])) < 0.2
    assert np.array_equal(runs[2].imu.t_s, runs[0].imu.t_s) and np.array_equal(
        runs[2].imu.ax_mps2, runs[0].imu.ax_mps2
    )  # the other sensors' streams are unchanged
