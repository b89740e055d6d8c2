"""One simulated run: scenario → route replay → truth → link tracer + sensors → streams.

Seed tree (docs/conventions.md): a run's ``SeedSequence`` is spawned into six children, in this
order, for actuation noise, UWB, IMU, flow, the UWB first-path power (issue 6) and odometry
(issue 9), each added last;
adding a consumer at the end never changes the draws of the others, and the same seed gives the
same streams bit for bit.

Tag position (world) at a cycle: p_tag = p + R(θ)ᵀ·l_tag with the body-frame lever arm l_tag, at
height z̄ = ``vehicle.tag_height_m`` (the paper's 1.5 m pole).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .anchor_ids import as_id_array
from .channel import ChannelProfile, get_profile
from .errors import RouteError
from .geometry import body_to_world
from .scenario import LoadedScenario, Scenario
from .scene import LinkTrace, Scene, build_scene, trace_links
from .sensors import ImuBias, sample_indices, simulate_flow, simulate_imu, simulate_ranges
from .sensors.odom import simulate_odom
from .sensors.uwb import simulate_first_path
from .streams import Anchors, FlowStream, ImuStream, OdomStream, RangeStream, Truth
from .vehicle import Actuation, CommandLog, Limits, compile_route, read_command_log, simulate_truth

#: order of the children spawned from a run's SeedSequence
#: per-sensor seed children, spawned in this order (new ones go at the end: earlier streams unchanged);
#: ``uwb_link`` draws the per-link field of a two-level channel profile (``link_offsets``)
SEED_CHILDREN = ("actuation", "uwb", "imu", "flow", "uwb_fp", "odom", "uwb_link")


@dataclass(frozen=True)
class SimulatedRun:
    """Everything one replay produces: truth, the streams the locator sees, and the link truth."""

    truth: Truth
    anchors: Anchors
    ranges: RangeStream
    imu: ImuStream
    flow: FlowStream
    cycle_t_s: np.ndarray  #: (N,) UWB cycle stamps [s]
    cycle_tag_xyz: np.ndarray  #: (N, 3) true tag positions at the cycles [m]
    links: LinkTrace  #: (N, M) tracer output at the cycles
    profile: ChannelProfile
    #: (len(ranges),) first-path power [dBm] per range row (the NLOS classifier's feature; not a
    #: RangeStream column because the CSV / ROS formats fix those): simulate_first_path
    fp_dbm: np.ndarray | None = None
    #: the IMU's drawn biases and yaw error of this run (truth; for diagnostics and filter tests)
    imu_bias: ImuBias | None = None
    odom: OdomStream | None = None  #: wheel odometry (sensors/odom.py)


def scene_of(scn: Scenario) -> Scene:
    """The tracer's scene (walls and box obstacles as prisms) of a scenario."""
    walls = [(*w.start, *w.end, w.thickness_m, w.height_m) for w in scn.building.walls]
    boxes = [(*o.center, *o.size, float(np.deg2rad(o.yaw_deg)), o.height_m) for o in scn.building.obstacles]
    return build_scene(walls, boxes)


def anchors_of(scn: Scenario) -> Anchors:
    return Anchors(
        anchor_id=as_id_array([a.id for a in scn.anchors]),
        x_m=np.array([a.x for a in scn.anchors], dtype=float),
        y_m=np.array([a.y for a in scn.anchors], dtype=float),
        z_m=np.array([a.z for a in scn.anchors], dtype=float),
    )


def limits_of(scn: Scenario) -> Limits:
    lim = scn.vehicle.limits
    return Limits(
        max_speed_mps=lim.max_speed_mps,
        max_accel_mps2=lim.max_accel_mps2,
        max_yaw_rate_radps=lim.max_yaw_rate_radps,
        max_yaw_accel_radps2=lim.max_yaw_accel_radps2,
    )


def start_of(scn: Scenario) -> tuple[float, float, float]:
    s = scn.vehicle.start
    return (s.x, s.y, float(np.deg2rad(s.yaw_deg)))


