"""Grid tracer (scene/grid_tracer.py): bit-identical output to the brute-force tracer."""

import numpy as np
import pytest
import yaml

from forktrack.buildings.warehouse import WarehouseSpec, generate_layout
from forktrack.commands.warehouse import write_warehouse
from forktrack.errors import ScenarioError
from forktrack.scenario import load_scenario
from forktrack.scene import build_scene, trace_links
from forktrack.scene.grid import build_grid
from forktrack.scene.grid_tracer import trace_index
from forktrack.scene.mirrors import mirror_planes
from forktrack.scene.tracer import GRID_MIN_FACES
from forktrack.simulation import anchors_of, scene_of, simulate_run
from forktrack.streams import LinkClass

FIELDS = ("link_class", "distance_m", "path_m", "crossed_m", "bounce_xy", "path_kind", "loss_db", "second_xy")


def _warehouse_scene(**kw):
    spec = dict(length_m=40, width_m=24, aisles=3, dock_depth_m=6, granularity="pallet") | kw
    lay = generate_layout(WarehouseSpec(**spec))
    walls = [(*a, *b, 0.3, 14.0) for a, b in lay.walls]
    boxes = [(r.cx, r.cy, r.sx, r.sy, 0.0, r.height_m) for r in lay.racks]
    return build_scene(walls, boxes), lay


def _same(scene, tags, anchors, **kw):
    ref = trace_links(scene, tags, anchors, tracer="brute_force", **kw)
    got = trace_links(scene, tags, anchors, tracer="grid", **kw)
    for name in FIELDS:
        assert np.array_equal(getattr(ref, name), getattr(got, name), equal_nan=True), name
    return ref


def test_grid_matches_brute_force_in_a_warehouse():
    scene, lay = _warehouse_scene()
    rng = np.random.default_rng(4)
    tags = np.column_stack(
        [rng.uniform(0.3, 39.7, 400), rng.uniform(0.3, 23.7, 400), rng.uniform(0.2, 3, 400)]
    )
    tags[:20, 0] = np.round(tags[:20, 0])  # on cell boundaries of the 2 m grid
    tags[20:40, 1] = rng.choice(lay.aisle_y, 20)  # on aisle centre lines, as trucks drive
    anchors = np.column_stack([rng.uniform(1, 39, 12), rng.choice(lay.aisle_y, 12), np.full(12, 8.0)])
    anchors[:3, 2] = 12.0  # above the racks: links over the rack tops
    ref = _same(scene, tags, anchors, soft_max_thickness_m=0.25, max_range_m=25.0)
    counts = ref.class_counts()
    assert counts[LinkClass.LOS] > 0 and counts[LinkClass.NLOS_HARD] > 50 and counts[LinkClass.OUT] > 0
    hard = ref.link_class == LinkClass.NLOS_HARD
    assert np.all(ref.path_m[hard] > ref.distance_m[hard])  # the bounce path is longer than d


def test_grid_matches_brute_force_with_rotated_racks_and_soft_walls():
    """Yawed boxes (planes with irrational normals), a thin partition (NLOS-soft), tags inside
    prisms and straight below anchors."""
    _, lay = _warehouse_scene(length_m=30, width_m=18, aisles=2)
    rng = np.random.default_rng(9)
    boxes = [
        (rng.uniform(2, 28), rng.uniform(2, 16), 1.2, 0.8, rng.uniform(0, np.pi), 3.0) for _ in range(40)
    ]
    walls = [(*a, *b, 0.3, 14.0) for a, b in lay.walls] + [(5.0, 1.0, 5.0, 17.0, 0.12, 4.0)]
    racks = [(r.cx, r.cy, r.sx, r.sy, 0.0, r.height_m) for r in lay.racks]
    scene = build_scene(walls, racks + boxes)
    tags = np.column_stack([rng.uniform(0, 30, 500), rng.uniform(0, 18, 500), rng.uniform(0.1, 2.5, 500)])
    anchors = np.column_stack([rng.uniform(1, 29, 8), rng.uniform(1, 17, 8), rng.uniform(2, 9, 8)])
    tags[:8, :2] = anchors[:, :2]  # straight below each anchor
    ref = _same(scene, tags, anchors, soft_max_thickness_m=0.25, max_range_m=20.0, permittivity=3.0)
    assert np.all(ref.class_counts() > 0)


