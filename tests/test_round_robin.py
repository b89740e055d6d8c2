"""Staggered (round-robin) ranging in the simulator: one anchor per slot, each range traced and
stamped at its own instant; validation of the slot; CSV / bag / locate on such runs."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from forktrack.cli import main
from forktrack.errors import ScenarioError
from forktrack.io.run_dir import read_run_dir
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run, tag_positions


def _variant(tmp_path, **uwb) -> str:
    d = yaml.safe_load(load_scenario("scenario-b").path.read_text())
    d.setdefault("sensors", {}).setdefault("uwb", {}).update(uwb)
    p = tmp_path / "b-rr.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return str(p)


@pytest.fixture(scope="module")
def rr(tmp_path_factory):
    path = _variant(tmp_path_factory.mktemp("rr"), schedule="round_robin", slot_s=0.02)
    loaded = load_scenario(path)
    return path, loaded, simulate_run(loaded, 4)


def test_each_range_at_its_own_slot(rr):
    _, loaded, run = rr
    scn = loaded.scenario
    m, slot = len(scn.anchors), 0.02
    r = run.ranges
    assert np.unique(r.seq).size == len(r)  # every range its own measurement
    n, j = np.divmod(r.seq, m)
    np.testing.assert_allclose(r.t_s, run.cycle_t_s[n] + j * slot, atol=1e-9)
    np.testing.assert_array_equal(r.anchor_id, np.array(scn.anchor_ids())[j])
    assert np.all(np.diff(r.t_s) > 0)
    # the link of (n, j) was traced from the tag where it was at its slot, not at the cycle start
    rows = np.searchsorted(run.truth.t_s, r.t_s - 1e-9)
    tag = tag_positions(scn, run.truth, rows)
    p = run.anchors.positions()[j]
    np.testing.assert_allclose(run.links.distance_m[n, j], np.linalg.norm(tag - p, axis=1), atol=1e-9)
    moving = np.abs(run.truth.v_mps[rows]) > 0.3
    at_cycle = np.linalg.norm(run.cycle_tag_xyz[n] - p, axis=1)
    assert np.abs(run.links.distance_m[n, j] - at_cycle)[moving & (j == m - 1)].max() > 0.02  # cm apart


def test_simultaneous_stays_the_default():
    scn = load_scenario("scenario-b").scenario
    assert scn.sensors.uwb.schedule == "simultaneous"
    run = simulate_run(load_scenario("scenario-b"), 4)
    assert np.unique(run.ranges.seq).size < len(run.ranges) / 3  # cycles of four share a stamp


@pytest.mark.parametrize(
    ("uwb", "reason"),
    [
        ({"schedule": "round_robin", "slot_s": 0.0123}, "is not a multiple of the step"),
        ({"schedule": "round_robin", "slot_s": 0.05}, "4 anchors × 0.05 s slots exceed the 0.1 s cycle"),
        ({"schedule": "staggered"}, "schedule"),
    ],
)
def test_bad_slots_are_refused(tmp_path, uwb, reason):
    with pytest.raises(ScenarioError, match=reason):
        load_scenario(_variant(tmp_path, **uwb))


def test_round_robin_run_through_csv_bag_and_locate(rr, tmp_path):
    path, _, run = rr
    out = tmp_path / "run"
    bag = tmp_path / "run.bag"
    assert main(["simulate", path, "--seed", "4", "--out", str(out), "--bag", str(bag)]) == 0
    got = read_run_dir(out)
    np.testing.assert_allclose(got.ranges.t_s, run.ranges.t_s, atol=1e-6)
    np.testing.assert_array_equal(got.ranges.seq, run.ranges.seq)
    from forktrack.io.rosbag_read import read_bag

    np.testing.assert_allclose(read_bag(bag).ranges.t_s, run.ranges.t_s, atol=1e-9)
    assert main(["locate", str(out), "--out", str(tmp_path / "o")]) == 0
    import json

    info = json.loads((tmp_path / "o" / "locate.json").read_text())
    assert info["metrics"]["position"]["mae_m"] < 0.2  # scenario B is LOS everywhere
