"""``forktrack plan``: outputs, summary consistency, determinism, bad input, route comparison."""

from __future__ import annotations

import json

import numpy as np

from forktrack.cli import main
from forktrack.commands.plan import plan_to_dir
from forktrack.planning.site import MAP_FIELDS


def test_plan_writes_maps_and_summary(tmp_path, scenario_dict, write_scenario):
    path = write_scenario(scenario_dict)
    doc = plan_to_dir(str(path), tmp_path / "a", cell_m=0.5, route_runs=0)
    s = doc["summary"]
    assert s["anchors_per_1000_m2"] == 1000 * 4 / 80  # 4 anchors in a 10 m x 8 m building
    assert 0 <= s["fraction_los_ge_4"] <= s["fraction_los_ge_3"] <= s["fraction_covered"] <= 1
    npz = np.load(tmp_path / "a" / "maps.npz")
    assert set(MAP_FIELDS) <= set(npz.files)
    los = npz["anchors_los"]
    assert los.shape == (16, 20)
    free = npz["free"]
    assert np.isnan(los[~free]).all() and np.isfinite(los[free]).all()
    assert round(float(np.mean(los[free] >= 4)), 6) == s["fraction_los_ge_4"]
    crlb = npz["crlb"][free]
    assert s["maps"]["crlb"]["covered_max"] == round(float(crlb[np.isfinite(crlb)].max()), 6)
    for name in MAP_FIELDS:
        assert (tmp_path / "a" / "maps" / f"{name}.png").stat().st_size > 1000
        assert (tmp_path / "a" / "maps" / f"{name}.svg").exists()
    on_disk = json.loads((tmp_path / "a" / "plan.json").read_text())
    assert on_disk["summary"] == s
    # same input, same bytes
    plan_to_dir(str(path), tmp_path / "b", cell_m=0.5, route_runs=0)
    for rel in ("maps.npz", "maps/total_error.png", "maps/total_error.svg"):
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()


def test_plan_route_comparison_pairs_filter_errors_with_bounds(tmp_path):
    doc = plan_to_dir("scenario-b", tmp_path, cell_m=1.0, route_runs=2, seed=5)
    r = doc["route"]
    assert r["runs"] == 2 and r["samples"] > 100 and r["seed"] == 5
    assert 0 < r["fraction_covered"] <= 1 and r["mae_m"] > 0
    assert r["covered_mean_total_bound_m"] >= r["covered_mean_crlb_m"] > 0
    assert (tmp_path / "route_bound.png").exists()


def test_plan_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, scenario_dict, write_scenario):
    for args in (["--cell", "0"], ["--cell", "-1"], ["--cell", "nan"], ["--z", "nan"], ["--runs", "-1"]):
        out = tmp_path / "out"
        assert main(["plan", "scenario-a", "--out", str(out), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("forktrack: error:")
        assert not out.exists()
    scenario_dict["anchors"][0]["x"] = 40.0  # outside the 10 m x 8 m building
    bad = write_scenario(scenario_dict, "outside.yaml")
    assert main(["plan", str(bad), "--out", str(tmp_path / "o2")]) == 2
    assert "outside the building" in capsys.readouterr().err
    assert not (tmp_path / "o2").exists()
    scenario_dict["anchors"] = []
    assert main(["plan", str(write_scenario(scenario_dict, "none.yaml")), "--out", str(tmp_path / "o3")]) == 2
    assert not (tmp_path / "o3").exists()
