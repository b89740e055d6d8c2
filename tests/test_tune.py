"""forktrack tune: seeds disjoint from the reporting ones (checked), a seeded TPE search whose
first trial is the defaults, scores that agree with the campaign runner, and the locator YAML."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from forktrack.campaign import run_campaign
from forktrack.cli import main
from forktrack.commands.tune import (
    PAPER_SEED,
    apply_params,
    check_disjoint,
    score,
    search_space,
    tune,
    write_tune_outputs,
)
from forktrack.errors import ForktrackError
from forktrack.estimation import LocatorConfig, RobustConfig


def test_reserved_seeds_are_refused():
    with pytest.raises(ForktrackError, match="reserved"):
        check_disjoint([1, PAPER_SEED], 2, [PAPER_SEED], ["scenario-b"])
    check_disjoint([1, 2], 3, [PAPER_SEED], ["scenario-a", "scenario-b"])  # no clash


def test_scenario_campaign_seed_is_reserved(tmp_path):
    """A scenario whose own campaign seed is 3 cannot be tuned on seed 3."""
    from importlib import resources

    text = (resources.files("forktrack.scenarios") / "scenario-b.yaml").read_text()
    f = tmp_path / "b3.yaml"
    f.write_text(text + "campaign:\n  seed: 3\n")
    with pytest.raises(ForktrackError, match=r"\[3\] are reserved"):
        tune([str(f)], configs=["uwb"], trials=1, seeds=[3], holdout_runs=1)


def test_search_space_follows_the_dataclasses():
    names = {p.name for p in search_space(None, robust=True)}
    top = {f.name for f in dataclasses.fields(LocatorConfig)}
    rob = {f.name for f in dataclasses.fields(RobustConfig)}
    assert all((n[7:] in rob) if n.startswith("robust.") else (n in top) for n in names)
    assert not any(p.robust_only for p in search_space(None, robust=False))
    uwb_only = {p.name for p in search_space(None, robust=False, sensors=frozenset({"uwb"}))}
    assert uwb_only == {"range_sigma_m", "jerk_sigma"}
    with pytest.raises(ForktrackError, match="unknown parameter"):
        search_space(["no_such_sigma"], robust=False)


def test_score_matches_the_campaign_runner():
    """The tuning score of the defaults on seed 1, one replay, is the campaign's pooled MAE."""
    value, table = score(["scenario-b"], ["uwb+imu"], [1], 1, LocatorConfig())
    camp = run_campaign(["scenario-b"], runs=1, configs=["uwb+imu"], seed=1)
    mae = camp.scenarios["scenario-b"].config_summary("uwb+imu")["mae_m"]
    assert value == pytest.approx(mae, rel=1e-12)
    assert table == {"scenario-b": {"uwb+imu": pytest.approx(mae, rel=1e-12)}}


