"""Fleets: scenario rules (slots, routes through racks) and the channel applied to real runs."""

import copy

import pytest
import yaml

from forktrack.cli import main
from forktrack.fleet.campaign import run_fleet_campaign
from forktrack.scenario import load_scenario, scenario_path

ROUTE = ["stop 1", "moveto 13 7 1.0", "moveto 13 13 1.0", "stop 1"]


def fleet_scenario_file(tmp_path, n=4, **channel):
    data = yaml.safe_load(scenario_path("scenario-b").read_text())
    data["name"] = "fleet-b"
    data["building"]["obstacles"] = [
        {"name": "rack", "center": [10.0, 17.0], "size": [6.0, 1.0], "height_m": 6.0}
    ]
    trucks = []
    for i in range(n):
        trucks.append({"tag_id": 10 + i, "start": {"x": 7.0, "y": 7.0 + 0.5 * i},
                       "route": {"commands": list(ROUTE)}, "start_offset_s": 0.37 * i})  # fmt: skip
    data["fleet"] = {"trucks": trucks}
    data["channel_access"] = channel
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data))
    return path, data


def _fails(tmp_path, data, capsys) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    rc = main(["fleet", "campaign", str(path), "--out", str(tmp_path / "o"), "--runs", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    return err[0]


def test_more_slots_than_the_superframe_holds(tmp_path, capsys):
    _, data = fleet_scenario_file(tmp_path, tdma={"slots": 30, "slot_ms": 5.0}, mode="tdma")
    assert "channel_access.tdma.slots" in _fails(tmp_path, data, capsys)
    bad = copy.deepcopy(data)
    bad["channel_access"]["tdma"] = {"slot_ms": 0.5}  # 6 frames of 178 us do not fit
    assert "channel_access.tdma.slot_ms" in _fails(tmp_path, bad, capsys)


def test_fleet_route_through_a_rack_names_the_truck(tmp_path, capsys):
    _, data = fleet_scenario_file(tmp_path)
    data["fleet"]["trucks"][2]["route"]["commands"] = ["moveto 10 18 1.0"]
    msg = _fails(tmp_path, data, capsys)
    assert "fleet.trucks[2].route" in msg and "obstacles[0]" in msg


def test_tdma_slows_every_tag_to_its_share_of_slots(tmp_path):
    path, _ = fleet_scenario_file(tmp_path, n=4, mode="tdma", tdma={"slots": 2, "slot_ms": 5.0})
    s = run_fleet_campaign(str(path), runs=1, seed=3, counts=(1, 2, 4))
    by_n = s["schemes"]["tdma"]
    # LOS hall: every cycle hears >= 1 anchor, so the update rate is the slot share exactly
    assert by_n["1"]["fleet"]["update_rate_hz"] == pytest.approx(10.0, rel=0.01)
    assert by_n["2"]["fleet"]["update_rate_hz"] == pytest.approx(10.0, rel=0.01)
    for t in by_n["4"]["per_truck"]:
        assert t["update_rate_hz"] == pytest.approx(2 / (4 * 0.1), rel=0.03)
    assert by_n["4"]["analytic"]["update_rate_hz"] == pytest.approx(5.0)
    assert by_n["4"]["fleet"]["loss_rate"] == pytest.approx(0.5, abs=0.02)
    # truck 0's noise does not depend on the fleet size: alone it has the N=1 errors
    assert by_n["1"]["per_truck"][0]["mae_m"] == by_n["2"]["per_truck"][0]["mae_m"]


def test_aloha_loses_ranges_as_the_load_grows(tmp_path):
    # long frames (110 kbps, 4096 symbols) make collisions frequent among 4 tags
    path, _ = fleet_scenario_file(tmp_path, n=4, mode="aloha",
                              phy={"data_rate_kbps": 110, "prf_mhz": 16, "preamble_symbols": 4096,
                                   "payload_bytes": 100})  # fmt: skip
    loaded = load_scenario(path)
    airtime = loaded.scenario.channel_access.frame_airtime_s()
    s = run_fleet_campaign(str(path), runs=1, seed=3, counts=(1, 4))
    one, four = s["schemes"]["aloha"]["1"], s["schemes"]["aloha"]["4"]
    assert one["fleet"]["loss_rate"] == 0.0
    # all four tags hear every anchor (one hall): per-range success ~ (1 - 2 r T)^3 (uniform phases)
    expect = (1 - 2 * 10.0 * airtime) ** 3
    assert 1 - four["fleet"]["loss_rate"] == pytest.approx(expect, abs=0.05)
    assert four["analytic"]["success"] == pytest.approx(pytest.approx(2.718281828 ** (-2 * 4 * 10 * airtime)))


def test_capacity_figure_is_deterministic(tmp_path):
    from forktrack.report.capacity import plot_capacity

    path, _ = fleet_scenario_file(tmp_path, n=2, mode="tdma", tdma={"slots": 1, "slot_ms": 5.0})
    s = run_fleet_campaign(str(path), runs=1, seed=1, counts=(1, 2), modes=("tdma", "aloha"))
    assert s["schemes"]["tdma"]["2"]["analytic"]["update_rate_hz"] == pytest.approx(5.0)
    a = plot_capacity(s, tmp_path / "a" / "cap")
    b = plot_capacity(s, tmp_path / "b" / "cap")
    for x, y in zip(a, b, strict=True):
        assert x.read_bytes() == y.read_bytes()
    assert {p.suffix for p in a} == {".png", ".svg"}