_LOG_CACHE: dict[tuple[str, str], CommandLog] = {}


def command_log(loaded: LoadedScenario) -> CommandLog:
    """The route as a command log: compiled from the DSL, or read from the teleop log file.

    Compiling a DSL route runs a closed-loop replay (``moveto``), so the result is memoised per
    scenario content; a campaign compiles each route once."""
    key = (str(loaded.path), loaded.scenario.model_dump_json())
    log = _LOG_CACHE.get(key)
    if log is None:
        scn = loaded.scenario
        route = scn.route
        if route.log is not None:
            log = read_command_log(loaded.resolve(route.log))
        else:
            log = compile_route(
                route.commands,
                start_of(scn),
                limits_of(scn),
                command_hz=route.command_hz,
                source=str(loaded.path),
                step_hz=scn.simulation.step_hz,
            )
        if len(_LOG_CACHE) > 64:
            _LOG_CACHE.clear()
        _LOG_CACHE[key] = log
    return log


def on_step_grid(truth: Truth, step_hz: float) -> Truth:
    """Drop a final sample that is off the step grid (a route whose duration is not a whole
    number of steps ends with a shorter step); sensors sample rows i at t = i / step_hz."""
    n = len(truth)
    if n >= 2 and abs(truth.t_s[-1] - (n - 1) / step_hz) > 1e-6 / step_hz:
        return truth.select(np.arange(n - 1))
    return truth


def nominal_truth(loaded: LoadedScenario) -> Truth:
    """The noise-free replay of the route (what the route author drew)."""
    scn = loaded.scenario
    step = scn.simulation.step_hz
    return on_step_grid(
        simulate_truth(command_log(loaded), start_of(scn), limits_of(scn), step_hz=step), step
    )


def check_route_inside(loaded: LoadedScenario) -> None:
    """Raise RouteError if the noise-free route leaves the building or drives through a wall or an
    obstacle (the vehicle centre inside a wall prism, or closer than the footprint radius to the
    building's outline)."""
    scn = loaded.scenario
    truth = nominal_truth(loaded)
    xmin, ymin, xmax, ymax = scn.building.bounds
    r = scn.vehicle.footprint_radius_m
    outside = (
        (truth.x_m < xmin + r) | (truth.x_m > xmax - r) | (truth.y_m < ymin + r) | (truth.y_m > ymax - r)
    )
    if outside.any():
        k = int(np.argmax(outside))
        raise RouteError(
            f"leaves the building at t={truth.t_s[k]:.2f} s, position ({truth.x_m[k]:.2f}, "
            f"{truth.y_m[k]:.2f}) m (building [{xmin}, {xmax}] x [{ymin}, {ymax}] m, "
            f"footprint radius {r} m)",
            file=loaded.path,
            field="route",
        )
    hit = _first_inside_prism(scn, truth.x_m, truth.y_m)
    if hit is not None:
        k, what = hit
        raise RouteError(
            f"drives through {what} at t={truth.t_s[k]:.2f} s, position ({truth.x_m[k]:.2f}, "
            f"{truth.y_m[k]:.2f}) m",
            file=loaded.path,
            field="route",
        )


def _first_inside_prism(scn: Scenario, x: np.ndarray, y: np.ndarray) -> tuple[int, str] | None:
    """First sample whose point lies inside a wall rectangle or an obstacle box (2-D)."""
    shapes = []
    for i, w in enumerate(scn.building.walls):
        (x0, y0), (x1, y1) = w.start, w.end
        length = float(np.hypot(x1 - x0, y1 - y0))
        yaw = float(np.arctan2(y1 - y0, x1 - x0))
        shapes.append(((x0 + x1) / 2, (y0 + y1) / 2, length / 2, w.thickness_m / 2, yaw, f"walls[{i}]"))
    for i, o in enumerate(scn.building.obstacles):
        label = f"obstacles[{i}]" + (f" ({o.name})" if o.name else "")
        shapes.append((*o.center, o.size[0] / 2, o.size[1] / 2, float(np.deg2rad(o.yaw_deg)), label))
    first: tuple[int, str] | None = None
    for cx, cy, hx, hy, yaw, label in shapes:
        c, s = np.cos(yaw), np.sin(yaw)
        u = c * (x - cx) + s * (y - cy)
        v = -s * (x - cx) + c * (y - cy)
        inside = (np.abs(u) < hx) & (np.abs(v) < hy)
        if inside.any():
            k = int(np.argmax(inside))
            if first is None or k < first[0]:
                first = (k, label)
    return first


