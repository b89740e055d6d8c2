"""Link-level NLOS classifier (issue 6 part 1): features, grouped CV, determinism, file format,
statistics, simulator first-path power, CLI errors, campaign hookup."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack.channel.datasets import MeasurementTable, write_table
from forktrack.errors import DataError
from forktrack.nlos import (
    NlosModel,
    classification_summary,
    default_fp_curve,
    default_model,
    feature_matrix,
    load_model,
    save_model,
    train,
)
from forktrack.nlos.model import fit_candidate, group_folds

SMALL = (("logistic", {"C": 1.0}), ("gbdt", {"n_estimators": 8, "max_depth": 2, "learning_rate": 0.2}))


def synthetic_table(seed: int = 1, groups_per_class: int = 6, rows: int = 40) -> MeasurementTable:
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("true_dist_m", "range_m", "rss_dbm", "fp_dbm", "link_class", "group")}
    gap = {0: -3.0, 1: -7.0, 2: -11.0}
    for c in range(3):
        for g in range(groups_per_class):
            d = rng.uniform(1, 8)
            rss = -78 - 2 * c + rng.normal(0, 1.5, rows)
            cols["true_dist_m"] += [d] * rows
            cols["range_m"] += list(d + 0.3 * c + rng.normal(0, 0.1, rows))
            cols["rss_dbm"] += list(rss)
            cols["fp_dbm"] += list(rss + gap[c] + rng.normal(0, 1.5, rows))
            cols["link_class"] += [c] * rows
            cols["group"] += [f"syn:{c}-{g}"] * rows
    n = len(cols["group"])
    return MeasurementTable(**{k: np.asarray(v) for k, v in cols.items()}, source=np.full(n, "syn"))


def test_features_match_hand_computation():
    X = feature_matrix([-80.0, -90.5], [-83.5, -101.0], [2.0, 7.25])
    np.testing.assert_array_equal(X, [[-80.0, -83.5, -3.5, 2.0], [-90.5, -101.0, -10.5, 7.25]])
    X2 = feature_matrix([-80.0], [-83.0], [3.0], ("fp_minus_rss_db", "range_m"))
    np.testing.assert_array_equal(X2, [[-3.0, 3.0]])
    with pytest.raises(DataError):
        feature_matrix([-80.0], [-83.0, 1.0], [3.0])


def test_cv_split_never_leaks_a_placement():
    t = synthetic_table()
    y = t.link_class.astype(int)
    for tr, te in group_folds(y, t.group, 4, seed=3):
        assert not set(t.group[tr]) & set(t.group[te])
        assert len(te) > 0


def test_training_is_deterministic_with_a_seed():
    t = synthetic_table()
    m1, r1 = train(t, seed=5, folds=3, candidates=SMALL)
    m2, r2 = train(t, seed=5, folds=3, candidates=SMALL)
    assert m1.to_dict() == m2.to_dict()
    np.testing.assert_array_equal(r1["oof"], r2["oof"])
    assert m1.info["chosen"]["kind"] in ("logistic", "gbdt")


@pytest.mark.parametrize("kind,hp", SMALL)
def test_save_load_round_trip_and_numpy_predict_matches_sklearn(tmp_path, kind, hp):
    from forktrack.nlos.model import _sk_estimator

    t = synthetic_table()
    X = feature_matrix(t.rss_dbm, t.fp_dbm, t.range_m)
    y = t.link_class.astype(int)
    m = fit_candidate(kind, hp, X, y, ("rss_dbm", "fp_dbm", "fp_minus_rss_db", "range_m"), seed=0)
    save_model(m, tmp_path / "m.json")
    m2 = load_model(tmp_path / "m.json")
    assert m2.to_dict() == json.loads(json.dumps(m.to_dict()))
    np.testing.assert_array_equal(m2.predict_proba(X), m.predict_proba(X))
    sk = _sk_estimator(kind, hp, 0).fit(X, y)
    np.testing.assert_allclose(m.predict_proba(X), sk.predict_proba(X), rtol=1e-9, atol=1e-12)
    # NaN features → unclassified, not an error
    Xn = X[:2].copy()
    Xn[0, 1] = np.nan
    assert np.isnan(m.predict_proba(Xn)[0]).all() and np.isfinite(m.predict_proba(Xn)[1]).all()


def test_evaluate_statistics_match_sklearn():
    from sklearn import metrics

    rng = np.random.default_rng(0)
    y = rng.integers(0, 3, 300)
    p = rng.dirichlet([1, 1, 1], 300)
    p[np.arange(300), y] += 0.5
    p /= p.sum(1, keepdims=True)
    s = classification_summary(y, p)
    pred = p.argmax(1)
    assert s["accuracy"] == pytest.approx(metrics.accuracy_score(y, pred))
    np.testing.assert_array_equal(s["confusion_matrix"], metrics.confusion_matrix(y, pred, labels=[0, 1, 2]))
    prec = metrics.precision_score(y, pred, average=None)
    rec = metrics.recall_score(y, pred, average=None)
    for c, name in enumerate(("los", "nlos_soft", "nlos_hard")):
        assert s["per_class"][name]["precision"] == pytest.approx(prec[c])
        assert s["per_class"][name]["recall"] == pytest.approx(rec[c])
        assert s["roc_auc_ovr"][name] == pytest.approx(metrics.roc_auc_score(y == c, p[:, c]))
    assert s["roc_auc_ovr"]["macro"] == pytest.approx(metrics.roc_auc_score(y, p, multi_class="ovr"))
    assert s["balanced_accuracy"] == pytest.approx(metrics.balanced_accuracy_score(y, pred))


def test_bad_model_and_data_give_one_line_data_errors(tmp_path, capsys):
    from forktrack.cli import main

    bad = tmp_path / "m.json"
    bad.write_text('{"format": "forktrack-nlos-model", "version": 9}')
    with pytest.raises(DataError):
        load_model(bad)
    with pytest.raises(DataError):
        NlosModel(
            "logistic", ("rss_dbm",), {"coef": [[1.0]], "intercept": [0, 0, 0], "mean": [0], "scale": [1]}
        )
    t = synthetic_table()
    one = t.select(t.link_class != 2)
    with pytest.raises(DataError, match="nlos_hard"):
        train(one, folds=3, candidates=SMALL)
    write_table(one, tmp_path / "two.csv")
    rc = main(["nlos", "train", str(tmp_path / "two.csv"), "--out", str(tmp_path / "o.json")])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and err.startswith("forktrack: error:") and "\n" not in err
    rc = main(["nlos", "evaluate", str(bad), str(tmp_path / "two.csv"), "--out", str(tmp_path / "ev")])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and err.startswith("forktrack: error:") and "\n" not in err


def test_cli_train_and_evaluate(tmp_path):
    from forktrack.cli import main
    from forktrack.commands.nlos import evaluate_to_dir

    t = synthetic_table()
    write_table(t, tmp_path / "t.csv")
    assert main(["nlos", "train", str(tmp_path / "t.csv"), "--out", str(tmp_path / "m.json"), "--folds", "3",
                 "--features", "fp_gap"]) == 0  # fmt: skip
    s = evaluate_to_dir(tmp_path / "m.json", [tmp_path / "t.csv"], tmp_path / "ev", folds=3)
    assert (tmp_path / "ev" / "roc.png").exists() and (tmp_path / "ev" / "roc.svg").exists()
    doc = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert doc["cross_validated"]["accuracy"] == s["cross_validated"]["accuracy"] > 0.5
    assert set(doc["cross_validated"]["roc_auc_ovr"]) == {"los", "nlos_soft", "nlos_hard", "macro"}


def test_shipped_model_and_fp_curve_load():
    m = default_model()
    assert m.kind in ("logistic", "gbdt") and m.info["groups"] == 36
    c = default_fp_curve()
    mu, sd = c.sample(np.array([0, 1, 2]), np.array([2.0, 2.0, 2.0]))
    assert mu[0] > mu[2] and np.all(sd >= 0)


def test_simulated_first_path_power_is_reproducible_and_below_rss():
    from forktrack.campaign import run_seed_sequence
    from forktrack.scenario import load_scenario
    from forktrack.simulation import simulate_run

    loaded = load_scenario("scenario-a")
    a = simulate_run(loaded, run_seed_sequence(1, loaded.name, 0))
    b = simulate_run(loaded, run_seed_sequence(1, loaded.name, 0))
    assert a.fp_dbm is not None and a.fp_dbm.shape == (len(a.ranges),)
    np.testing.assert_array_equal(a.fp_dbm, b.fp_dbm)
    assert np.all(a.fp_dbm <= a.ranges.rss_dbm)
    gap = a.fp_dbm - a.ranges.rss_dbm
    lc = a.ranges.link_class
    assert gap[lc == 0].mean() > gap[lc == 2].mean()


def test_small_campaign_with_classifier_runs():
    from forktrack.campaign import run_campaign

    res = run_campaign(["scenario-a"], runs=1, configs=["uwb", "uwb+cls", "uwb+nlos+cls"], seed=7)
    sr = res.scenarios["scenario-a"]
    for c in ("uwb+cls", "uwb+nlos+cls"):
        assert np.isfinite(sr.config_summary(c)["mae_m"])
        scr = sr.screening_summary(c)
        assert 0 <= scr["classifier_accuracy"] <= 1
        assert sum(map(sum, scr["classifier_confusion"])) > 0
