"""Scenario validation: valid files load; each kind of broken file gives one precise message."""

from __future__ import annotations

import pytest

from forktrack.cli import main
from forktrack.errors import ForktrackError, ScenarioError
from forktrack.scenario import builtin_scenario_names, load_scenario


def _error(write_scenario, data) -> str:
    path = write_scenario(data)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, check_route=False)
    msg = str(info.value)
    assert msg.startswith(str(path) + ": "), msg
    assert "\n" not in msg
    return msg


def test_valid_scenario_loads_with_defaults(write_scenario, scenario_dict):
    loaded = load_scenario(write_scenario(scenario_dict), check_route=False)
    scn = loaded.scenario
    assert scn.building.bounds == (0, 0, 10, 8)
    assert scn.building.walls[0].thickness_m == 0.2
    assert scn.sensors.uwb.profile == "gtec-2020"
    assert scn.sensors.imu.accel_bias_mean_mps2 == 0.1  # paper §6.2.2
    assert scn.sensors.imu.gyro_noise_sigma_radps == 2e-4
    assert scn.vehicle.tag_height_m == 1.5
    assert scn.vehicle.flow_lever_arm_m == (0.0, 1.0)
    assert scn.anchor_ids() == ["1", "2", "3", "4"]


def test_unknown_key(write_scenario, scenario_dict):
    scenario_dict["building"]["walls"][1]["colour"] = "red"
    assert _error(write_scenario, scenario_dict).endswith("building.walls[1].colour: unknown key")


def test_wrong_type(write_scenario, scenario_dict):
    scenario_dict["anchors"][2]["z"] = "high"
    msg = _error(write_scenario, scenario_dict)
    assert "anchors[2].z: " in msg and "'high'" in msg


def test_negative_thickness(write_scenario, scenario_dict):
    scenario_dict["building"]["walls"][4]["thickness_m"] = -0.1
    msg = _error(write_scenario, scenario_dict)
    assert "building.walls[4].thickness_m: " in msg and "greater than 0" in msg


def test_duplicate_anchor_id(write_scenario, scenario_dict):
    scenario_dict["anchors"][3]["id"] = 2
    assert _error(write_scenario, scenario_dict).endswith("anchors: duplicate anchor id 2")


def test_anchor_outside_building(write_scenario, scenario_dict):
    scenario_dict["anchors"][1]["x"] = 12.0
    msg = _error(write_scenario, scenario_dict)
    assert ": anchors[1]: anchor 2 at (12.0, 0.5) is outside the building" in msg


def test_missing_required_key(write_scenario, scenario_dict):
    del scenario_dict["vehicle"]
    assert _error(write_scenario, scenario_dict).endswith("vehicle: required key is missing")


def test_nan_rejected(write_scenario, scenario_dict):
    scenario_dict["anchors"][0]["x"] = float("nan")
    assert "anchors[0].x: " in _error(write_scenario, scenario_dict)


def test_route_needs_exactly_one_source(write_scenario, scenario_dict):
    scenario_dict["route"]["log"] = "cmd.csv"
    assert "give exactly one of 'commands' or 'log'" in _error(write_scenario, scenario_dict)


def test_rate_must_divide_step(write_scenario, scenario_dict):
    scenario_dict["sensors"] = {"imu": {"rate_hz": 90}}
    assert "sensors.imu.rate_hz: 90.0 Hz must divide the simulation step rate 200.0 Hz" in _error(
        write_scenario, scenario_dict
    )


def test_zero_length_wall(write_scenario, scenario_dict):
    scenario_dict["building"]["walls"][0]["end"] = [0, 0]
    assert "building.walls[0]: wall start and end coincide" in _error(write_scenario, scenario_dict)


def test_invalid_yaml_names_line(write_scenario):
    msg = _error(write_scenario, "name: x\nbuilding: [unclosed\nanchors: 1\n")
    assert ": line " in msg and "invalid YAML" in msg


def test_duplicate_yaml_key(write_scenario, scenario_dict):
    import yaml

    text = yaml.safe_dump(scenario_dict, sort_keys=False) + "name: again\n"
    assert "duplicate key 'name'" in _error(write_scenario, text)


def test_not_a_mapping(write_scenario):
    assert _error(write_scenario, "- just\n- a list\n").endswith(
        "the file must hold a mapping of scenario keys"
    )


def test_unreadable_file(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(missing)
    with pytest.raises(ScenarioError, match="unknown scenario 'scenario-z'"):
        load_scenario("scenario-z")
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(tmp_path / "dir.yaml")


def test_cli_reports_one_line_and_exit_2(write_scenario, scenario_dict, capsys):
    scenario_dict["building"]["walls"][0]["thickness_m"] = -1
    path = write_scenario(scenario_dict)
    code = main(["links", str(path), "--at", "2,2"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"forktrack: error: {path}: building.walls[0].thickness_m: ")


def test_builtins_are_listed():
    names = builtin_scenario_names()
    assert {"scenario-a", "scenario-b", "corridor"} <= set(names)


def test_route_leaving_the_building(write_scenario, scenario_dict):
    """Start (2, 2) facing +x, 1 m/s for 12 s: the centre passes x = 10 − 0.5 (footprint) at
    t ≈ 1 s (ramp) + 7 s; the loader names the route, the time and the position."""
    scenario_dict["route"]["commands"] = ["move 1.0 0 12"]
    path = write_scenario(scenario_dict)
    with pytest.raises(ForktrackError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: route: leaves the building at t=")
    t = float(msg.split("t=")[1].split(" s")[0])
    assert 8.0 <= t <= 8.1  # 0.5 m during the 1 s ramp, then 7 m at 1 m/s to reach x = 9.5


def test_route_through_a_wall(write_scenario, scenario_dict):
    """The partition x = 5 (y 5..8) blocks a drive north along x = 5."""
    scenario_dict["vehicle"]["start"] = {"x": 5.0, "y": 2.0, "yaw_deg": 90.0}
    scenario_dict["route"]["commands"] = ["move 1.0 0 4.5"]
    path = write_scenario(scenario_dict)
    with pytest.raises(ForktrackError, match=r"route: drives through walls\[4\] at t="):
        load_scenario(path)
    assert main(["simulate", str(path), "--out", str(path.parent / "o")]) == 2


def test_route_log_relative_to_scenario(write_scenario, scenario_dict, tmp_path):
    (tmp_path / "teleop.csv").write_text("t_s,v_mps,omega_radps\n0,0.5,0\n2,0,0.5\n4,0,0\n")
    scenario_dict["route"] = {"log": "teleop.csv"}
    loaded = load_scenario(write_scenario(scenario_dict))
    from forktrack.simulation import nominal_truth

    truth = nominal_truth(loaded)
    assert truth.x_m.max() > 2.5 and truth.yaw_rad.max() > 0.5
