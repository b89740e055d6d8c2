"""Parametric warehouse: layout arithmetic, loadable output, one-line errors for bad input."""

import numpy as np
import pytest
import yaml

from forktrack.buildings.warehouse import WarehouseSpec, generate_layout
from forktrack.cli import main
from forktrack.commands.links import link_report
from forktrack.scenario import load_scenario


def test_layout_widths_and_runs_by_hand():
    spec = WarehouseSpec(length_m=60, width_m=30, aisles=3, truck="narrow", bays_per_run=8, dock_depth_m=6)
    lay = generate_layout(spec)
    assert spec.aisle_m == 1.83
    # rows: 1 + 2 + 2 + 1; width 2d + n w + (n - 1)(2d + f) = 2 + 5.49 + 4.4 = 11.89 m, centred
    ys = sorted({(r.cy - r.sy / 2, r.cy + r.sy / 2) for r in lay.racks})
    assert len(ys) == 6
    assert ys[-1][1] - ys[0][0] == pytest.approx(11.89)
    assert (ys[0][0] + ys[-1][1]) / 2 == pytest.approx(15.0)
    assert ys[2][0] - ys[1][1] == pytest.approx(0.2)  # the flue between back-to-back rows
    assert [b - a for a, b in zip(lay.aisle_y, lay.aisle_y[1:], strict=False)] == pytest.approx([4.03, 4.03])
    # runs from x = 0.15 + 6 = 6.15 up to 59.85 - 3 = 56.85: 8 bays of 2.7 m (to 27.75), cross-aisle
    # 1.83 m, 8 bays (29.58 to 51.18), cross-aisle (to 53.01), then 3.84 m left: 1 bay
    assert lay.run_x[0] == pytest.approx((6.15, 6.15 + 21.6))
    assert [round(b - a, 6) for a, b in lay.run_x] == pytest.approx([21.6, 21.6, 2.7])
    assert len(lay.racks) == 6 * (8 + 8 + 1)
    assert lay.face_count == 4 * (4 + len(lay.racks))


def test_granularity_multiplies_boxes():
    base = dict(length_m=60, width_m=30, aisles=3, dock_depth_m=6)
    n_bay = len(generate_layout(WarehouseSpec(**base)).racks)
    n_pal = len(generate_layout(WarehouseSpec(**base, granularity="pallet", pallets_per_bay=3)).racks)
    n_run = len(generate_layout(WarehouseSpec(**base, granularity="run")).racks)
    assert n_pal == 3 * n_bay
    assert n_run == 6 * len(generate_layout(WarehouseSpec(**base)).run_x)


def test_generated_file_loads_and_links_work(tmp_path, capsys):
    out = tmp_path / "w.yaml"
    rc = main(["scenario", "warehouse", "--out", str(out), "--length", "50", "--width", "30",
               "--aisles", "4", "--trucks", "3", "--dock-depth", "8"])  # fmt: skip
    assert rc == 0
    loaded = load_scenario(out)  # the ordinary loader, routes checked against racks
    scn = loaded.scenario
    assert len(scn.fleet.trucks) == 3 and scn.channel_access.mode == "tdma"
    assert all(a.z == 8.0 for a in scn.anchors)
    # one run of 14 bays (8.15 .. 45.95 m): 2 ends x 4 aisles, plus 4 on the dock wall
    assert len(scn.anchors) == 2 * 4 + 4
    assert sum(a.x == pytest.approx(0.45) for a in scn.anchors) == 4
    rack = scn.building.obstacles[0]
    # a tag in the first aisle sees the anchors of its own aisle ends
    lay_y = rack.center[1] + rack.size[1] / 2 + 1.5
    report = link_report(str(out), 20.0, lay_y)
    assert {a["class"] for a in report["anchors"]} >= {"los"}
    data = yaml.safe_load(out.read_text())
    assert data["route"] == data["fleet"]["trucks"][0]["route"]


def test_racks_that_do_not_fit_name_the_option(tmp_path, capsys):
    out = tmp_path / "w.yaml"
    rc = main(["scenario", "warehouse", "--out", str(out), "--width", "30", "--aisles", "8"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--aisles" in err[0] and "need" in err[0]
    assert not out.exists()
    rc = main(["scenario", "warehouse", "--out", str(out), "--bay-width", "9"])
    assert rc == 2 and "--bay-width" in capsys.readouterr().err
    rc = main(["scenario", "warehouse", "--out", str(out), "--rack-height", "15"])
    assert rc == 2 and "--rack-height" in capsys.readouterr().err


def test_anchor_spacing_cuts_runs_into_equal_parts():
    from forktrack.buildings.warehouse_routes import rack_end_anchors

    lay = generate_layout(WarehouseSpec(length_m=50, width_m=30, aisles=4, dock_depth_m=8))
    ((x0, x1),) = lay.run_x
    assert (x0, x1) == pytest.approx((8.15, 8.15 + 14 * 2.7))
    ends = rack_end_anchors(lay, 8.0)
    spaced = rack_end_anchors(lay, 8.0, spacing_m=10.0)  # 37.8 m -> 4 parts of 9.45 m
    assert len(ends) == 2 * 4 and len(spaced) == 5 * 4
    xs = sorted({round(a[0], 9) for a in spaced})
    assert np.diff(xs) == pytest.approx([9.45] * 4)
    # alternating sides of the aisle, 0.1 m inside its edge
    first = [a for a in spaced if abs(a[1] - lay.aisle_y[0]) < 2]
    offsets = [round(a[1] - lay.aisle_y[0], 6) for a in sorted(first)]
    assert offsets == [-1.425, 1.425, -1.425, 1.425, -1.425]