def test_tune_small_study_is_seeded_and_writes_a_locator_yaml(tmp_path):
    """3 trials on scenario-b (seed 1, one replay), tuning flow_min_quality and robust.huber_k of
    uwb+imu+flow+nlos: trial 0 is the defaults, the best is no worse than them, the result is the
    same on a second call, and the YAML's fields rebuild the tuned LocatorConfig."""
    kw = dict(configs=["uwb+imu+flow+nlos"], trials=3, seeds=[1], holdout_runs=1,
              params=["flow_min_quality", "robust.huber_k"])  # fmt: skip
    res = tune(["scenario-b"], **kw)
    default, _ = score(["scenario-b"], kw["configs"], [1], 1, LocatorConfig())
    assert res.default_tuning_score_m == pytest.approx(default, rel=1e-12)
    assert res.trials[0]["flow_min_quality"] == LocatorConfig().flow_min_quality
    assert res.tuning_score_m <= default
    assert res.tuning_score_m == min(t["score_m"] for t in res.trials)
    again = tune(["scenario-b"], **kw, workers=2)  # a process pool: same trials, same result
    assert again.params == res.params and again.tuning_score_m == res.tuning_score_m
    out = tmp_path / "locator.yaml"
    report = write_tune_outputs(res, out)
    data = yaml.safe_load(out.read_text())
    assert set(data) == {"locator"}
    body = data["locator"]
    robust = dataclasses.replace(LocatorConfig().robust, **body["robust"])
    top = {k: v for k, v in body.items() if k != "robust"}
    rebuilt = dataclasses.replace(LocatorConfig(), **top, robust=robust)
    assert rebuilt == apply_params(LocatorConfig(), res.params) == res.config
    rep = json.loads(report.read_text())
    assert rep["provenance"]["reserved_seeds"] == [PAPER_SEED]
    assert rep["holdout_score_m"] == pytest.approx(res.holdout_score_m)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seeds", "x"], "--seeds"),
        (["--seeds", "2019"], "reserved"),
        (["--params", "nope"], "unknown parameter"),
    ],
)
def test_cli_bad_options_exit_2(tmp_path, capsys, args, message):
    out = tmp_path / "l.yaml"
    assert main(["tune", "scenario-b", "--out", str(out), "--trials", "1", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not out.exists()


def test_relative_objective_weighs_cells_alike():
    """objective="relative": trial 0 (the defaults) scores exactly 1 (each cell divided by itself),
    every trial's objective is the mean of its cells' MAE ratios to the defaults, recomputed here
    from score() by hand, and the reported tuning MAE stays in metres."""
    kw = dict(configs=["uwb", "uwb+imu"], trials=2, seeds=[1], holdout_runs=1, params=["range_sigma_m"])
    res = tune(["scenario-b"], objective="relative", **kw)
    assert res.trials[0]["objective"] == 1.0
    _, base = score(["scenario-b"], kw["configs"], [1], 1, LocatorConfig())
    t1 = res.trials[1]
    _, table = score(
        ["scenario-b"],
        kw["configs"],
        [1],
        1,
        apply_params(LocatorConfig(), {"range_sigma_m": t1["range_sigma_m"]}),
    )
    ratios = [table["scenario-b"][c] / base["scenario-b"][c] for c in kw["configs"]]
    assert t1["objective"] == pytest.approx(np.mean(ratios), rel=1e-12)
    assert t1["score_m"] == pytest.approx(np.mean(list(table["scenario-b"].values())), rel=1e-12)
    assert res.provenance["objective"] == "relative"
    with pytest.raises(ForktrackError, match="objective"):
        tune(["scenario-b"], objective="median", **kw)


def test_shipped_defaults_are_the_tuned_file():
    """The LocatorConfig defaults are docs/locator-tuned.yaml (`forktrack tune`'s output, rounded to
    3 significant digits), and that file was tuned on seeds disjoint from the reserved ones (its
    provenance header, as tune writes it): re-tuning means updating both in one commit."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "locator-tuned.yaml").read_text()
    tuned = yaml.safe_load(text)["locator"]
    cfg = LocatorConfig()
    pairs = [(k, v, getattr(cfg, k)) for k, v in tuned.items() if k != "robust"]
    pairs += [(f"robust.{k}", v, getattr(cfg.robust, k)) for k, v in tuned.get("robust", {}).items()]
    assert len(pairs) >= 10
    for name, want, got in pairs:
        if isinstance(want, int):
            assert got == want, name
        else:
            assert got == pytest.approx(want, rel=5e-3), name
    seeds = re.search(r"tuning seeds \[([\d, ]+)\]", text).group(1)
    reserved = re.search(r"reserved \(never tuned on\): \[([\d, ]+)\]", text).group(1)
    tuning = {int(s) for s in seeds.split(",")}
    assert PAPER_SEED in {int(s) for s in reserved.split(",")} and not tuning & {
        int(s) for s in reserved.split(",")
    }
