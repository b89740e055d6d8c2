"""Paths beyond one bounce: second-order reflections, edge diffraction, their losses.

Every expected length, point and loss below is worked out by hand from the geometry (images,
unfolded lengths, bend angles) and from the textbook formulas (Fresnel TE coefficient, ITU-R P.526
knife-edge J(ν)), not from the tracer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from forktrack.scene import PathKind, build_scene, trace_links
from forktrack.scene.paths import knife_edge_loss_db, reflection_loss_db
from forktrack.streams import LinkClass

HARD, OUT = int(LinkClass.NLOS_HARD), int(LinkClass.OUT)
C_MPS = 299_792_458.0
F_HZ = 3.9936e9  # DW1000 channel 2
EPS_R = 5.24


def fresnel_te_db(cos_t: float, eps: float = EPS_R) -> float:
    root = math.sqrt(eps - (1.0 - cos_t**2))
    return -20.0 * math.log10(abs((cos_t - root) / (cos_t + root)))


def j_db(nu: float) -> float:
    return 6.9 + 20.0 * math.log10(math.sqrt((nu - 0.1) ** 2 + 1.0) + nu - 0.1)


def trace_one(scene, tag, anchor, **kw):
    tr = trace_links(scene, np.asarray(tag, float), np.asarray(anchor, float).reshape(1, 3),
                     frequency_hz=F_HZ, permittivity=EPS_R, **kw)  # fmt: skip
    return tr, int(tr.link_class[0, 0]), int(tr.path_kind[0, 0]), float(tr.path_m[0, 0])


# --- losses ----------------------------------------------------------------------------------


def test_knife_edge_loss_is_six_db_at_grazing_and_zero_far_above():
    assert knife_edge_loss_db(0.0) == pytest.approx(6.03, abs=0.01)  # P.526: ≈ 6 dB at ν = 0
    assert knife_edge_loss_db(-1.0) == 0.0
    assert knife_edge_loss_db(2.0) == pytest.approx(j_db(2.0))
    assert knife_edge_loss_db(2.0) > knife_edge_loss_db(1.0) > knife_edge_loss_db(0.0)


def test_fresnel_loss_normal_and_grazing_incidence():
    gamma = (1.0 - math.sqrt(EPS_R)) / (1.0 + math.sqrt(EPS_R))
    assert reflection_loss_db(1.0, EPS_R) == pytest.approx(-20 * math.log10(-gamma))
    assert reflection_loss_db(1.0, EPS_R) == pytest.approx(8.13, abs=0.01)
    assert reflection_loss_db(1e-4, EPS_R) < 0.01


# --- corridor corner: diffraction round one vertical edge --------------------------------------

# a 4 m block whose corner (0, 0) is the inner corner of an L-shaped corridor
BLOCK = (2.0, 2.0, 4.0, 4.0, 0.0, 3.0)


def test_corridor_corner_diffraction_by_hand():
    scene = build_scene([], [BLOCK])
    tag, anchor = [2.0, -1.0, 1.0], [-1.0, 2.0, 1.0]
    _, cls, _, _ = trace_one(scene, tag, anchor)
    assert cls == OUT  # the paper's model: no single bounce round a corner
    tr, cls, kind, path = trace_one(scene, tag, anchor, diffraction=True)
    assert cls == HARD and kind == PathKind.DIFFRACTION
    assert path == pytest.approx(2 * math.sqrt(5.0), rel=1e-12)  # |T − E| + |E − A|
    np.testing.assert_allclose(tr.bounce_xy[0, 0], [0.0, 0.0], atol=1e-12)
    bend = math.atan2(3.0, 4.0)  # between (−2, 1) and (−1, 2): cross −3, dot 4
    nu = bend * math.sqrt(2 * 5.0 / ((C_MPS / F_HZ) * 2 * math.sqrt(5.0)))
    assert float(tr.loss_db[0, 0]) == pytest.approx(j_db(nu), rel=1e-9)


def test_path_rule_strongest_bounce_or_first_edge():
    # a wall with face y = −3 under the corner: its bounce T → (8/7, −3) → A is 7.616 m long with a
    # 7.6 dB Fresnel loss; the corner's diffraction is 4.472 m long with ≈ 24 dB of edge loss
    scene = build_scene([(-5.0, -3.1, 6.0, -3.1, 0.2, 3.0)], [BLOCK])
    tag, anchor = [2.0, -1.0, 1.0], [-1.0, 2.0, 1.0]
    tr, cls, kind, path = trace_one(scene, tag, anchor, diffraction=True)
    assert kind == PathKind.REFLECTION and path == pytest.approx(math.sqrt(9.0 + 49.0), rel=1e-12)
    np.testing.assert_allclose(tr.bounce_xy[0, 0], [2.0 - 3.0 * 2 / 7, -3.0], atol=1e-12)
    cos_t = 2.0 / math.hypot(3.0 * 2 / 7, 2.0)
    assert float(tr.loss_db[0, 0]) == pytest.approx(fresnel_te_db(cos_t), rel=1e-9)
    _, cls, kind, path = trace_one(scene, tag, anchor, diffraction=True, path_rule="first")
    assert cls == HARD and kind == PathKind.DIFFRACTION and path == pytest.approx(2 * math.sqrt(5.0))
    with pytest.raises(ValueError):
        trace_one(scene, tag, anchor, path_rule="loudest")


def test_diffraction_needs_the_edge_to_reach_the_path_height():
    low = (2.0, 2.0, 4.0, 4.0, 0.0, 0.9)  # block lower than both ends: the direct path clears it
    _, cls, kind, _ = trace_one(build_scene([], [low]), [2.0, -1.0, 1.0], [-1.0, 2.0, 1.0], diffraction=True)
    assert cls == int(LinkClass.LOS) and kind == PathKind.DIRECT


# --- doorway: round both corners of a thick door jamb ------------------------------------------

# a 0.3 m wall along y = 0 with a 1 m doorway x ∈ [−0.5, 0.5]
DOOR_WALLS = [(-5.0, 0.0, -0.5, 0.0, 0.3, 2.6), (0.5, 0.0, 5.0, 0.0, 0.3, 2.6)]


def test_doorway_diffraction_round_the_jamb_by_hand():
    scene = build_scene(DOOR_WALLS)
    tag, anchor = [-3.0, -0.4, 1.2], [-1.5, 1.0, 1.2]
    _, cls, _, _ = trace_one(scene, tag, anchor, max_bounces=2)
    assert cls == OUT  # no bounce reaches A: the far jamb's end face reflects off its face
    tr, cls, kind, path = trace_one(scene, tag, anchor, diffraction=True)
    assert cls == HARD and kind == PathKind.DIFFRACTION
    e1, e2 = (-0.5, -0.15), (-0.5, 0.15)  # the jamb's two corners
    h1 = math.hypot(2.5, 0.25)
    h3 = math.hypot(1.0, 0.85)
    assert path == pytest.approx(h1 + 0.3 + h3, rel=1e-12)
    np.testing.assert_allclose(tr.bounce_xy[0, 0], e1, atol=1e-12)
    np.testing.assert_allclose(tr.second_xy[0, 0], e2, atol=1e-12)
    bend = math.atan2(0.75, 0.075) + math.atan2(0.3, 0.255)  # at E₁ and at E₂
    d1, d2 = h1 + 0.15, h3 + 0.15
    nu = bend * math.sqrt(2 * d1 * d2 / ((C_MPS / F_HZ) * (d1 + d2)))
    assert float(tr.loss_db[0, 0]) == pytest.approx(j_db(nu), rel=1e-9)


def test_multi_edge_chain_through_two_doorways():
    # two parallel 0.3 m walls (y = 0 and y = 3), doors at x ∈ [−0.5, 0.5] and x ∈ [3.5, 4.5]
    walls = [*DOOR_WALLS, (-5.0, 3.0, 3.5, 3.0, 0.3, 2.6), (4.5, 3.0, 9.0, 3.0, 0.3, 2.6)]
    scene = build_scene(walls)
    tag, anchor = [-3.0, -0.4, 1.0], [7.0, 3.4, 1.0]
    _, cls, _, _ = trace_one(scene, tag, anchor, max_bounces=2)
    assert cls == OUT
    tr, cls, kind, path = trace_one(scene, tag, anchor, diffraction=True)
    assert cls == HARD and kind == PathKind.DIFFRACTION
    # taut string: under wall 1 to the near jamb's lower corner E₁ = (−0.5, −0.15), straight
    # through both doorways to the far jamb's upper corner E₂ = (4.5, 3.15) (the leg E₁ → E₂
    # crosses y = 0.15 at x = 0.0 and y = 2.85 at x ≈ 4.05, inside both doors), then to A
    expected = math.hypot(2.5, 0.25) + math.hypot(5.0, 3.3) + math.hypot(2.5, 0.25)
    assert path == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(tr.bounce_xy[0, 0], [-0.5, -0.15], atol=1e-12)
    np.testing.assert_allclose(tr.second_xy[0, 0], [4.5, 3.15], atol=1e-12)
    assert float(tr.loss_db[0, 0]) > 2 * 6.0  # two edges, each at least J(0) ≈ 6 dB


# --- L-shaped two-bounce case ----------------------------------------------------------------

# two perpendicular walls with faces y = 0 and x = 0 (a corner reflector), and a diamond
# (1 m box turned 45°) on the straight line between T and A
CORNER_WALLS = [(-1.0, -0.1, 11.0, -0.1, 0.2, 3.0), (-0.1, -1.0, -0.1, 11.0, 0.2, 3.0)]
DIAMOND = (2.5, 2.5, 1.0, 1.0, math.pi / 4, 3.0)


def test_two_bounce_corner_reflector_by_hand():
    scene = build_scene(CORNER_WALLS, [DIAMOND])
    tag, anchor = [4.0, 1.0, 1.5], [1.0, 4.0, 2.5]
    _, cls, _, _ = trace_one(scene, tag, anchor)
    assert cls == OUT  # each single bounce passes through the diamond
    tr, cls, kind, path = trace_one(scene, tag, anchor, max_bounces=2)
    assert cls == HARD and kind == PathKind.DOUBLE_REFLECTION
    # A mirrored in x = 0 → (−1, 4), then in y = 0 → (−1, −4): H = |(−1, −4) − (4, 1)| = √50
    h = math.sqrt(50.0)
    length = math.sqrt(50.0 + 1.0)
    assert path == pytest.approx(length, rel=1e-12)
    np.testing.assert_allclose(tr.bounce_xy[0, 0], [3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(tr.second_xy[0, 0], [0.0, 3.0], atol=1e-12)
    cos_t = (1.0 / math.sqrt(2.0)) * h / length  # both bounces at 45° in plan
    assert float(tr.loss_db[0, 0]) == pytest.approx(2 * fresnel_te_db(cos_t), rel=1e-9)
    # with diffraction too, the two reflections (≈ 2 × 3 dB) beat every edge (≥ 6 dB each)
    _, cls, kind, path2 = trace_one(scene, tag, anchor, max_bounces=2, diffraction=True)
    assert kind == PathKind.DOUBLE_REFLECTION and path2 == pytest.approx(length)


def test_two_bounce_respects_the_wall_height():
    low = [(x0, y0, x1, y1, t, 1.6) for x0, y0, x1, y1, t, _ in CORNER_WALLS]
    # the second bounce point sits at z = 1.5 + 1 · (√2 + 3√2) / √50 = 2.3 m, above a 1.6 m wall
    scene = build_scene(low, [DIAMOND])
    _, cls, _, _ = trace_one(scene, [4.0, 1.0, 1.5], [1.0, 4.0, 2.5], max_bounces=2)
    assert cls == OUT


# --- options and the unchanged default --------------------------------------------------------


def test_defaults_are_the_single_bounce_model():
    rng = np.random.default_rng(7)
    scene = build_scene(CORNER_WALLS + DOOR_WALLS, [DIAMOND, BLOCK])
    tags = np.column_stack([rng.uniform(-4, 10, 300), rng.uniform(-4, 10, 300), np.full(300, 1.5)])
    anchors = np.array([[6.0, 6.0, 2.5], [-3.0, 2.0, 2.7], [8.0, -2.0, 2.2]])
    a = trace_links(scene, tags, anchors)
    b = trace_links(scene, tags, anchors, max_bounces=1, diffraction=False)
    assert np.array_equal(a.link_class, b.link_class)
    assert np.array_equal(a.path_m, b.path_m, equal_nan=True)
    kinds = set(np.unique(a.path_kind).tolist())
    assert kinds <= {PathKind.NONE, PathKind.DIRECT, PathKind.REFLECTION}
    c = trace_links(scene, tags, anchors, max_bounces=2, diffraction=True)
    # the extended search only adds paths: every link that had one keeps its class
    had = a.link_class != OUT
    assert np.array_equal(c.link_class[had], a.link_class[had])
    assert np.count_nonzero(c.link_class == OUT) < np.count_nonzero(a.link_class == OUT)
    # a strongest path is never longer than the direct distance allows and never shorter
    hard = c.link_class == HARD
    assert np.all(c.path_m[hard] >= c.distance_m[hard] - 1e-9)


@pytest.mark.parametrize(
    "kw", [{"max_bounces": 3}, {"max_bounces": 0}, {"frequency_hz": 0.0}, {"permittivity": 0.5}]
)
def test_bad_options_are_rejected(kw):
    with pytest.raises(ValueError):
        trace_links(build_scene([], [BLOCK]), np.zeros(3), np.ones((1, 3)), **kw)


# --- scenario keys ----------------------------------------------------------------------------


def test_scene_keys_reach_the_tracer(write_scenario, scenario_dict):
    from forktrack.commands.links import link_report
    from forktrack.scenario import load_scenario

    scn = load_scenario(write_scenario(scenario_dict), check_route=False).scenario
    assert scn.scene.max_bounces == 1 and scn.scene.diffraction is False  # the paper's model
    scenario_dict["scene"] = {"max_bounces": 2, "diffraction": True, "frequency_ghz": 3.9936}
    path = write_scenario(scenario_dict)
    kw = load_scenario(path, check_route=False).scenario.scene.trace_kwargs()
    assert kw == {"max_bounces": 2, "diffraction": True, "frequency_hz": 3.9936e9, "permittivity": 5.24,
                  "path_rule": "strongest", "tracer": "auto"}  # fmt: skip
    report = link_report(str(path), 5.0, 4.0)
    assert {a["class"] for a in report["anchors"]} <= {"los", "nlos_soft", "nlos_hard", "out"}


@pytest.mark.parametrize(
    "scene, field",
    [({"max_bounces": 3}, "scene.max_bounces"), ({"diffraction": "maybe"}, "scene.diffraction"),
     ({"frequency_ghz": -1}, "scene.frequency_ghz"), ({"order": 2}, "scene.order"),
     ({"path_rule": "loudest"}, "scene.path_rule")],
)  # fmt: skip
def test_bad_scene_keys_name_the_field(write_scenario, scenario_dict, scene, field):
    from forktrack.errors import ScenarioError
    from forktrack.scenario import load_scenario

    scenario_dict["scene"] = scene
    path = write_scenario(scenario_dict)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, check_route=False)
    assert f"{path}: {field}" in str(info.value)
