"""CLI: `links` output against hand-computed geometry, `scenarios`, usage errors."""

from __future__ import annotations

import json
import math

from forktrack.cli import main


def test_links_json_scenario_b(capsys):
    assert main(["links", "scenario-b", "--at", "10,10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [a["id"] for a in out["anchors"]] == ["1", "2", "3", "4"]  # anchor ids are strings
    d = math.sqrt(6**2 + 6**2 + 1.5**2)  # tag (10, 10, 1.5) to anchors at (4|16, 4|16, 3)
    for a in out["anchors"]:
        assert a["class"] == "los"
        assert a["distance_m"] == round(d, 6) and a["path_m"] == round(d, 6)


def test_links_corridor_hard_and_out(capsys):
    assert main(["links", "corridor", "--at", "9.5,1.2", "--json"]) == 0
    out = {a["id"]: a for a in json.loads(capsys.readouterr().out)["anchors"]}
    assert out["1"]["class"] == "los" and out["1"]["distance_m"] == 8.7
    assert out["3"]["class"] == "nlos_hard" and out["3"]["path_m"] == round(math.hypot(6.5, 4.9), 6)
    assert out["2"]["class"] == "out" and out["2"]["path_m"] is None


def test_links_table_and_z(capsys):
    assert main(["links", "scenario-b", "--at", "4,4", "--z", "3"]) == 0
    out = capsys.readouterr().out
    assert "tag at (4, 4, 3) m" in out
    assert "los" in out and "0.000" in out  # the tag sits on anchor 1


def test_links_bad_point(capsys):
    assert main(["links", "scenario-b", "--at", "10;10"]) == 2
    assert "--at: expected X,Y in metres, got '10;10'" in capsys.readouterr().err
    assert main(["links", "scenario-b", "--at", "30,10"]) == 2
    assert "outside the building" in capsys.readouterr().err


def test_scenarios_lists_builtins(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in ("scenario-a", "scenario-b", "corridor"):
        assert name in out


def test_usage_error_exit_2(capsys):
    assert main(["links", "scenario-b"]) == 2
    assert main(["no-such-command"]) == 2
