"""`forktrack locate --locator-config` with ``estimate_anchor_offsets: true``: the last offset of
every anchor lands in locate.json under the anchor's id; ``--smooth`` is refused with the key
named, exit 2 and no output directory; the robust default ``+nlos`` runs."""

from __future__ import annotations

import json

from forktrack.cli import main


def test_locate_reports_each_anchors_offset_and_refuses_what_it_cannot_do(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["simulate", "scenario-b", "--seed", "2", "--out", str(run)]) == 0
    cfg = tmp_path / "loc.yaml"
    cfg.write_text("locator:\n  estimate_anchor_offsets: true\n")
    out = tmp_path / "o"
    args = ["locate", str(run), "--config", "uwb", "--locator-config", str(cfg)]
    assert main([*args, "--out", str(out)]) == 0
    info = json.loads((out / "locate.json").read_text())
    assert info["locator"]["estimate_anchor_offsets"] is True
    offsets = info["anchor_offsets_m"]
    assert set(offsets) == {"1", "2", "3", "4"}  # scenario-b's anchor ids
    # the field's σ is 0.056 m: a posterior offset of a few of those is the field, more is a bug
    assert all(abs(v) < 0.2 for v in offsets.values()) and any(v != 0 for v in offsets.values())
    capsys.readouterr()
    bad = tmp_path / "smooth"
    assert main([*args, "--smooth", "--out", str(bad)]) == 2
    assert "estimate_anchor_offsets: the RTS smoother" in capsys.readouterr().err
    assert not bad.exists()
    assert main([*args, "--config", "uwb+nlos", "--out", str(tmp_path / "nlos")]) == 0  # gate + Huber
