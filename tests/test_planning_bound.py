"""Planner maths: CRLB, HDOP and NLOS-hard bias against analytic and independent computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from forktrack.channel import ChannelProfile
from forktrack.planning.bound import cell_maps, link_weights
from forktrack.planning.grid import floor_grid, inside_any_prism
from forktrack.planning.links import FloorLinks, trace_in_range
from forktrack.scene import build_scene, trace_links
from forktrack.streams import LinkClass


def const_profile(
    sigma=(0.05, 0.08, 0.2), offset=(0.0, 0.0, 0.0), min_power=None, rss=-80.0
) -> ChannelProfile:
    n = 301
    ones = np.ones(n)
    return ChannelProfile(
        name="const",
        grid_m=np.arange(n) * 0.1,
        offset_m=np.array([o * ones for o in offset]),
        range_sigma_m=np.array([s * ones for s in sigma]),
        rss_mean_dbm=rss * np.ones((3, n)),
        rss_sigma_db=np.ones((3, n)),
        min_power_dbm=min_power,
        max_range_m=30.0,
        interpolation="linear",
        source="test",
        notes=(),
    )


def links_for(tag_xy, anchors_xy, classes, path=None) -> FloorLinks:
    """FloorLinks for one tag and anchors at the tag's height (2-D geometry)."""
    a = np.asarray(anchors_xy, float)
    diff = np.asarray(tag_xy, float)[None, :] - a
    d = np.hypot(diff[:, 0], diff[:, 1])
    p = d if path is None else np.asarray(path, float)
    return FloorLinks(
        np.array([classes], np.int8), d[None], p[None], (diff[:, 0] / d)[None], (diff[:, 1] / d)[None]
    )


def test_crlb_of_four_symmetric_los_anchors_is_sigma():
    # J = sum u u^T / s^2 = diag(2, 2) / s^2 -> tr(J^-1) = s^2 -> bound = s; HDOP = 1
    links = links_for((0, 0), [(5, 0), (-5, 0), (0, 5), (0, -5)], [0, 0, 0, 0])
    m = cell_maps(links, const_profile())
    assert m.crlb_m[0] == pytest.approx(0.05, rel=1e-9)
    assert m.hdop[0] == pytest.approx(1.0, rel=1e-9)
    assert m.bias_m[0] == 0.0 and m.total_m[0] == pytest.approx(0.05)
    assert (m.n_los[0], m.n_hard[0], m.n_counted[0]) == (4, 0, 4)


def test_crlb_mixed_sigmas_hand_computed():
    # anchors on +x (LOS, 0.05), +y (NLOS-soft, 0.08), -x (LOS): J = diag(2/0.05^2, 1/0.08^2)
    links = links_for((0, 0), [(3, 0), (0, 4), (-6, 0)], [0, 1, 0])
    m = cell_maps(links, const_profile())
    expected = np.sqrt(0.05**2 / 2 + 0.08**2)
    assert m.crlb_m[0] == pytest.approx(expected, rel=1e-9)
    assert (m.n_los[0], m.n_soft[0]) == (2, 1)


def test_fewer_than_three_anchors_is_not_covered():
    m = cell_maps(links_for((0, 0), [(3, 0), (0, 4), (-6, 0)], [0, 3, 0]), const_profile())
    assert not m.covered[0] and np.isinf(m.crlb_m[0]) and np.isinf(m.total_m[0])


def test_nlos_hard_bias_matches_an_equal_weight_least_squares_solve():
    anchors = np.array([(6.0, 1.0), (-4.0, 3.0), (1.0, -7.0), (-3.0, -5.0)])
    tag = np.array([0.3, -0.2])
    d = np.hypot(*(tag - anchors).T)
    beta = np.array([0.0, 0.04, 0.0, 0.0])  # a small excess on the NLOS-hard link
    classes = [0, 2, 0, 0]
    prof = const_profile()
    m = cell_maps(links_for(tag, anchors, classes, path=d + beta), prof)

    def resid(p):  # the locator weighs every range alike (it cannot know the class)
        return np.hypot(*(p - anchors).T) - (d + beta)

    est = least_squares(resid, tag, xtol=1e-14, ftol=1e-14, gtol=1e-14).x
    assert m.bias_m[0] == pytest.approx(np.hypot(*(est - tag)), rel=2e-2)  # linearisation: O(beta^2)
    assert m.n_hard[0] == 1


