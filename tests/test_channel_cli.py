"""`forktrack channel fit / validate` through the CLI entry point."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack.channel import get_profile
from forktrack.channel.datasets import MeasurementTable, write_table
from forktrack.cli import main


def _table_csv(path, seed=0):
    rng = np.random.default_rng(seed)
    d = np.repeat(np.arange(2.0, 10.0), 40)
    n = d.size
    t = MeasurementTable(
        true_dist_m=np.tile(d, 2), range_m=np.tile(d, 2) + 0.1 + 0.05 * rng.standard_normal(2 * n),
        rss_dbm=-80.0 - np.tile(d, 2) + rng.standard_normal(2 * n), fp_dbm=np.full(2 * n, -90.0),
        link_class=np.repeat([0, 1], n), group=np.array([f"g{c}:{x:g}" for c in (0, 1) for x in d]),
        source=np.full(2 * n, "syn"),
    )  # fmt: skip
    write_table(t, path)
    return path


def test_cli_validate_and_errors(tmp_path, capsys):
    data = _table_csv(tmp_path / "m.csv")
    assert main(["channel", "validate", "gtec-2020", str(data), "--out", str(tmp_path / "v")]) == 0
    out = capsys.readouterr().out
    assert "gtec-2020 vs 640 measured rows (all)" in out and "range error KS" in out
    assert json.loads((tmp_path / "v" / "summary.json").read_text())["classes"]["los"]["rows"] == 320
    (tmp_path / "bad.csv").write_text("class,true_dist_m,range_m,rss_dbm\nlos,2.0,x,-80\n")
    assert main(["channel", "validate", "gtec-2020", str(tmp_path / "bad.csv"), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.csv: range_m: row 2: not a number: 'x'" in err
    assert main(["channel", "validate", "nope", str(data), "--out", str(tmp_path / "w")]) == 2
    assert "unknown channel profile 'nope'" in capsys.readouterr().err


def test_cli_fit_writes_a_loadable_profile(tmp_path, capsys):
    pytest.importorskip("sklearn")
    pytest.importorskip("optuna")
    data = _table_csv(tmp_path / "m.csv")
    out = tmp_path / "p.yaml"
    args = ["channel", "fit", str(data), "--out", str(out), "--trials", "2", "--folds", "3", "--workers", "1"]
    assert main([*args, "--seed", "4"]) == 0
    text = capsys.readouterr().out
    assert f"wrote {out}" in text and "nlos_hard no data: curves of gtec-2020" in text
    p = get_profile(str(out))
    assert p.name == "p" and p.extras["fit"]["config"]["seed"] == 4
    assert len(p.extras["fit"]["holdout_groups"]) == 2 * 2  # ⌈25 % of 8 set-ups⌉ per class
    assert main(["channel", "validate", str(out), str(data), "--out", str(tmp_path / "v")]) == 0
    assert "p vs 160 measured rows (holdout)" in capsys.readouterr().out
    # two-level block for the fitted classes (6 training set-ups each), none with --no-link-offsets
    assert {k for k, _ in p.link_offsets.classes} == {"los", "nlos_soft"}
    assert len(p.link_offsets.of_class(0).effects) == 6 and p.link_offsets.correlation_m == 1.0
    assert main([*args, "--seed", "4", "--no-link-offsets", "--out", str(tmp_path / "q.yaml")]) == 0
    q = get_profile(str(tmp_path / "q.yaml"))
    assert q.link_offsets is None and np.array_equal(q.offset_m, p.offset_m)


def test_cli_replica(tmp_path, capsys):
    from pathlib import Path

    kola = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "kolakowski-2018-apartment"
    if not (kola / "original" / "dataset_description.pdf").is_file():
        pytest.skip("shared data not present")
    assert main(["channel", "replica", str(kola), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "over 57 placements (20 walls)" in out and "los                    12" in out
    doc = json.loads((tmp_path / "replica.json").read_text())
    assert doc["matrix"][0] == [12, 1, 0, 0] and (tmp_path / "replica_range_error.png").is_file()