def actuation_of(scn: Scenario) -> Actuation:
    a = scn.route.actuation
    return Actuation(
        speed_scale_sigma=a.speed_scale_sigma,
        yaw_rate_scale_sigma=a.yaw_rate_scale_sigma,
        speed_noise_sigma_mps=a.speed_noise_sigma_mps,
        yaw_rate_noise_sigma_radps=a.yaw_rate_noise_sigma_radps,
    )


def tag_positions(scn: Scenario, truth: Truth, rows: np.ndarray) -> np.ndarray:
    """(N, 3) world tag positions at the truth rows ``rows``: p + R(θ)ᵀ l_tag, z = tag height."""
    lx, ly = scn.vehicle.tag_lever_arm_m
    th = truth.yaw_rad[rows]
    dx, dy = body_to_world(np.full(th.shape, lx), np.full(th.shape, ly), th)
    z = np.full(th.shape, scn.vehicle.tag_height_m)
    return np.column_stack([truth.x_m[rows] + dx, truth.y_m[rows] + dy, z])


def effective_profile(scn: Scenario, profile: ChannelProfile | None = None) -> ChannelProfile:
    """The scenario's channel profile (or ``profile``), with ``sensors.uwb.max_range_m`` applied."""
    if profile is None:
        profile = get_profile(scn.sensors.uwb.profile)
    override = scn.sensors.uwb.max_range_m
    if override is not None and override != profile.max_range_m:
        profile = dataclasses.replace(profile, max_range_m=override)
    return profile


def link_rows(scn: Scenario, n_truth: int, cycle_rows: np.ndarray) -> np.ndarray:
    """(N, M) truth row of each link: the cycle row for the simultaneous schedule; for round robin
    cycle row + j·(slot steps) for anchor j (clipped to the last truth row)."""
    m = len(scn.anchors)
    k = scn.sensors.uwb.slot_steps(scn.simulation.step_hz, m)
    rows = cycle_rows[:, None] + k * np.arange(m)[None, :]
    return np.minimum(rows, n_truth - 1)


def trace_route(
    scn: Scenario, truth: Truth, profile: ChannelProfile
) -> tuple[np.ndarray, np.ndarray, LinkTrace]:
    """Link states at every UWB cycle of a truth trajectory: (cycle rows, tag xyz, LinkTrace).
    ``profile`` must be the effective one (:func:`effective_profile`). For the round-robin
    schedule, link (n, j) is traced from the tag's position at its own slot (:func:`link_rows`)."""
    uwb = scn.sensors.uwb
    rows = sample_indices(len(truth), scn.simulation.step_hz, uwb.rate_hz)
    tag_xyz = tag_positions(scn, truth, rows)
    kw = {"soft_max_thickness_m": uwb.nlos_soft_max_thickness_m, "max_range_m": profile.max_range_m,
          **scn.scene.trace_kwargs()}  # fmt: skip
    anchors = anchors_of(scn).positions()
    if uwb.schedule == "simultaneous":
        return rows, tag_xyz, trace_links(scene_of(scn), tag_xyz, anchors, **kw)
    per_link = link_rows(scn, len(truth), rows)
    scene = scene_of(scn)
    parts = [
        trace_links(scene, tag_positions(scn, truth, per_link[:, j]), anchors[j : j + 1], **kw)
        for j in range(anchors.shape[0])
    ]
    cat = {f: np.concatenate([getattr(p, f) for p in parts], axis=1) for f in LinkTrace.__dataclass_fields__}
    return rows, tag_xyz, LinkTrace(**cat)


