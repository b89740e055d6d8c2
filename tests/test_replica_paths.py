"""NLOS-hard through the Kolakowski replica: traced paths of the no-direct-path placements, the
per-path-kind summary, the path-residual fit and the side-by-side replica (real data)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from forktrack.channel import get_profile
from forktrack.cli import main

_ROOT = Path(__file__).resolve().parents[1]
_CANDIDATES = [_ROOT / ".." / "shared" / "data", _ROOT / ".." / ".." / "shared" / "data"]
KOLA = next((p / "kolakowski-2018-apartment" for p in _CANDIDATES
             if (p / "kolakowski-2018-apartment" / "ranging_records.csv").is_file()), None)  # fmt: skip
need_kola = pytest.mark.skipif(KOLA is None, reason="shared data not present")


@need_kola
def test_extended_tracer_finds_the_no_direct_path_placements():
    from forktrack.channel.replica import class_confusion

    o1 = np.array(class_confusion(KOLA)["matrix"])
    o2 = class_confusion(KOLA, max_bounces=2, diffraction=True)
    m = np.array(o2["matrix"])
    assert o1[2, 2] == 2 and o1[2, 3] == 19  # the paper's single bounce: NDP mostly out of range
    assert m[2, 2] >= 18  # issue target: ≥ 18 of the 23 NDP placements NLOS-hard
    assert m[0, 0] == o1[0, 0] == 12 and m[1, 1] == o1[1, 1] == 15  # LOS / NLOS-soft unchanged
    assert m[:, 3].sum() == 0  # nothing out of range in a 9 m apartment
    hard = [k for k in o2["links"] if k["tracer"] == "nlos_hard"]
    assert all(k["path_m"] >= k["distance_m"] - 1e-9 and k["loss_db"] > 0 for k in hard)
    assert {k["path_kind"] for k in hard} <= {"reflection", "double_reflection", "diffraction"}


@need_kola
def test_traced_paths_replace_only_the_nlos_hard_distances():
    from forktrack.channel.datasets import read_kolakowski
    from forktrack.channel.replica_paths import path_kind_summary, with_traced_paths

    table = read_kolakowski(KOLA)
    traced, links = with_traced_paths(table, KOLA)
    hard = table.link_class == 2
    assert np.array_equal(traced.true_dist_m[~hard], table.true_dist_m[~hard])
    assert np.array_equal(traced.range_m, table.range_m)
    for g in np.unique(table.group[hard]):
        rows = table.group == g
        link = links[str(g)]
        expected = link["path_m"] if link["tracer"] == "nlos_hard" else table.true_dist_m[rows][0]
        assert np.allclose(traced.true_dist_m[rows], expected)
    s = path_kind_summary(traced, links)
    n_traced_hard = sum(1 for g in np.unique(table.group[hard]) if links[str(g)]["tracer"] == "nlos_hard")
    assert sum(k["placements"] for k in s["kinds"].values()) == n_traced_hard
    rows_hard = sum(k["rows"] for k in s["kinds"].values())
    assert rows_hard == sum(int((table.group == g).sum()) for g in np.unique(table.group[hard])
                            if links[str(g)]["tracer"] == "nlos_hard")  # fmt: skip
    assert s["rss_model"]["placements"] == n_traced_hard


@need_kola
def test_cli_replica_side_by_side(tmp_path, capsys):
    args = ["channel", "replica", str(KOLA), "--out", str(tmp_path), "--split", "all", "--realisations", "2"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "order 1 (paper)" in out and "order 2 + diffraction" in out and "over 2 seeds (0..1)" in out
    doc = json.loads((tmp_path / "replica.json").read_text())
    assert doc["matrix"] == doc["orders"]["order1"]["matrix"]  # order 1 stays at the top level
    assert doc["orders"]["order2_diffraction"]["matrix"][2][2] >= 18
    assert doc["orders"]["order2_diffraction"]["realisations"]["count"] == 2
    hard = doc["orders"]["order2_diffraction"]["range_error_m"]["nlos_hard"]
    assert hard["n_simulated"] > doc["orders"]["order1"]["range_error_m"]["nlos_hard"]["n_simulated"]
    assert main(["channel", "replica", str(KOLA), "--out", str(tmp_path), "--split", "holdout"]) == 2


@need_kola
def test_two_level_replica_keeps_each_placement_at_its_own_offset():
    """A two-level NLOS-hard model in the replica: the simulated rangings of one placement scatter
    by σ_w about a persistent offset; the spread over realisations is reported, and two
    independent simulations of the model are compared with each other (the reference)."""
    from forktrack.channel.link_offsets import ClassLinkOffsets, LinkOffsetModel
    from forktrack.channel.replica import class_confusion, replica_comparison
    from forktrack.channel.replica_paths import EXTENDED, over_realisations

    base = get_profile("gtec-2020")
    zeta = (-1.3, -0.4, 0.4, 1.3)
    m = ClassLinkOffsets(zeta, 0.03, zeta, 0.3)
    prof = dataclasses.replace(base, link_offsets=LinkOffsetModel(1.0, (("nlos_hard", m),)))
    trace = dict(EXTENDED)
    conf = class_confusion(KOLA, **trace)
    r = replica_comparison(KOLA, prof, seed=0, conf=conf, **trace)
    sims = [k for k in r["links"] if k["tracer"] == "nlos_hard" and k.get("simulated_error_std_m")]
    assert len(sims) >= 10 and all(abs(k["simulated_error_std_m"] - 0.03) < 0.01 for k in sims)
    means = np.array([k["simulated_error_mean_m"] - (k["path_m"] - k["distance_m"]) for k in sims])
    assert np.std(means) > 0.1  # offsets differ from placement to placement
    again = replica_comparison(KOLA, prof, seed=0, conf=conf, **trace)
    assert again["range_error_m"] == r["range_error_m"]  # same seed, same offsets
    spread = over_realisations(KOLA, prof, conf, None, None, trace, range(4))
    v = spread["labels"]["nlos_hard"]
    assert spread["count"] == 4 and v["ks"]["p05"] <= v["ks"]["median"] <= v["ks"]["p95"]
    assert 0.0 < v["ks_model_vs_model"]["median"] < 1.0 and 0.0 <= v["ks_at_most_0_30"] <= 1.0


@need_kola
@pytest.mark.slow
def test_fit_path_offset_learns_the_residual_over_the_traced_path(tmp_path):
    from forktrack.channel import get_profile
    from forktrack.channel.fit import FitConfig
    from forktrack.commands.channel import fit_to_file

    cfg = FitConfig(seed=0, trials=1, folds=2, nlos_hard_offset="path")
    fit_to_file([KOLA], tmp_path / "p.yaml", cfg)
    prof = get_profile(str(tmp_path / "p.yaml"))
    geo = prof.extras["nlos_hard_geometry"]
    # FitConfig's default path rule is recorded with the tracer settings
    assert geo["tracer"] == {"max_bounces": 2, "diffraction": True, "path_rule": "strongest"}
    assert "diffraction" in geo["kinds"]
    assert any("residual r − L" in n for n in prof.notes)
    assert np.any(prof.offset_m[2] != 0.0)  # the residual, not the paper's zero
    # two-level model: every class has ≥ 3 training placements; NLOS-hard RSS slope over the loss
    hard = prof.link_offsets.of_class(2)
    slope = geo["rss_model"]["c_per_db_of_interaction"]
    assert hard.rss_loss_slope == geo["rss_loss_slope_db_per_db"] == slope
    assert len(hard.effects) == prof.extras["classes"]["nlos_hard"]["groups"]
    assert np.isclose(np.sqrt(np.mean(np.square(hard.effects))), 1.0)
    assert all(prof.link_offsets.of_class(c) is not None for c in (0, 1))
    # the power floor is the measured RSS's (the fit sees NLOS-hard RSS net of s·ℓ)
    from forktrack.channel.datasets import read_kolakowski
    from forktrack.channel.fit import holdout_groups

    t = read_kolakowski(KOLA)
    train = ~np.isin(t.group, holdout_groups(t, cfg.holdout, cfg.seed))
    rss = t.rss_dbm[train & np.isfinite(t.rss_dbm)]
    assert prof.min_power_dbm == np.floor(np.quantile(rss, 0.001) * 2) / 2 == -98.5


def test_path_offset_needs_one_kolakowski_folder(tmp_path):
    from forktrack.channel.replica_paths import kolakowski_root
    from forktrack.errors import DataError

    with pytest.raises(DataError, match="exactly one kolakowski"):
        kolakowski_root([tmp_path])
    (tmp_path / "original").mkdir()
    (tmp_path / "original" / "dataset_description.pdf").write_bytes(b"%PDF")
    assert kolakowski_root([tmp_path, tmp_path / "nope"]) == tmp_path


@need_kola
def test_fit_rejects_an_unknown_path_rule(tmp_path, capsys):
    args = ["channel", "fit", str(KOLA), "--out", str(tmp_path / "p.yaml"), "--nlos-hard-offset", "path",
            "--path-rule", "loudest", "--trials", "1"]  # fmt: skip
    assert main(args) == 2
    assert "--path-rule" in capsys.readouterr().err
    assert not (tmp_path / "p.yaml").exists()
