"""``forktrack place``: candidates, greedy + CMA-ES, written scenario and report, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from forktrack.cli import main
from forktrack.commands.place import place_to_file
from forktrack.commands.place_select import campaign_maes
from forktrack.errors import ForktrackError
from forktrack.planning.candidates import MOUNT_OFFSET_M, candidate_points, read_candidates_csv
from forktrack.planning.objective import E_CAP_M, cell_errors, score
from forktrack.planning.optimize import PlacementProblem, diverse_top, greedy, hausdorff_m
from forktrack.planning.site import site_of
from forktrack.scenario import load_scenario
from forktrack.scene import build_scene


def test_wall_candidates_sit_in_front_of_tall_enough_faces():
    # a 10 m x 8 m room (walls 3 m high) and one 2 m partition: at H = 2.5 m only the outer walls
    walls = [
        (0, 0, 10, 0, 0.2, 3),
        (10, 0, 10, 8, 0.2, 3),
        (10, 8, 0, 8, 0.2, 3),
        (0, 8, 0, 0, 0.2, 3),
        (5, 2, 5, 6, 0.1, 2),
    ]
    scene = build_scene(walls)
    pts = candidate_points("walls", scene, (0, 0, 10, 8), 2.5, 1.0)
    assert np.all(pts[:, 2] == 2.5)
    inner = 0.1 + MOUNT_OFFSET_M  # half thickness + offset
    on_wall = np.isclose(pts[:, 1], inner) | np.isclose(pts[:, 1], 8 - inner)
    on_wall |= np.isclose(pts[:, 0], inner) | np.isclose(pts[:, 0], 10 - inner)
    assert on_wall.all() and pts.shape[0] == 10 + 10 + 8 + 8  # every 1 m of the 4 inner faces
    low = candidate_points("walls", scene, (0, 0, 10, 8), 1.5, 1.0)
    assert np.isclose(low[:, 0], 5 + 0.05 + MOUNT_OFFSET_M).sum() == 4  # partition faces count now


def test_candidate_csv_errors_name_file_and_line(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("x_m,y_m,z_m\n1,1,3\n2,oops,3\n")
    with pytest.raises(ForktrackError, match=r"c.csv: line 3: not a number"):
        read_candidates_csv(p, (0, 0, 10, 8))
    p.write_text("x_m,y_m,z_m\n1,1,3\n40,1,3\n")
    with pytest.raises(ForktrackError, match=r"line 3: candidate \(40, 1\) is outside the building"):
        read_candidates_csv(p, (0, 0, 10, 8))
    p.write_text("x,y\n1,1\n")
    with pytest.raises(ForktrackError, match="header"):
        read_candidates_csv(p, (0, 0, 10, 8))
    p.write_text("x_m,y_m,z_m\n1,1,3\n\n2,2,2.5\n")
    np.testing.assert_array_equal(read_candidates_csv(p, (0, 0, 10, 8)), [[1, 1, 3], [2, 2, 2.5]])


def test_uncovered_cells_are_charged_by_anchors_heard():
    sums = np.zeros((10, 3))
    sums[8] = [0, 2, 6]  # counted links; the third cell has 6 links but a singular J (all zero)
    np.testing.assert_allclose(cell_errors(sums), [E_CAP_M, E_CAP_M * 2 / 3, 0.0])


def test_mean_objective_is_the_mean_of_the_bound_with_bias():
    sums = np.zeros((10, 2))
    # cell 0: J = 100 I (tr J^-1 = 0.02 m^2), H = 2 I, g = (0.2, 0) m -> b = (0.1, 0) m; 3 links
    sums[[0, 2], 0] = 100.0
    sums[[3, 5], 0] = 2.0
    sums[6, 0], sums[8, 0] = 0.2, 3
    sums[8, 1] = 1  # cell 1: one anchor heard -> 2 m * (1 - 1/6)
    expected = (np.sqrt(0.02 + 0.1**2) + E_CAP_M * 5 / 6) / 2
    assert score("mean", sums) == pytest.approx(expected, rel=1e-12)
    with pytest.raises(ValueError, match="unknown objective"):
        score("median", sums)


def test_hausdorff_and_diverse_top_skip_near_duplicate_layouts():
    fine = np.array([[0.0, 0, 3], [0.5, 0, 3], [5, 0, 3], [10, 0, 3]])
    assert hausdorff_m(fine[[0, 2], :2], fine[[1, 2], :2]) == pytest.approx(0.5)
    assert hausdorff_m(fine[[0, 2], :2], fine[[0, 3], :2]) == pytest.approx(5.0)
    prob = PlacementProblem(None, np.zeros((0, 2)), np.zeros((0, 3)), fine, np.arange(4), "mean", 1.0)
    prob.history = {(0, 2): 1.0, (1, 2): 1.1, (0, 3): 1.2, (2, 3): 1.3, (1, 3): 0.9}
    top = diverse_top(prob, 3, 1.0)
    # (1, 3) best; (0, 2) is 5 m from it; (1, 2) is 0.5 m from (0, 2) and (0, 3) 0.5 m from
    # (1, 3): both dropped; (2, 3) is 4.5 m from (1, 3) and 5 m from (0, 2)
    assert [tuple(idx.tolist()) for idx, _ in top] == [(1, 3), (0, 2), (2, 3)]
    assert [v for _, v in top] == [0.9, 1.0, 1.3]
    assert len(diverse_top(prob, 2, 1.0)) == 2 and len(diverse_top(prob, 5, 6.0)) == 1


def test_greedy_finds_the_exhaustive_best_first_anchor(scenario_dict, write_scenario):
    loaded = load_scenario(write_scenario(scenario_dict))
    site = site_of(loaded.scenario)
    fine = candidate_points("walls", site.scene, site.bounds, 2.5, 1.0)
    fixed = np.array([[a.x, a.y, a.z] for a in loaded.scenario.anchors[:3]])
    xy = np.array([[2.0, 2.0], [7.0, 6.0], [3.0, 6.5], [8.5, 4.0]])
    prob = PlacementProblem(site, xy, fixed, fine, np.arange(fine.shape[0]), "mix", 1.0)
    pick = greedy(prob, 1)
    remembered = dict(prob.history)  # greedy's last round: one complete layout per candidate
    scores = [prob.score_of(np.array([i])) for i in range(fine.shape[0])]
    assert scores[int(pick[0])] == pytest.approx(min(scores))
    assert sorted(remembered) == [(i,) for i in range(fine.shape[0])]
    np.testing.assert_allclose([remembered[(i,)] for i in range(fine.shape[0])], scores, rtol=1e-9)


def test_place_add_writes_scenario_report_and_pictures(tmp_path, scenario_dict, write_scenario):
    path = write_scenario(scenario_dict)
    csv = tmp_path / "mounts.csv"
    csv.write_text(
        "x_m,y_m,z_m\n" + "".join(f"{x},{y},2.5\n" for x, y in [(5, 0.3), (9.7, 4), (5, 7.7), (0.3, 4)])
    )
    out = tmp_path / "res" / "placed.yaml"
    rep = place_to_file(
        str(path), out, add=2, mount=str(csv), validate_runs=2, seed=3, select_top=3, select_runs=2
    )
    placed = load_scenario(out)
    ids = [a.id for a in placed.scenario.anchors]
    assert ids == ["1", "2", "3", "4", "5", "6"] and placed.scenario.name == "box-room-placed"
    new = {(a.x, a.y) for a in placed.scenario.anchors[4:]}
    assert new <= {(5, 0.3), (9.7, 4), (5, 7.7), (0.3, 4)}
    assert rep["objective"]["best"] <= rep["objective"]["greedy"]
    # selection: 3 distinct layouts of the 6 pairs, seed = campaign seed + 2, the lowest MAE wins
    sel = rep["selection"]
    assert sel["seed"] == 2021 and sel["runs"] == 2 and len(sel["layouts"]) == 3
    assert sel["layouts"][0]["objective"] == pytest.approx(rep["objective"]["best"])
    chosen = sel["layouts"][sel["chosen_rank"]]
    assert chosen["mae_m"] == min(r["mae_m"] for r in sel["layouts"])
    assert rep["objective"]["proposed"] == pytest.approx(chosen["objective"])
    placed_new = sorted((a.x, a.y, a.z) for a in placed.scenario.anchors[4:])
    assert sorted(map(tuple, chosen["new_anchors"])) == placed_new
    # the selection campaign is a campaign of that layout under the scenario's own name
    data = yaml.safe_load(out.read_text())
    summary, _ = campaign_maes(load_scenario(str(path)), data, 2, 2021)
    assert summary["mae_m"] == pytest.approx(chosen["mae_m"], abs=1e-6)
    assert "Selection by a short campaign" in (tmp_path / "res" / "placed.report.md").read_text()
    v = rep["validation"]
    assert v["runs"] == 2 and v["seed"] == 2020 and v["verdict"] in ("better", "worse", "not distinguishable")
    assert v["mae_ratio"] == pytest.approx(v["proposed"]["mae_m"] / v["original"]["mae_m"], abs=1e-4)
    assert json.loads((tmp_path / "res" / "placed.report.json").read_text())["anchors"][-1]["id"] == "6"
    assert "Validation by the filter" in (tmp_path / "res" / "placed.report.md").read_text()
    assert (tmp_path / "res" / "placed-figures" / "layout.png").exists()
    # same seed, same layout
    rep2 = place_to_file(
        str(path), tmp_path / "b.yaml", add=2, mount=str(csv), validate_runs=0, figures=False
    )
    rep3 = place_to_file(
        str(path), tmp_path / "c.yaml", add=2, mount=str(csv), validate_runs=0, figures=False
    )
    assert rep2["anchors"] == rep3["anchors"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--anchors", "0"], "--anchors: must be an integer >= 1"),
        (["--add", "0"], "--add: must be an integer >= 1"),
        (["--anchors", "2", "--add", "1"], "exactly one of"),
        (["--anchors", "2", "--cell", "0"], "--cell"),
        (["--anchors", "2", "--objective", "best"], "--objective"),
        (["--anchors", "2", "--height", "nan"], "--height"),
        (["--anchors", "2", "--select-top", "0"], "--select-top"),
        (["--anchors", "2", "--select-runs", "-1"], "--select-runs"),
        (["--anchors", "2", "--mount", "roof"], "--mount"),
        (["--anchors", "5", "--mount", "CSV"], "only 4 candidate positions"),
        (["--anchors", "2", "--mount", "BROKEN"], "line 3"),
        (["--anchors", "2", "--mount", "OUTSIDE"], "outside the building"),
    ],
)
def test_place_bad_input_one_line_exit_2_nothing_written(
    tmp_path, capsys, scenario_dict, write_scenario, args, needle
):
    path = write_scenario(scenario_dict)
    files = {
        "CSV": "x_m,y_m,z_m\n5,0.3,2.5\n9.7,4,2.5\n5,7.7,2.5\n0.3,4,2.5\n",
        "BROKEN": "x_m,y_m,z_m\n5,0.3,2.5\n9.7,4\n",
        "OUTSIDE": "x_m,y_m,z_m\n5,0.3,2.5\n15,4,2.5\n",
    }
    for key, text in files.items():
        (tmp_path / f"{key}.csv").write_text(text)
    args = [str(tmp_path / f"{a}.csv") if a in files else a for a in args]
    out = tmp_path / "out" / "placed.yaml"
    assert main(["place", str(path), "--out", str(out), "--validate-runs", "0", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err
    assert not (tmp_path / "out").exists()


def test_ceiling_grid_skips_points_above_obstacles_that_reach_it():
    scene = build_scene(
        [(0, 0, 4, 0, 0.2, 3), (4, 0, 4, 4, 0.2, 3), (4, 4, 0, 4, 0.2, 3), (0, 4, 0, 0, 0.2, 3)],
        [(1.0, 1.0, 1.2, 1.2, 0.0, 3.0), (3.0, 3.0, 1.2, 1.2, 0.0, 2.0)],
    )
    pts = candidate_points("ceiling", scene, (0, 0, 4, 4), 2.5, 1.0)
    xy = {tuple(p) for p in pts[:, :2]}
    assert (0.5, 0.5) not in xy and (1.5, 1.5) not in xy  # the 3 m box reaches the 2.5 m ceiling
    assert (2.5, 2.5) in xy and (3.5, 3.5) in xy  # above the 2 m box: free
    assert len(xy) == 16 - 4 and np.all(pts[:, 2] == 2.5)


def test_pillar_candidates_face_outwards():
    scene = build_scene(
        [(0, 0, 6, 0, 0.2, 4), (6, 0, 6, 6, 0.2, 4), (6, 6, 0, 6, 0.2, 4), (0, 6, 0, 0, 0.2, 4)],
        [(3.0, 3.0, 0.4, 0.4, 0.0, 4.0)],
    )
    pts = candidate_points("pillars", scene, (0, 0, 6, 6), 3.0, 0.5)
    r = np.abs(pts[:, :2] - 3.0).max(axis=1)
    np.testing.assert_allclose(r, 0.2 + MOUNT_OFFSET_M)
    assert pts.shape[0] == 4


def test_plan_cli_prints_summary(tmp_path, capsys, scenario_dict, write_scenario):
    path = write_scenario(scenario_dict)
    assert main(["plan", str(path), "--out", str(tmp_path / "p"), "--cell", "1", "--runs", "0"]) == 0
    out = capsys.readouterr().out
    assert "cells of 1 m" in out and (tmp_path / "p" / "plan.json").exists()


def test_placed_scenario_repoints_a_route_log(tmp_path, scenario_dict, write_scenario):
    from forktrack.simulation import command_log
    from forktrack.vehicle.routes import write_command_log

    src = tmp_path / "site"
    src.mkdir()
    log = command_log(load_scenario(write_scenario(scenario_dict)))
    write_command_log(log, src / "cmd.csv")
    scenario_dict["route"] = {"log": "cmd.csv"}
    path = src / "scn.yaml"
    path.write_text(yaml.safe_dump(scenario_dict, sort_keys=False))
    out = tmp_path / "elsewhere" / "deep" / "p.yaml"
    place_to_file(
        str(path), out, add=1, mount="walls", height_m=2.5, validate_runs=1, select_runs=0, figures=False
    )
    placed = load_scenario(out)  # checks the route, so the log must resolve from the new place
    assert placed.scenario.route.log == "../../site/cmd.csv"
    assert len(placed.scenario.anchors) == 5


def test_selection_takes_the_lowest_finite_mae_and_reorders_alternatives(monkeypatch):
    import dataclasses

    from forktrack.commands import place_select
    from forktrack.planning.placement import Placement

    alts = [
        {"new_xyz": np.array([[float(i), 0.0, 3.0]]), "score": 0.1 * (i + 1), "parts": {"i": i}}
        for i in range(4)
    ]
    pl = Placement(
        fixed_xyz=np.zeros((0, 3)), new_xyz=alts[0]["new_xyz"], candidates=np.zeros((4, 3)), height_m=3.0,
        greedy_score=0.1, score=0.1, best_score=0.1, original_score=0.5, original={}, after={"i": 0},
        evaluations=9, route_xy=np.zeros((1, 2)), alternatives=alts,
    )  # fmt: skip
    maes = {0.0: 0.30, 1.0: float("nan"), 2.0: 0.20, 3.0: 0.25}  # keyed by the new anchor's x
    monkeypatch.setattr(
        place_select, "campaign_maes", lambda loaded, data, runs, seed: ({"mae_m": maes[data["x"]]}, [])
    )
    chosen, sel = place_select.select_layout(None, pl, lambda p: {"x": float(p.new_xyz[0, 0])}, 3, 7)
    assert sel["chosen_rank"] == 2 and [r["mae_m"] for r in sel["layouts"]] == [0.3, None, 0.2, 0.25]
    assert chosen.new_xyz[0, 0] == 2.0 and chosen.score == pytest.approx(0.3) and chosen.after == {"i": 2}
    assert [a["parts"]["i"] for a in chosen.alternatives] == [2, 0, 1, 3]
    assert chosen.best_score == pytest.approx(0.1) and dataclasses.is_dataclass(chosen)
    maes[1.0] = 0.30  # ranks 0 and 1 tie, the others are worse: the better objective (rank 0) wins
    maes[2.0] = maes[3.0] = 0.31
    assert (
        place_select.select_layout(None, pl, lambda p: {"x": float(p.new_xyz[0, 0])}, 3, 7)[1]["chosen_rank"]
        == 0
    )
