"""``forktrack simulate``: one replay of a scenario written as a run directory.

A run directory holds ``truth.csv``, ``ranges.csv``, ``imu.csv``, ``flow.csv``, ``odom.csv``, ``anchors.csv``,
``meta.json`` (what the locator needs to know about the vehicle and the channel profile) and the
scene picture ``scene.png`` / ``scene.svg``. Every file is written atomically. With ``bag``, the
same run also goes to a ROS 1 bag or a ROS 2 MCAP file on the paper's topics (docs/ros.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..channel import get_profile
from ..io.atomic import atomic_write_text
from ..io.csv_logs import write_anchors_csv, write_stream_csv
from ..io.run_dir import RUN_FORMAT, RUN_FORMAT_VERSION
from ..report import plot_scene
from ..report.floorplan import floorplan_of
from ..scenario import LoadedScenario, load_scenario
from ..simulation import SimulatedRun, simulate_run


def run_meta(loaded: LoadedScenario, run: SimulatedRun, seed: int) -> dict:
    """The run's metadata: vehicle geometry, rates and the profile that simulated the ranges."""
    scn = loaded.scenario
    v = scn.vehicle
    return {
        "format": RUN_FORMAT,
        "version": RUN_FORMAT_VERSION,
        "forktrack": __version__,
        "scenario": scn.name,
        "seed": seed,
        "profile": run.profile.name,
        "tag_id": scn.sensors.uwb.tag_id,
        "tag_z_m": v.tag_height_m,
        "tag_lever_arm_m": list(v.tag_lever_arm_m),
        "flow_lever_arm_m": list(v.flow_lever_arm_m),
        "flow_height_m": v.flow_height_m,
        "imu_lever_arm_m": list(v.imu_lever_arm_m),
        "rates_hz": {
            "step": scn.simulation.step_hz,
            "uwb": scn.sensors.uwb.rate_hz,
            "imu": scn.sensors.imu.rate_hz,
            "flow": scn.sensors.flow.rate_hz,
        },
        "duration_s": float(run.truth.t_s[-1]),
        "counts": {
            "ranges": len(run.ranges),
            "imu": len(run.imu),
            "flow": len(run.flow),
            "odom": len(run.odom),
        },
    }


def write_scene_picture(loaded: LoadedScenario, run: SimulatedRun, path: Path) -> None:
    truth = run.truth
    plot_scene(
        floorplan_of(loaded.scenario),
        np.column_stack([truth.x_m, truth.y_m]),
        run.cycle_tag_xyz[:, :2],
        run.links.link_class,
        run.anchors.positions()[:, :2],
        path,
        f"{loaded.name}: anchor link states along the route",
        anchor_ids=run.anchors.anchor_id.tolist(),
    )


def bag_content(loaded: LoadedScenario, run: SimulatedRun, seed: int):
    """The run as ROS messages: every stream, the per-cycle anchor link states, truth, meta and the
    building (walls, racks, floor zones as latched cube markers)."""
    from ..io.ros_building import building_cubes
    from ..io.rosbag_write import BagContent, truth_track

    return BagContent(
        anchors=run.anchors, tag_id=loaded.scenario.sensors.uwb.tag_id, ranges=run.ranges, imu=run.imu,
        flow=run.flow, odom=run.odom, truth=truth_track(run.truth), link_t_s=run.cycle_t_s,
        link_class=run.links.link_class, meta=run_meta(loaded, run, seed),
        building=building_cubes(loaded.scenario),
    )  # fmt: skip


def simulate_to_dir(
    scenario: str,
    out: Path,
    *,
    seed: int,
    profile: str | None = None,
    bag: Path | None = None,
    bag_format: str | None = None,
) -> list[Path]:
    """Simulate one run and write it to ``out`` (and to ``bag`` if given); returns the files written."""
    if bag is not None:
        from ..io.rosbag_write import bag_version

        bag_version(bag, bag_format)  # fail on a bad bag name before simulating
    loaded = load_scenario(scenario)
    prof = get_profile(profile) if profile is not None else None
    run = simulate_run(loaded, seed, profile=prof)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    streams = (
        ("truth", run.truth),
        ("ranges", run.ranges),
        ("imu", run.imu),
        ("flow", run.flow),
        ("odom", run.odom),
    )
    for name, stream in streams:
        write_stream_csv(stream, out / f"{name}.csv")
        written.append(out / f"{name}.csv")
    write_anchors_csv(run.anchors, out / "anchors.csv")
    written.append(out / "anchors.csv")
    atomic_write_text(out / "meta.json", json.dumps(run_meta(loaded, run, seed), indent=2) + "\n")
    written.append(out / "meta.json")
    write_scene_picture(loaded, run, out / "scene")
    written += [out / "scene.png", out / "scene.svg"]
    if bag is not None:
        from ..io.rosbag_write import write_bag

        write_bag(bag, bag_content(loaded, run, seed), fmt=bag_format)
        written.append(bag)
    return written
