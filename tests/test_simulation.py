"""The simulation pipeline: seed reproducibility, the seed tree, stream contents, run directories."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack.cli import main
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run
from forktrack.streams import LinkClass


@pytest.fixture(scope="module")
def scenario_a():
    return load_scenario("scenario-a")


def test_same_seed_same_streams(scenario_a):
    r1 = simulate_run(scenario_a, 7)
    r2 = simulate_run(scenario_a, 7)
    for s1, s2 in ((r1.truth, r2.truth), (r1.ranges, r2.ranges), (r1.imu, r2.imu), (r1.flow, r2.flow)):
        for name in s1.column_names():
            np.testing.assert_array_equal(getattr(s1, name), getattr(s2, name))


def test_different_seeds_differ(scenario_a):
    r1 = simulate_run(scenario_a, 1)
    r2 = simulate_run(scenario_a, 2)
    assert not np.array_equal(r1.truth.x_m, r2.truth.x_m)
    assert not np.array_equal(r1.imu.ax_mps2, r2.imu.ax_mps2)


def test_streams_are_consistent_with_truth(scenario_a):
    run = simulate_run(scenario_a, 3)
    truth, ranges = run.truth, run.ranges
    assert np.all(np.diff(ranges.t_s) >= 0)
    # every cycle's ranges share one seq and one stamp; seq = cycle index at 10 Hz
    np.testing.assert_allclose(ranges.t_s, ranges.seq / 10.0, atol=1e-12)
    # LOS ranges are within a few σ (plus the profile's offset, |offset| < 0.35 m) of the true distance
    los = ranges.link_class == LinkClass.LOS
    k = np.searchsorted(truth.t_s, ranges.t_s[los])
    anchors = {int(a): p for a, p in zip(run.anchors.anchor_id, run.anchors.positions(), strict=True)}
    apos = np.array([anchors[int(a)] for a in ranges.anchor_id[los]])
    d = np.sqrt((truth.x_m[k] - apos[:, 0]) ** 2 + (truth.y_m[k] - apos[:, 1]) ** 2 + (1.5 - apos[:, 2]) ** 2)
    assert np.max(np.abs(ranges.range_m[los] - d)) < 0.5
    # NLOS-hard ranges are longer than the direct distance (the bounce path)
    hard = ranges.link_class == LinkClass.NLOS_HARD
    assert hard.any()
    kh = np.searchsorted(truth.t_s, ranges.t_s[hard])
    ah = np.array([anchors[int(a)] for a in ranges.anchor_id[hard]])
    dh = np.sqrt((truth.x_m[kh] - ah[:, 0]) ** 2 + (truth.y_m[kh] - ah[:, 1]) ** 2 + (1.5 - ah[:, 2]) ** 2)
    assert np.median(ranges.range_m[hard] - dh) > 1.0
    # rates
    assert len(run.imu) == pytest.approx(truth.t_s[-1] * 100, abs=2)
    # flow frames are lost with message_loss_probability p (binomial, 4σ band)
    n_flow, p = truth.t_s[-1] * 20, scenario_a.scenario.sensors.flow.message_loss_probability
    assert abs(len(run.flow) - n_flow * (1 - p)) < 4 * (n_flow * p * (1 - p)) ** 0.5 + 2


def test_simulate_cli_same_seed_same_bytes(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert main(["simulate", "scenario-b", "--seed", "5", "--out", str(a)]) == 0
    assert main(["simulate", "scenario-b", "--seed", "5", "--out", str(b)]) == 0
    assert main(["simulate", "scenario-b", "--seed", "6", "--out", str(c)]) == 0
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(
        [
            "truth.csv",
            "ranges.csv",
            "imu.csv",
            "flow.csv",
            "odom.csv",
            "anchors.csv",
            "meta.json",
            "scene.png",
            "scene.svg",
        ]
    )
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n
    assert (a / "ranges.csv").read_bytes() != (c / "ranges.csv").read_bytes()
    header = (a / "ranges.csv").read_text().splitlines()[0]
    assert header == "t_s,anchor_id,range_m,rss_dbm,seq,link_class"
    meta = json.loads((a / "meta.json").read_text())
    assert meta["scenario"] == "scenario-b" and meta["seed"] == 5 and meta["tag_z_m"] == 1.5
    assert not [p for p in a.iterdir() if p.name.startswith(".")], "no temporary files left behind"


def test_simulate_bad_scenario_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [\n")
    assert main(["simulate", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "invalid YAML" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