def test_grid_matches_brute_force_on_a_paper_hall():
    scn = load_scenario("scenario-a", check_route=False).scenario
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = scn.building.bounds
    tags = np.column_stack(
        [rng.uniform(x0 - 1, x1 + 1, 300), rng.uniform(y0 - 1, y1 + 1, 300), np.full(300, 1.5)]
    )
    _same(scene_of(scn), tags, anchors_of(scn).positions())


def test_auto_takes_the_grid_only_for_large_scenes_of_the_paper_model(monkeypatch):
    import forktrack.scene.grid_tracer as gt

    calls = []
    real = gt.grid_trace
    monkeypatch.setattr(gt, "grid_trace", lambda *a, **k: calls.append(1) or real(*a, **k))
    big, _ = _warehouse_scene()
    small = scene_of(load_scenario("scenario-a", check_route=False).scenario)
    tag, anchors = np.array([5.0, 5.0, 1.5]), np.array([[8.0, 9.0, 8.0]])
    trace_links(small, tag, anchors)
    assert calls == []
    trace_links(big, tag, anchors)
    assert calls == [1]
    trace_links(big, tag, anchors, max_bounces=2)  # the extended search: brute force
    assert calls == [1]
    with pytest.raises(ValueError, match="grid"):
        trace_links(big, tag, anchors, diffraction=True, tracer="grid")
    with pytest.raises(ValueError, match="tracer"):
        trace_links(big, tag, anchors, tracer="bvh")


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


def test_mirror_planes_group_coplanar_faces():
    scene, _ = _warehouse_scene()
    mp = mirror_planes(scene)
    assert sorted(mp.face.tolist()) == list(range(scene.n_faces))  # every face in one plane
    fc = scene.face_table
    for p in range(mp.offset.shape[0]):
        faces = mp.face[mp.start[p] : mp.start[p + 1]]
        assert np.allclose(fc[faces, 4:6], mp.normal[p], atol=1e-12)
        np.testing.assert_allclose(
            fc[faces, 0] * fc[faces, 4] + fc[faces, 1] * fc[faces, 5], mp.offset[p], atol=1e-9
        )
        assert np.all(np.diff(mp.lo[mp.start[p] : mp.start[p + 1]]) >= 0)
    # the front of every rack row is one plane: far fewer planes than faces
    assert mp.offset.shape[0] < scene.n_faces / 5
    flush = trace_index(scene).flush
    assert 0.3 < np.mean(flush >= 0) < 0.9  # pallets of a bay stand against each other


def _small_warehouse_file(tmp_path, tracer=None):
    path = tmp_path / "w.yaml"
    spec = {"length_m": 50, "width_m": 30, "aisles": 4, "dock_depth_m": 8, "granularity": "pallet"}
    write_warehouse(
        path, spec, {"placement": "grid", "grid": (4, 2)}, {"trucks": 2}, max_range_m=30.0, name="w"
    )
    if tracer is not None:
        data = yaml.safe_load(path.read_text())
        data["scene"] = {"tracer": tracer}
        path.write_text(yaml.safe_dump(data))
    return path


def test_simulated_warehouse_runs_are_the_same_with_either_tracer(tmp_path):
    """The simulator picks the grid on a warehouse (auto) and its ranges are the brute force's."""
    auto = load_scenario(_small_warehouse_file(tmp_path))
    assert scene_of(auto.scenario).n_faces >= GRID_MIN_FACES
    (tmp_path / "b").mkdir()
    brute = load_scenario(_small_warehouse_file(tmp_path / "b", "brute_force"))
    a, b = simulate_run(auto, 7), simulate_run(brute, 7)
    assert a.ranges.range_m.shape[0] > 100 and np.any(a.ranges.link_class == LinkClass.NLOS_HARD)
    for name in ("range_m", "link_class", "t_s"):
        assert np.array_equal(getattr(a.ranges, name), getattr(b.ranges, name)), name


def test_grid_tracer_key_rejects_the_extended_search(tmp_path):
    path = _small_warehouse_file(tmp_path, "grid")
    data = yaml.safe_load(path.read_text())
    data["scene"]["max_bounces"] = 2
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, check_route=False)
    msg = str(info.value)
    assert "scene" in msg and "tracer 'grid' supports max_bounces: 1" in msg and "\n" not in msg
