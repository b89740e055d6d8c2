"""Grid-accelerated tracer: identical output to the brute-force tracer, on warehouses and halls."""

import numpy as np
import pytest

from forktrack.buildings.warehouse import WarehouseSpec, generate_layout
from forktrack.scenario import load_scenario
from forktrack.scene import build_scene, trace_links
from forktrack.scene.grid import build_grid, trace_links_grid
from forktrack.simulation import anchors_of, scene_of


def _warehouse_scene():
    lay = generate_layout(
        WarehouseSpec(length_m=40, width_m=24, aisles=3, dock_depth_m=6, granularity="pallet")
    )
    walls = [(*a, *b, 0.3, 14.0) for a, b in lay.walls]
    boxes = [(r.cx, r.cy, r.sx, r.sy, 0.0, r.height_m) for r in lay.racks]
    return build_scene(walls, boxes), lay


def _same(a, b):
    assert np.array_equal(a.link_class, b.link_class)
    for name in ("distance_m", "path_m", "crossed_m", "bounce_xy"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name


@pytest.mark.parametrize("cell_m", [0.7, 2.0, 50.0])
def test_grid_matches_brute_force_in_a_warehouse(cell_m):
    scene, lay = _warehouse_scene()
    rng = np.random.default_rng(4)
    tags = np.column_stack([rng.uniform(0.3, 39.7, 400), rng.uniform(0.3, 23.7, 400), np.full(400, 1.5)])
    tags[:20, 0] = np.round(tags[:20, 0])  # on cell boundaries of the 2 m grid
    anchors = np.column_stack([rng.uniform(1, 39, 12), rng.choice(lay.aisle_y, 12), np.full(12, 8.0)])
    anchors[:3, 2] = 12.0  # above the racks: links over the rack tops
    kw = dict(soft_max_thickness_m=0.25, max_range_m=25.0)
    ref = trace_links(scene, tags, anchors, **kw)
    got = trace_links_grid(scene, tags, anchors, cell_m=cell_m, **kw)
    _same(ref, got)
    counts = ref.class_counts()
    assert counts[0] > 0 and counts[2] > 0 and counts[3] > 0  # the case mixes LOS, bounces and outs


def test_grid_matches_brute_force_on_a_paper_hall():
    scn = load_scenario("scenario-a", check_route=False).scenario
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = scn.building.bounds
    tags = np.column_stack(
        [rng.uniform(x0 - 1, x1 + 1, 300), rng.uniform(y0 - 1, y1 + 1, 300), np.full(300, 1.5)]
    )
    anchors = anchors_of(scn).positions()
    scene = scene_of(scn)
    _same(
        trace_links(scene, tags, anchors), trace_links_grid(scene, tags, anchors, grid=build_grid(scene, 1.0))
    )


def test_grid_lists_every_prism_it_overlaps():
    scene, _ = _warehouse_scene()
    g = build_grid(scene, 2.0)
    counts = np.bincount(g.items, minlength=scene.n_prisms)
    pr = scene.prism_table
    cols = np.floor((pr[:, 11] - g.x0) / 2.0) - np.floor((pr[:, 9] - g.x0) / 2.0) + 1
    rows = np.floor((pr[:, 12] - g.y0) / 2.0) - np.floor((pr[:, 10] - g.y0) / 2.0) + 1
    expect = np.minimum(cols, g.nx) * np.minimum(rows, g.ny)
    assert np.array_equal(counts, expect.astype(int))
    with pytest.raises(ValueError):
        build_grid(scene, 0.0)