def link_offset_inputs(
    scn: Scenario, truth: Truth, rows: np.ndarray, tag_xyz: np.ndarray, links: LinkTrace,
    profile: ChannelProfile, rng: np.random.Generator,
) -> dict[str, np.ndarray]:  # fmt: skip
    """``link_z`` and ``loss_db`` for :func:`simulate_ranges` when ``profile`` has a two-level
    ``link_offsets`` block (else {}): the per-anchor :class:`LinkField` drawn from ``rng``, at the
    tag position of every link (its own slot's position for round robin)."""
    model = getattr(profile, "link_offsets", None)
    if model is None:
        return {}
    from .sensors.link_field import LinkField

    field = LinkField(rng, len(scn.anchors), model.correlation_m)
    if scn.sensors.uwb.schedule == "simultaneous":
        xy = tag_xyz[:, :2]
    else:
        per_link = link_rows(scn, len(truth), rows)
        cols = range(per_link.shape[1])
        xy = np.stack([tag_positions(scn, truth, per_link[:, j])[:, :2] for j in cols], axis=1)
    return {"link_z": field.at(xy), "loss_db": links.loss_db}


def _fp_curve():
    from .nlos.fpcurve import default_fp_curve

    return default_fp_curve()


def simulate_run(
    loaded: LoadedScenario, seed: int | np.random.SeedSequence, *, profile: ChannelProfile | None = None
) -> SimulatedRun:
    """Replay the route once with fresh actuation and sensor noise drawn from ``seed``."""
    scn = loaded.scenario
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    rng = dict(
        zip(SEED_CHILDREN, (np.random.default_rng(c) for c in ss.spawn(len(SEED_CHILDREN))), strict=True)
    )
    profile = effective_profile(scn, profile)
    step = scn.simulation.step_hz
    truth = simulate_truth(
        command_log(loaded),
        start_of(scn),
        limits_of(scn),
        step_hz=step,
        actuation=actuation_of(scn),
        rng=rng["actuation"],
    )
    truth = on_step_grid(truth, step)
    rows, tag_xyz, links = trace_route(scn, truth, profile)
    anchors = anchors_of(scn)
    round_robin = scn.sensors.uwb.schedule == "round_robin"
    t_link = truth.t_s[link_rows(scn, len(truth), rows)] if round_robin else None
    ranges = simulate_ranges(
        truth.t_s[rows],
        anchors.anchor_id,
        links.link_class,
        links.path_m,
        profile,
        rng["uwb"],
        t_link_s=t_link,
        **link_offset_inputs(scn, truth, rows, tag_xyz, links, profile, rng["uwb_link"]),
    )
    fp_dbm = simulate_first_path(
        ranges, anchors.anchor_id, rows.shape[0], _fp_curve(), rng["uwb_fp"], profile=profile,
        links_per_seq=len(anchors) if round_robin else 1,
    )  # fmt: skip
    imu, imu_bias = simulate_imu(
        truth, scn.sensors.imu, scn.vehicle.imu_lever_arm_m, rng["imu"], step_hz=step
    )
    flow = simulate_flow(
        truth,
        scn.sensors.flow,
        scn.vehicle.flow_lever_arm_m,
        scn.vehicle.flow_height_m,
        rng["flow"],
        step_hz=step,
    )
    odom = simulate_odom(truth, scn.sensors.odom, rng["odom"], step_hz=step)
    return SimulatedRun(
        truth=truth,
        anchors=anchors,
        ranges=ranges,
        imu=imu,
        flow=flow,
        cycle_t_s=truth.t_s[rows],
        cycle_tag_xyz=tag_xyz,
        links=links,
        profile=profile,
        fp_dbm=fp_dbm,
        imu_bias=imu_bias,
        odom=odom,
    )
