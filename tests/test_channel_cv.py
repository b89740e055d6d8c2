"""K-fold cross-validation over placements (`channel cv`): fold assignment, the pooled out-of-fold
statistics against the model's own noise floor (synthetic two-level data with a known model), and
the CLI's bad input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from forktrack.channel.crossval import placement_folds, pooled_statistics, run_folds
from forktrack.cli import main
from forktrack.errors import DataError

_ROOT = Path(__file__).resolve().parents[1]
_CANDIDATES = [_ROOT / ".." / "shared" / "data", _ROOT / ".." / ".." / "shared" / "data"]
KOLA = next((p / "kolakowski-2018-apartment" for p in _CANDIDATES
             if (p / "kolakowski-2018-apartment" / "ranging_records.csv").is_file()), None)  # fmt: skip
need_kola = pytest.mark.skipif(KOLA is None, reason="shared data not present")


def test_folds_hold_every_placement_out_exactly_once():
    # 3 placements of stratum "a", 2 of "b", K = 2: the deal a, a, a, b, b goes to folds 0 1 0 1 0
    strata = {1: "a", 2: "a", 3: "a", 4: "b", 5: "b"}
    folds = placement_folds(strata, 2, seed=0)
    assert sorted(len(f) for f in folds) == [2, 3]
    assert sorted(p for f in folds for p in f) == [1, 2, 3, 4, 5]  # each exactly once
    assert [sum(strata[p] == "a" for p in f) for f in folds] == [2, 1]
    assert [sum(strata[p] == "b" for p in f) for f in folds] == [1, 1]
    assert placement_folds(strata, 2, seed=0) == folds  # deterministic
    # 20 placements in 4 strata, K = 5: sizes 4 each, every stratum spread evenly over the folds
    big = {i: i % 4 for i in range(20)}
    many = [placement_folds(big, 5, seed=s) for s in range(6)]
    for f in many:
        assert [len(x) for x in f] == [4] * 5 and sorted(p for x in f for p in x) == list(range(20))
        for c in range(4):
            assert max(sum(big[p] == c for p in x) for x in f) == 1
    assert len({tuple(map(tuple, f)) for f in many}) > 1  # the seed moves placements between folds


def test_each_fold_is_fitted_without_its_own_placements():
    strata = {p: p % 3 for p in range(9)}
    folds = placement_folds(strata, 3, seed=4)
    seen = []

    def fit(train, test):
        assert not set(train) & set(test) and sorted(train + test) == list(range(9))
        seen.append(sorted(test))
        return {p: 10.0 * p for p in train}  # a "model" that only knows its training placements

    def simulate(model, test, s, k):
        assert not set(model) & set(test)
        return {p: np.full(3, float(s)) for p in test}

    models, sims = run_folds(folds, fit, simulate, [7, 8])
    assert sorted(p for t in seen for p in t) == list(range(9)) and len(models) == 3
    assert [sorted(s) for s in sims] == [list(range(9))] * 2 and sims[1][5][0] == 8.0


def _two_level(rng, n_placements, per, tau, sigma_w, shift=0.0):
    """Samples of a two-level model: per placement an offset ~ N(shift, τ²), rangings ± σ_w."""
    return {p: shift + tau * rng.normal() + sigma_w * rng.normal(size=per) for p in range(n_placements)}


def test_a_known_model_scores_inside_its_noise_floor_and_a_wrong_one_outside():
    rng = np.random.default_rng(11)
    keys = list(range(13))
    truth = _two_level(rng, 13, 150, 1.0, 0.05)
    sims = [_two_level(rng, 13, 150, 1.0, 0.05) for _ in range(61)]
    ok = pooled_statistics(truth, sims, keys)
    # 13 clumps: KS of two simulations ≈ the two-sample KS of 13 vs 13 points, whose asymptotic
    # median is 0.8276·√(2/13) = 0.325 (Kolmogorov distribution); far above the 0.06 of 1950 i.i.d.
    assert 0.2 < ok["ks_noise_floor"]["median"] < 0.45
    assert ok["ks"]["median"] <= ok["ks_noise_floor"]["p95"]
    assert ok["ks_predictive"] <= ok["ks_predictive_noise_floor"]["p95"]
    assert ok["ks_predictive_p_value"] > 0.05
    wrong = [_two_level(rng, 13, 150, 1.0, 0.05, shift=1.5) for _ in range(61)]
    bad = pooled_statistics(truth, wrong, keys)
    assert bad["ks"]["median"] > bad["ks_noise_floor"]["p95"]
    assert bad["ks_predictive_p_value"] == pytest.approx(1 / 61)
    assert bad["n_measured"] == 13 * 150 and bad["realisations"] == 60


def test_independent_draws_have_the_iid_two_sample_floor():
    rng = np.random.default_rng(3)
    sims = [{0: rng.normal(size=400)} for _ in range(81)]
    s = pooled_statistics({0: rng.normal(size=400)}, sims, [0])
    expected = 0.8276 * math.sqrt(2 / 400)  # median of √(nm/(n+m))·D → Kolmogorov median 0.8276
    assert s["ks_noise_floor"]["median"] == pytest.approx(expected, rel=0.25)
    same = pooled_statistics({0: np.arange(5.0)}, [{0: np.arange(5.0)}] * 3, [0])
    assert same["ks"]["median"] == 0.0 and same["wasserstein_m"]["median"] == 0.0


def test_bad_fold_counts_are_rejected():
    with pytest.raises(DataError, match="--folds: need at least 2 folds"):
        placement_folds({1: 0, 2: 0}, 1, seed=0)
    with pytest.raises(DataError, match="--folds: 3 folds for 2 placements"):
        placement_folds({1: 0, 2: 0}, 3, seed=0)
    with pytest.raises(DataError, match="--realisations"):
        pooled_statistics({0: np.ones(2)}, [{0: np.ones(2)}] * 2, [0])


@need_kola
@pytest.mark.parametrize("folds", ["1", "37"])
def test_cli_rejects_fold_counts_outside_two_to_the_placements(tmp_path, capsys, folds):
    out = tmp_path / "cv"
    assert main(["channel", "cv", str(KOLA), "--out", str(out), "--folds", folds, "--trials", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--folds" in err[0] and not out.exists()
    if folds == "37":  # 36 of the 57 placements have rangings
        assert "37 folds for 36 placements with rangings" in err[0]


def test_cli_needs_the_apartment(tmp_path, capsys):
    assert main(["channel", "cv", str(tmp_path), "--out", str(tmp_path / "cv")]) == 2
    assert "kolakowski" in capsys.readouterr().err


# --- through-wall timing (the variant the out-of-fold diagnosis led to) ------------------------

# a 0.5 m thick, 4 m long, 3 m high wall along y between tag (−2, 0) and anchor (2, 0)
THICK = [(0.0, -2.0, 0.0, 2.0, 0.5, 3.0)]


def test_through_wall_timing_by_hand():
    from forktrack.scene import PathKind, build_scene, trace_links

    scene = build_scene(THICK)
    kw = {"max_bounces": 2, "diffraction": True, "path_rule": "first", "permittivity": 5.24}
    tag, anchor = np.array([-2.0, 0.0, 1.0]), np.array([[2.0, 0.0, 1.0]])
    geo = trace_links(scene, tag, anchor, **kw)
    assert geo.link_class[0, 0] == 2 and geo.path_kind[0, 0] == PathKind.DIFFRACTION
    # round the wall end: (−2, 0) → (−0.25, 2) → (0.25, 2) → (2, 0)
    assert geo.path_m[0, 0] == pytest.approx(2 * math.hypot(1.75, 2.0) + 0.5, rel=1e-9)
    wall = trace_links(scene, tag, anchor, through_wall_db=0.0, **kw)
    # d + (√ε_r − 1)·w = 4 + (√5.24 − 1)·0.5 = 4.64455
    assert wall.path_m[0, 0] == pytest.approx(4.0 + (math.sqrt(5.24) - 1.0) * 0.5, rel=1e-12)
    assert wall.path_kind[0, 0] == PathKind.THROUGH_WALL and wall.link_class[0, 0] == 2
    assert wall.loss_db[0, 0] == geo.loss_db[0, 0]  # the strength stays
    above = trace_links(scene, tag, anchor, through_wall_db=float(geo.loss_db[0, 0]) + 0.1, **kw)
    assert above.path_m[0, 0] == geo.path_m[0, 0] and above.path_kind[0, 0] == PathKind.DIFFRACTION
    with pytest.raises(ValueError, match="through_wall_db"):
        trace_links(scene, tag, anchor, through_wall_db=-1.0, **kw)


def _table(rows):
    from forktrack.channel.datasets import MeasurementTable

    n = sum(len(r) for _, r in rows)
    return MeasurementTable(
        true_dist_m=np.concatenate([np.full(len(r), d) for (d, r) in rows]),
        range_m=np.concatenate([r for _, r in rows]), rss_dbm=np.full(n, -80.0), fp_dbm=np.full(n, -82.0),
        link_class=np.full(n, 2),
        group=np.concatenate([np.full(len(r), f"g{i}") for i, (_, r) in enumerate(rows)]),
        source=np.full(n, "synthetic"), provenance=(),
    )  # fmt: skip


def test_the_threshold_is_learned_from_the_training_placements():
    from forktrack.channel.replica_paths import choose_through_wall, through_wall

    # 3 weak detours (loss 20 dB) measured 0.5 m beyond their geodesic L = d + 0.3, and 3 strong
    # detours (loss 55 dB, L = d + 2) measured 0.5 m beyond the through-wall path d + 1.289·0.3
    wall = (math.sqrt(5.24) - 1.0) * 0.3
    rows, links = [], {}
    for i in range(6):
        d, strong = 4.0 + 0.1 * i, i >= 3
        path = d + (2.0 if strong else 0.3)
        r = (d + wall if strong else path) + 0.5 + 0.01 * np.arange(5)
        rows.append((d, r))
        links[f"g{i}"] = {"tracer": "nlos_hard", "distance_m": d, "path_m": path, "crossed_m": 0.3,
                          "loss_db": 55.0 if strong else 20.0, "path_kind": "diffraction"}  # fmt: skip
    choice = choose_through_wall(_table(rows), links)
    assert choice["threshold_db"] == pytest.approx(37.5)  # the midpoint between 20 and 55 dB
    assert choice["candidates"][0][0] is None and choice["candidates"][-1][0] == 0.0
    timed = through_wall(list(links.values()), choice["threshold_db"])
    assert [k["path_kind"] for k in timed] == ["diffraction"] * 3 + ["through_wall"] * 3
    assert timed[4]["path_m"] == pytest.approx(4.4 + wall) and timed[4]["detour_m"] == pytest.approx(6.4)
    # when every placement follows its geodesic, the geodesic (no threshold) is kept
    geo_rows = [(d, np.full(5, links[f"g{i}"]["path_m"] + 0.5)) for i, (d, _) in enumerate(rows)]
    assert choose_through_wall(_table(geo_rows), links)["threshold_db"] is None


def test_constant_nlos_hard_curve_is_flat_at_the_mean_excess():
    from forktrack.channel.fit import FitConfig, fit_profile

    rng = np.random.default_rng(5)
    rows = []  # 6 placements, residual 0.1·d + placement offset: a slope an MLP could follow
    for d in (2.0, 3.0, 4.0, 5.0, 6.0, 7.0):
        rows.append((d, d + 0.1 * d + 0.05 * rng.normal() + 0.02 * rng.normal(size=40)))
    table = _table(rows)
    cfg = FitConfig(seed=0, trials=6, folds=3, nlos_hard_offset="fit", nlos_hard_curve="constant",
                    link_offsets=False)  # fmt: skip
    prof = fit_profile(table, cfg, name="flat")
    inside = (prof.grid_m >= 2.5) & (prof.grid_m <= 7.0)
    off = prof.offset_m[2][inside]
    assert np.ptp(off) < 0.05 and np.mean(off) == pytest.approx(np.mean(table.error_m), abs=0.05)
    trials = prof.extras["classes"]["nlos_hard"]["range"]["trials"]
    assert trials["complete"] + trials["pruned"] == 1  # the one constant trial, not 6
    tpe = fit_profile(table, dataclasses.replace(cfg, nlos_hard_curve="mlp"), name="tpe")
    assert np.ptp(tpe.offset_m[2][inside]) > 0.2  # TPE's curve follows the 0.1·d slope
    with pytest.raises(DataError, match="--nlos-hard-curve"):
        fit_profile(table, FitConfig(nlos_hard_curve="wiggly"), name="x")


def test_the_scene_key_reaches_the_tracer_and_is_checked(write_scenario, scenario_dict):
    from forktrack.errors import ScenarioError
    from forktrack.scenario import load_scenario

    default = load_scenario(write_scenario(scenario_dict), check_route=False).scenario.scene
    assert default.through_wall_db is None and "through_wall_db" not in default.trace_kwargs()
    scenario_dict["scene"] = {"max_bounces": 2, "diffraction": True, "through_wall_db": 54.5}
    kw = load_scenario(write_scenario(scenario_dict), check_route=False).scenario.scene.trace_kwargs()
    assert kw["through_wall_db"] == 54.5
    scenario_dict["scene"] = {"through_wall_db": -3.0}
    path = write_scenario(scenario_dict)
    with pytest.raises(ScenarioError, match=r"scene\.through_wall_db"):
        load_scenario(path, check_route=False)


def test_a_profile_times_the_replica_links_with_its_learned_threshold():
    from forktrack.channel import get_profile
    from forktrack.channel.replica_paths import for_profile

    links = [{"file_id": 1, "tracer": "nlos_hard", "distance_m": 3.0, "path_m": 5.0, "crossed_m": 0.2,
              "loss_db": 50.0, "path_kind": "diffraction"},
             {"file_id": 2, "tracer": "nlos_hard", "distance_m": 3.0, "path_m": 3.5, "crossed_m": 0.2,
              "loss_db": 20.0, "path_kind": "diffraction"}]  # fmt: skip
    conf = {"links": links}
    base = get_profile("gtec-2020")
    assert for_profile(conf, base) is conf  # no learned threshold: the links as traced
    geo = {"nlos_hard_geometry": {"through_wall": {"threshold_db": 40.0}}}
    timed = for_profile(conf, dataclasses.replace(base, extras=geo))["links"]
    assert timed[0]["path_m"] == pytest.approx(3.0 + (math.sqrt(5.24) - 1.0) * 0.2)
    assert timed[1] == links[1] and links[0]["path_m"] == 5.0  # the input is not modified
