"""The built-in scenarios: they load, their routes meet the brief, and their geometry produces the
link conditions the paper describes (B: LOS everywhere; A: NLOS-soft and NLOS-hard along the route;
corridor: the survey's classes)."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.scenario import builtin_scenario_names, load_scenario
from forktrack.scene import trace_links
from forktrack.simulation import (
    anchors_of,
    command_log,
    effective_profile,
    nominal_truth,
    scene_of,
    trace_route,
)
from forktrack.streams import LINK_CLASS_NAMES, LinkClass


@pytest.mark.parametrize("name", ["scenario-a", "scenario-b", "corridor"])
def test_route_brief(name):
    """≥ 60 s with straight runs, curves (|ω| > 0 while moving), reversing and a spin in place."""
    loaded = load_scenario(name)
    truth = nominal_truth(loaded)
    assert truth.t_s[-1] >= 60.0
    moving = np.abs(truth.v_mps) > 0.2
    turning = np.abs(truth.omega_radps) > 0.05
    assert np.any(moving & ~turning), "straight runs"
    assert np.any(moving & turning), "curves"
    assert np.any(truth.v_mps < -0.2), "reversing"
    assert np.any((np.abs(truth.v_mps) < 1e-9) & (np.abs(truth.omega_radps) > 0.3)), "spin in place"
    assert command_log(loaded).duration_s == pytest.approx(truth.t_s[-1], abs=0.01)


def _route_classes(name: str) -> np.ndarray:
    loaded = load_scenario(name)
    scn = loaded.scenario
    _, _, links = trace_route(scn, nominal_truth(loaded), effective_profile(scn))
    return links.link_class


def test_scenario_b_is_los_along_the_whole_route():
    assert np.all(_route_classes("scenario-b") == LinkClass.LOS)


def test_scenario_a_has_soft_and_hard_links_along_the_route():
    lc = _route_classes("scenario-a")
    frac = np.bincount(lc.ravel(), minlength=4) / lc.size
    assert frac[LinkClass.NLOS_SOFT] > 0.05
    assert frac[LinkClass.NLOS_HARD] > 0.03
    assert frac[LinkClass.LOS] > 0.5
    # every anchor sees at least two classes along the route
    assert all(len(np.unique(lc[:, j])) >= 2 for j in range(lc.shape[1]))


def test_scenarios_a_and_b_differ_only_in_interior_geometry():
    a = load_scenario("scenario-a").scenario
    b = load_scenario("scenario-b").scenario
    assert a.anchors == b.anchors and a.route == b.route and a.vehicle == b.vehicle
    assert a.sensors == b.sensors and a.simulation == b.simulation
    assert a.building.walls[:4] == b.building.walls
    assert not b.building.obstacles and a.building.obstacles


def test_corridor_survey_classes():
    loaded = load_scenario("corridor")
    scn = loaded.scenario
    anchors = anchors_of(scn)
    index = {a: j for j, a in enumerate(anchors.anchor_id.tolist())}
    profile = effective_profile(scn)
    checked = 0
    for p in scn.survey:
        z = scn.vehicle.tag_height_m if p.z is None else p.z
        tr = trace_links(
            scene_of(scn), np.array([p.x, p.y, z]), anchors.positions(), max_range_m=profile.max_range_m
        )
        for aid, label in p.expected.items():
            got = LINK_CLASS_NAMES[int(tr.link_class[0, index[aid]])]
            assert got == label, f"survey point ({p.x}, {p.y}) anchor {aid}: {got} != {label}"
            if label in ("los", "nlos_soft"):
                d = tr.distance_m[0, index[aid]]
                assert 4.0 <= d <= 9.0
            checked += 1
    assert checked >= 18


def test_corridor_hard_bounce_length_by_hand():
    """Tag (9.5, 1.2), anchor 3 (3, 4): image of the anchor in the corridor's south wall face
    y = 0.15 is (3, −3.7); the bounce path is |tag − image| = √(6.5² + 4.9²) = 8.140 m."""
    scn = load_scenario("corridor").scenario
    anchors = anchors_of(scn)
    tr = trace_links(scene_of(scn), np.array([9.5, 1.2, 1.5]), anchors.positions())
    assert tr.link_class[0, 2] == LinkClass.NLOS_HARD
    assert tr.path_m[0, 2] == pytest.approx(np.hypot(6.5, 4.9), abs=1e-9)


def test_all_builtins_load():
    for name in builtin_scenario_names():
        assert load_scenario(name).name == name


@pytest.mark.parametrize("name", ["scenario-a", "scenario-b"])
def test_paper_routes_cross_the_poor_floor_zones(name):
    """The flow camera (1 m left of the centre) crosses the glossy strip (80: outlier-prone, below
    the outlier threshold 100) for several seconds and stands over the dark dock area (35 < 50:
    the camera fails) for at least one second, on the noise-free route."""
    from forktrack.sensors import floor_quality
    from forktrack.sensors.flow import outlier_probability

    loaded = load_scenario(name)
    flow = loaded.scenario.sensors.flow
    truth = nominal_truth(loaded)
    lx, ly = loaded.scenario.vehicle.flow_lever_arm_m
    c, s = np.cos(truth.yaw_rad), np.sin(truth.yaw_rad)
    q = floor_quality(truth.x_m + c * lx - s * ly, truth.y_m + s * lx + c * ly, flow)
    dt = 1.0 / loaded.scenario.simulation.step_hz
    glossy = np.count_nonzero(outlier_probability(q, flow) > 0) * dt
    dark = np.count_nonzero(q < flow.fail_below_quality) * dt
    assert glossy > 5.0
    assert dark > 1.0
    assert np.count_nonzero(q == flow.floor_quality) * dt > 0.6 * truth.t_s[-1]
