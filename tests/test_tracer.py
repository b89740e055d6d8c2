"""Tests of the scene geometry and the UWB link tracer; expected values are computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from forktrack.scene import build_scene, trace_links
from forktrack.streams import LinkClass

LOS, SOFT, HARD, OUT = (int(c) for c in LinkClass)

# blocker between tag (2, 5) and anchor (8, 5): x ∈ [4.5, 5.5], y ∈ [3, 7], 3 m high
BLOCKER = (5.0, 5.0, 1.0, 4.0, 0.0, 3.0)
# wall along y = 9.1, 0.2 m thick: its inner face is y = 9 for x ∈ [0, 10]
NORTH_WALL = (0.0, 9.1, 10.0, 9.1, 0.2, 3.0)
TAG = np.array([2.0, 5.0, 1.5])
ANCHOR = np.array([[8.0, 5.0, 2.5]])


def one(scene, tag, anchor, **kw):
    """Trace a single link and return its scalar fields."""
    tr = trace_links(scene, np.asarray(tag, float), np.asarray(anchor, float).reshape(1, 3), **kw)
    return (
        int(tr.link_class[0, 0]),
        float(tr.distance_m[0, 0]),
        float(tr.path_m[0, 0]),
        float(tr.crossed_m[0, 0]),
        tr.bounce_xy[0, 0],
    )


# --- geometry --------------------------------------------------------------------------------


def test_wall_prism_corners_and_outward_normals():
    s = build_scene([(0.0, 0.0, 4.0, 0.0, 0.2, 3.0)], [])
    assert s.n_prisms == 1 and s.n_faces == 4
    np.testing.assert_allclose(s.corners[0], [[0, -0.1], [4, -0.1], [4, 0.1], [0, 0.1]])
    np.testing.assert_allclose(s.face_normal, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=1e-15)
    np.testing.assert_allclose(s.bbox, [0, -0.1, 4, 0.1])
    assert s.face_height.tolist() == [3.0] * 4 and s.face_prism.tolist() == [0] * 4


def test_rotated_box_corners():
    s = build_scene([], [(1.0, 2.0, 2.0, 1.0, math.pi / 2, 2.0)])
    # yaw 90°: u = (0, 1), v = (−1, 0); half-extents 1 along u, 0.5 along v
    np.testing.assert_allclose(s.corners[0], [[1.5, 1], [1.5, 3], [0.5, 3], [0.5, 1]], atol=1e-12)
    assert s.z_max == 2.0 and s.n_boxes == 1 and s.n_walls == 0


@pytest.mark.parametrize(
    "walls, boxes",
    [
        ([(1, 1, 1, 1, 0.1, 3)], []),
        ([(0, 0, 1, 0, 0.0, 3)], []),
        ([(0, 0, 1, 0, 0.1, -1)], []),
        ([(0, 0, 1, 0, 0.1)], []),
        ([], [(0, 0, 0, 1, 0, 1)]),
        ([], [(0, 0, 1, 1, 0, float("nan"))]),
    ],
)
def test_build_scene_rejects_bad_rows(walls, boxes):
    with pytest.raises(ValueError):
        build_scene(walls, boxes)


# --- LOS / soft ------------------------------------------------------------------------------


def test_open_room_is_los_with_exact_distance():
    for scene in (build_scene([], []), build_scene([NORTH_WALL], [])):
        cls, d, path, crossed, bounce = one(scene, [1, 2, 1.5], [4, 6, 2.5])
        assert cls == LOS
        assert d == pytest.approx(math.sqrt(26)) and path == pytest.approx(math.sqrt(26))
        assert crossed == 0.0 and np.all(np.isnan(bounce))


def test_thin_partition_is_soft_with_oblique_length():
    scene = build_scene([(5.0, 0.0, 5.0, 10.0, 0.1, 3.0)], [])
    cls, d, path, crossed, _ = one(scene, [2, 5, 1.5], [8, 8, 2.5])
    # direction (6, 3, 1): cos(incidence on the x-normal) = 6 / √46
    assert cls == SOFT
    assert crossed == pytest.approx(0.1 / (6 / math.sqrt(46)), rel=1e-12)
    assert path == pytest.approx(math.sqrt(46)) and d == pytest.approx(math.sqrt(46))


def test_thick_wall_is_not_soft():
    scene = build_scene([(5.0, 0.0, 5.0, 10.0, 0.3, 3.0)], [])
    cls, _, path, crossed, _ = one(scene, [2, 5, 1.5], [8, 8, 2.5])
    assert crossed == pytest.approx(0.3 * math.sqrt(46) / 6)  # 0.339 m > 0.25 m
    assert cls == OUT and math.isnan(path)  # no face to bounce on in this scene
    assert one(scene, [2, 5, 1.5], [8, 8, 2.5], soft_max_thickness_m=0.35)[0] == SOFT


def test_rotated_box_traversed_along_its_axis():
    # yaw 45°, 1.0 m along v = (−1, 1)/√2: the flat ray (9, 7) → (7, 9) runs along v through the centre
    scene = build_scene([], [(8.0, 8.0, 0.5, 1.0, math.pi / 4, 3.0)])
    cls, _, _, crossed, _ = one(scene, [9, 7, 1.5], [7, 9, 1.5], soft_max_thickness_m=1.1)
    assert cls == SOFT and crossed == pytest.approx(1.0, rel=1e-12)


def test_ray_above_low_box_is_los():
    scene = build_scene([], [(5.0, 5.0, 1.0, 4.0, 0.0, 1.0)])
    cls, _, path, crossed, _ = one(scene, TAG, ANCHOR[0])
    assert cls == LOS and crossed == 0.0 and path == pytest.approx(math.sqrt(37))


def test_ray_below_box_top_at_entry_is_blocked():
    # box x ∈ [4, 5], 1 m high; ray (2, 5, 0.2) → (8, 5, 2.2): z = 0.2 + (x − 2)/3 is 0.867 at x = 4
    # and leaves the box through its top at x = 4.4; 3-D length 0.4 · √40 / 6
    scene = build_scene([], [(4.5, 5.0, 1.0, 4.0, 0.0, 1.0)])
    expected = 0.4 * math.sqrt(40) / 6
    cls, _, _, crossed, _ = one(scene, [2, 5, 0.2], [8, 5, 2.2])
    assert crossed == pytest.approx(expected, rel=1e-12)
    assert cls == OUT
    assert one(scene, [2, 5, 0.2], [8, 5, 2.2], soft_max_thickness_m=0.5)[0] == SOFT


# --- NLOS-hard -------------------------------------------------------------------------------


def test_blocked_link_bounces_on_side_wall():
    scene = build_scene([NORTH_WALL], [BLOCKER])
    cls, d, path, crossed, bounce = one(scene, TAG, ANCHOR[0])
    # image anchor (8, 13): unfolded 2-D length √(6² + 8²) = 10, Δz = 1; bounce halfway, (5, 9)
    assert cls == HARD
    assert path == pytest.approx(math.sqrt(101), rel=1e-12)
    np.testing.assert_allclose(bounce, [5.0, 9.0], atol=1e-12)
    assert d == pytest.approx(math.sqrt(37)) and crossed == pytest.approx(math.sqrt(37) / 6)


CORNER_WALLS = [(-0.2, 10.1, 10.2, 10.1, 0.2, 3.0), (10.1, -0.2, 10.1, 10.2, 0.2, 3.0)]
CORNER_BLOCKER = (7.5, 7.9, 0.6, 0.4, 0.0, 3.0)  # x ∈ [7.2, 7.8], y ∈ [7.7, 8.1]
CORNER_TAG, CORNER_ANCHOR = [6.0, 9.0, 1.5], [9.0, 7.0, 2.5]


def test_corner_bounce_takes_the_shorter_face():
    # room corner (10, 10). Face y = 10: image (9, 13), 2-D (3, 4) → 5, bounce at s = 1/4: (6.75, 10).
    # Face x = 10: image (11, 7), 2-D (5, −2) → √29, bounce at s = 4/5: (10, 7.4).
    cls, _, path, _, bounce = one(build_scene(CORNER_WALLS, [CORNER_BLOCKER]), CORNER_TAG, CORNER_ANCHOR)
    assert cls == HARD and path == pytest.approx(math.sqrt(25 + 1))
    np.testing.assert_allclose(bounce, [6.75, 10.0], atol=1e-12)


def test_corner_bounce_off_the_wall_end_uses_the_other_face():
    walls = [(-0.2, 10.1, 6.5, 10.1, 0.2, 3.0), CORNER_WALLS[1]]  # y = 10 face ends at x = 6.5 < 6.75
    cls, _, path, _, bounce = one(build_scene(walls, [CORNER_BLOCKER]), CORNER_TAG, CORNER_ANCHOR)
    assert cls == HARD and path == pytest.approx(math.sqrt(29 + 1))
    np.testing.assert_allclose(bounce, [10.0, 7.4], atol=1e-12)


def test_corner_bounce_with_blocked_leg_uses_the_next_candidate():
    column = (7.875, 8.5, 0.2, 0.2, 0.0, 3.0)  # on the leg (6.75, 10) → (9, 7), clear of the other
    scene = build_scene(CORNER_WALLS, [CORNER_BLOCKER, column])
    cls, _, path, _, bounce = one(scene, CORNER_TAG, CORNER_ANCHOR)
    assert cls == HARD and path == pytest.approx(math.sqrt(30))
    np.testing.assert_allclose(bounce, [10.0, 7.4], atol=1e-12)


def test_bounce_needs_face_tall_enough():
    low_wall = (0.0, 9.1, 10.0, 9.1, 0.2, 1.9)  # the bounce point (5, 9) is at z = 2.0 > 1.9
    assert one(build_scene([low_wall], [BLOCKER]), TAG, ANCHOR[0])[0] == OUT
    ok_wall = (0.0, 9.1, 10.0, 9.1, 0.2, 2.1)
    assert one(build_scene([ok_wall], [BLOCKER]), TAG, ANCHOR[0])[0] == HARD


def test_face_reflects_from_outside_only():
    # tag and anchor both north of the wall: its outer face y = 9.2 reflects, the inner one cannot
    scene = build_scene([NORTH_WALL], [(5.0, 11.0, 1.0, 2.0, 0.0, 3.0)])
    cls, _, path, _, bounce = one(scene, [2, 11, 1.5], [8, 11, 1.5])
    # δ = 1.8 each side: image (8, 7.4), 2-D √(36 + 12.96), bounce (5, 9.2)
    assert cls == HARD and path == pytest.approx(math.sqrt(36 + 3.6**2))
    np.testing.assert_allclose(bounce, [5.0, 9.2], atol=1e-12)


# --- OUT -------------------------------------------------------------------------------------


def test_obstacle_blocking_every_bounce_is_out():
    long_blocker = (5.0, 6.0, 1.0, 6.0, 0.0, 3.0)  # y ∈ [3, 9]: the legs to (5, 9) enter it
    cls, _, path, crossed, bounce = one(build_scene([NORTH_WALL], [long_blocker]), TAG, ANCHOR[0])
    assert cls == OUT and math.isnan(path) and np.all(np.isnan(bounce))
    assert crossed == pytest.approx(math.sqrt(37) / 6)


def test_path_longer_than_max_range_is_out():
    cls, d, path, crossed, _ = one(build_scene([], []), [0, 0, 1.5], [15, 0, 1.5])
    assert cls == OUT and d == 15.0 and math.isnan(path) and math.isnan(crossed)  # not traced
    assert one(build_scene([], []), [0, 0, 1.5], [15, 0, 1.5], max_range_m=16.0)[0] == LOS
    scene = build_scene([NORTH_WALL], [BLOCKER])  # bounce path √101 ≈ 10.05
    assert one(scene, TAG, ANCHOR[0], max_range_m=10.0)[0] == OUT
    assert one(scene, TAG, ANCHOR[0], max_range_m=10.1)[0] == HARD


# --- shapes ----------------------------------------------------------------------------------


def test_single_tag_and_batch_shapes():
    scene = build_scene([NORTH_WALL], [BLOCKER])
    anchors = np.array([[8.0, 5.0, 2.5], [2.0, 1.0, 2.5], [9.0, 2.0, 3.0]])
    single = trace_links(scene, TAG, anchors)
    assert single.link_class.shape == (1, 3) and single.link_class.dtype == np.int8
    assert single.bounce_xy.shape == (1, 3, 2)
    tags = np.vstack([TAG, [1.0, 1.0, 1.5], [3.0, 8.0, 1.5], [6.0, 2.0, 1.0]])
    batch = trace_links(scene, tags, anchors)
    for name in ("link_class", "distance_m", "path_m", "crossed_m"):
        assert getattr(batch, name).shape == (4, 3)
    assert batch.bounce_xy.shape == (4, 3, 2)
    np.testing.assert_array_equal(batch.link_class[0], single.link_class[0])
    np.testing.assert_array_equal(batch.path_m[:1], single.path_m)
    assert batch.class_counts().sum() == 12


@pytest.mark.parametrize(
    "tag, anchors",
    [(np.zeros(2), np.zeros((1, 3))), (np.zeros((2, 3)), np.zeros(3)), (np.zeros((1, 4)), None)],
)
def test_bad_shapes_raise(tag, anchors):
    anchors = np.zeros((1, 3)) if anchors is None else anchors
    with pytest.raises(ValueError):
        trace_links(build_scene([], []), tag, anchors)


# --- properties on a realistic building ------------------------------------------------------

BUILDING_WALLS = [
    (-0.1, 0.0, 20.1, 0.0, 0.2, 3.0),
    (20.0, -0.1, 20.0, 20.1, 0.2, 3.0),
    (20.1, 20.0, -0.1, 20.0, 0.2, 3.0),
    (0.0, 20.1, 0.0, -0.1, 0.2, 3.0),
    (8.0, 0.1, 8.0, 12.0, 0.1, 3.0),
    (0.1, 14.0, 6.0, 14.0, 0.1, 3.0),
    (12.0, 10.0, 19.9, 10.0, 0.3, 3.0),
    (14.0, 13.0, 14.0, 19.9, 0.3, 3.0),
]
BUILDING_BOXES = [(15.0, 5.0, 6.0, 1.2, 0.0, 2.5), (4.0, 6.0, 3.0, 1.0, 0.5, 2.0)]
BUILDING_ANCHORS = np.array([[0.5, 0.5, 2.8], [19.5, 0.5, 2.6], [19.5, 19.5, 2.9], [0.5, 19.5, 2.5]])


def _random_links(seed: int, n: int):
    rng = np.random.default_rng(seed)
    tags = np.column_stack([rng.uniform(0.2, 19.8, (n, 2)), rng.uniform(0.3, 2.0, n)])
    scene = build_scene(BUILDING_WALLS, BUILDING_BOXES)
    return scene, tags, trace_links(scene, tags, BUILDING_ANCHORS, max_range_m=25.0)


def test_consistency_properties():
    _, tags, tr = _random_links(1, 3000)
    cls, d, path, crossed = tr.link_class, tr.distance_m, tr.path_m, tr.crossed_m
    assert set(np.unique(cls)) == {LOS, SOFT, HARD, OUT}  # the sample exercises every class
    defined = ~np.isnan(path)
    assert np.array_equal(defined, cls != OUT)
    assert np.all(path[defined] >= d[defined] - 1e-12)
    assert np.array_equal(cls[defined] == LOS, crossed[defined] == 0.0)
    np.testing.assert_array_equal(path[cls <= SOFT], d[cls <= SOFT])
    assert np.all(crossed[cls == SOFT] <= 0.25) and np.all(crossed[cls == HARD] > 0.0)
    assert np.array_equal(np.isfinite(tr.bounce_xy[..., 0]), cls == HARD)
    np.testing.assert_allclose(
        d, np.linalg.norm(tags[:, None, :] - BUILDING_ANCHORS[None, :, :], axis=2), rtol=1e-14
    )


def test_hard_paths_obey_the_reflection_law():
    scene, tags, tr = _random_links(2, 2000)
    i_idx, j_idx = np.nonzero(tr.link_class == HARD)
    assert i_idx.size > 20
    p0, p1, n = scene.face_p0, scene.face_p1, scene.face_normal
    for i, j in zip(i_idx, j_idx, strict=True):
        t, a, q = tags[i], BUILDING_ANCHORS[j], tr.bounce_xy[i, j]
        on_face = np.abs(np.einsum("fk,fk->f", q - p0, n)) < 1e-9
        along = np.einsum("fk,fk->f", q - p0, p1 - p0) / np.einsum("fk,fk->f", p1 - p0, p1 - p0)
        ok = False
        for f in np.nonzero(on_face & (along > -1e-12) & (along < 1 + 1e-12))[0]:
            image = a[:2] - 2.0 * np.dot(a[:2] - p0[f], n[f]) * n[f]
            length = math.hypot(*(image - t[:2]), a[2] - t[2])
            ok |= abs(length - tr.path_m[i, j]) < 1e-9
        assert ok, (i, j)


def _inside_any(scene, pts):
    rel = pts[:, None, :2] - scene.centre[None]
    s = np.einsum("nkd,kd->nk", rel, scene.axis_u)
    r = np.einsum("nkd,kd->nk", rel, scene.axis_v)
    z = pts[:, None, 2]
    inside = (np.abs(s) <= scene.half[:, 0]) & (np.abs(r) <= scene.half[:, 1])
    return np.any(inside & (z >= 0.0) & (z <= scene.height), axis=1)


def test_crossed_length_matches_brute_force_sampling():
    scene, tags, tr = _random_links(3, 60)
    k = 20000
    u = (np.arange(k) + 0.5) / k
    for i in range(tags.shape[0]):
        for j in range(BUILDING_ANCHORS.shape[0]):
            if tr.distance_m[i, j] > 25.0:  # beyond range: not traced
                assert np.isnan(tr.crossed_m[i, j])
                continue
            pts = tags[i] + u[:, None] * (BUILDING_ANCHORS[j] - tags[i])
            est = _inside_any(scene, pts).mean() * tr.distance_m[i, j]
            assert abs(est - tr.crossed_m[i, j]) < 12 * tr.distance_m[i, j] / k, (i, j)


def test_swapping_tag_and_anchor_is_symmetric():
    scene, tags, tr = _random_links(4, 300)
    back = trace_links(scene, BUILDING_ANCHORS, tags, max_range_m=25.0)
    np.testing.assert_array_equal(back.link_class.T, tr.link_class)
    np.testing.assert_allclose(back.path_m.T, tr.path_m, rtol=1e-12, equal_nan=True)
    np.testing.assert_allclose(back.crossed_m.T, tr.crossed_m, rtol=1e-9, atol=1e-12)