def test_detection_probability_weights_the_information():
    # mean RSS at the minimum power: q = 0.5 -> J halves -> bound x sqrt(2); counted (q >= 0.5)
    links = links_for((0, 0), [(5, 0), (-5, 0), (0, 5), (0, -5)], [0, 0, 0, 0])
    lw = link_weights(links, const_profile(min_power=-80.0))
    np.testing.assert_allclose(lw.w, 0.5 / 0.05**2)
    m = cell_maps(links, const_profile(min_power=-80.0))
    assert m.crlb_m[0] == pytest.approx(0.05 * np.sqrt(2.0))
    assert cell_maps(links, const_profile(min_power=-70.0)).n_counted[0] == 0


def test_kth_best_rss_and_out_links_ignored():
    links = links_for((0, 0), [(5, 0), (-5, 0), (0, 5), (0, -5), (9, 9)], [0, 0, 0, 0, LinkClass.OUT])
    m = cell_maps(links, const_profile(rss=-85.0), kth=4)
    assert m.kth_best_rss_dbm[0] == -85.0 and m.n_counted[0] == 4
    assert np.isnan(cell_maps(links, const_profile(), kth=5).kth_best_rss_dbm[0])


def test_trace_in_range_equals_the_full_tracer():
    scene = build_scene(
        [(0, 0, 20, 0, 0.3, 5), (20, 0, 20, 12, 0.3, 5), (8, 2, 8, 9, 0.3, 3)], [(14, 6, 2, 1, 0.0, 2.5)]
    )
    rng = np.random.default_rng(1)
    tags = np.column_stack([rng.uniform(0.5, 19.5, 400), rng.uniform(0.5, 11.5, 400), np.full(400, 1.5)])
    anchors = np.array([[1.0, 1.0, 3.0], [19.0, 11.0, 3.0], [10.0, 6.0, 2.8]])
    full = trace_links(scene, tags, anchors, soft_max_thickness_m=0.25, max_range_m=9.0)
    fast = trace_in_range(scene, tags, anchors, soft_max_thickness_m=0.25, max_range_m=9.0)
    np.testing.assert_array_equal(fast.link_class, full.link_class)
    np.testing.assert_array_equal(fast.path_m, full.path_m)
    np.testing.assert_allclose(fast.distance_m, full.distance_m, rtol=1e-12)
    assert (full.link_class == LinkClass.OUT).any() and (full.link_class == LinkClass.NLOS_HARD).any()
    # gradient of the 3-D distance w.r.t. the tag's x, y by central differences
    h = 1e-6
    dx = np.linalg.norm(tags[:5, None, :] + [h, 0, 0] - anchors, axis=2)
    dx -= np.linalg.norm(tags[:5, None, :] - [h, 0, 0] - anchors, axis=2)
    np.testing.assert_allclose(fast.ux[:5], dx / (2 * h), atol=1e-6)


def test_grid_marks_cells_inside_walls_and_racks():
    scene = build_scene([(0, 0, 10, 0, 0.6, 3)], [(5, 5, 2, 2, 0.0, 2)])
    g = floor_grid(scene, (0, 0, 10, 10), 0.5)
    assert g.shape == (20, 20)
    # the 2 m x 2 m box (16 cells) and the 0.6 m wall's first row (centres at y = 0.25)
    assert g.n_free == 400 - 16 - 20
    pts = np.array([[5.0, 5.0], [1.0, 0.1], [1.0, 0.35]])
    assert inside_any_prism(scene, pts).tolist() == [True, True, False]
