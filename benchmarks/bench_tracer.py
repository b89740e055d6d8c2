"""Throughput benchmark of the UWB link tracer on one core (run: ``python benchmarks/bench_tracer.py``).

By default the geometry is the built-in ``scenario-a`` (``--scenario NAME`` for another built-in or
a scenario file): its walls, racks and anchors, tags at the tag height on a floor grid over the
building and, separately, at the UWB cycles of its route. ``--synthetic`` uses the geometry below.

Synthetic geometry (metres, world frame, z up): a 20 m × 20 m building with 4 outer walls 0.2 m thick and
3 m high, 5 interior walls (three 0.1 m partitions, two 0.3 m walls), three racks (one rotated),
6 anchors at z 2.5–2.9 m near the corners and mid-walls, tags at z 1.5 m on a regular floor grid.
Prints links/s (best of several repeats, JIT warm-up excluded), the link-class mix and the mix of
path kinds. The kernel is single-threaded (plain ``@njit``, no ``prange``), so the figure is one
core's. ``--max-bounces 2`` and ``--diffraction`` time the search beyond one bounce
(:mod:`forktrack.scene.paths`, ``--path-rule first`` for the first-arriving path); ``--compare``
times order 1, order 2 + diffraction (strongest path) and order 2 + diffraction (first path) side by
side. The route mix is scenario A's link-time fractions (UWB cycles are evenly spaced in time).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from forktrack.scene import PathKind, build_scene, trace_links
from forktrack.streams import LINK_CLASS_NAMES

WALLS = [
    # outer walls, centre lines on the 20 m square, extended by t/2 so the corners close
    (-0.1, 0.0, 20.1, 0.0, 0.2, 3.0),
    (20.0, -0.1, 20.0, 20.1, 0.2, 3.0),
    (20.1, 20.0, -0.1, 20.0, 0.2, 3.0),
    (0.0, 20.1, 0.0, -0.1, 0.2, 3.0),
    # interior: partitions 0.1 m, walls 0.3 m (with door gaps)
    (8.0, 0.1, 8.0, 12.0, 0.1, 3.0),
    (0.1, 14.0, 6.0, 14.0, 0.1, 3.0),
    (4.0, 14.0, 4.0, 19.9, 0.1, 3.0),
    (12.0, 10.0, 19.9, 10.0, 0.3, 3.0),
    (14.0, 13.0, 14.0, 19.9, 0.3, 3.0),
]
BOXES = [
    # racks (cx, cy, size_x, size_y, yaw, height)
    (15.0, 3.5, 6.0, 1.2, 0.0, 2.5),
    (15.0, 6.5, 6.0, 1.2, 0.0, 2.5),
    (4.0, 6.0, 3.0, 1.0, 0.5, 2.0),
]
ANCHORS = np.array(
    [
        [0.5, 0.5, 2.8],
        [19.5, 0.5, 2.6],
        [19.5, 19.5, 2.9],
        [0.5, 19.5, 2.5],
        [10.0, 0.5, 2.7],
        [10.0, 19.5, 2.7],
    ]
)


def tag_grid(step_m: float, z_m: float = 1.5, bounds=(0.0, 0.0, 20.0, 20.0)) -> np.ndarray:
    """(N, 3) tag positions on a square grid over the floor [m]."""
    xmin, ymin, xmax, ymax = bounds
    gx = np.arange(xmin + 0.5 * step_m, xmax, step_m)
    gy = np.arange(ymin + 0.5 * step_m, ymax, step_m)
    x, y = np.meshgrid(gx, gy, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z_m)])


def scenario_geometry(name: str, step_m: float):
    """Scene, anchors (M, 3), floor-grid tags and route tags (UWB cycles) of a scenario."""
    from forktrack.scenario import load_scenario
    from forktrack.simulation import anchors_of, effective_profile, nominal_truth, scene_of, trace_route

    loaded = load_scenario(name)
    scn = loaded.scenario
    grid = tag_grid(step_m, scn.vehicle.tag_height_m, scn.building.bounds)
    _, route_tags, _ = trace_route(scn, nominal_truth(loaded), effective_profile(scn))
    return scene_of(scn), anchors_of(scn).positions(), grid, route_tags


def time_trace(scene, tags, anchors, opts: dict, repeat: int, label: str) -> None:
    trace_links(scene, tags[:10], anchors, **opts)  # JIT warm-up of this option set
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        trace = trace_links(scene, tags, anchors, **opts)
        best = min(best, time.perf_counter() - t0)
    n_links = trace.link_class.size
    counts = trace.class_counts()
    mix = ", ".join(f"{name} {c / n_links:.1%}" for name, c in zip(LINK_CLASS_NAMES, counts, strict=True))
    kinds = ", ".join(
        f"{k.name.lower()} {c / n_links:.1%}" for k, c in zip(PathKind, trace.kind_counts(), strict=True)
    )
    order = f"max_bounces {opts['max_bounces']}, diffraction {opts['diffraction']}, {opts['path_rule']}"
    print(f"{label} ({order}): {n_links} links ({tags.shape[0]} tag positions x {anchors.shape[0]} anchors)")
    print(f"  best of {repeat}: {best:.3f} s -> {n_links / best:,.0f} links/s (one thread); mix: {mix}")
    print(f"  path kinds: {kinds}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--step", type=float, default=0.04, help="tag grid step [m] (default 0.04)")
    parser.add_argument("--max-range", type=float, default=14.0, help="max_range_m (default 14)")
    parser.add_argument("--repeat", type=int, default=3, help="timed repeats (best is reported)")
    parser.add_argument("--scenario", default="scenario-a", help="built-in name or scenario file")
    parser.add_argument("--synthetic", action="store_true", help="use the synthetic 20 m hall instead")
    parser.add_argument("--max-bounces", type=int, default=1, choices=(1, 2), help="specular order")
    parser.add_argument("--diffraction", action="store_true", help="search paths around vertical edges")
    parser.add_argument("--path-rule", default="strongest", choices=("strongest", "first"))
    parser.add_argument("--compare", action="store_true", help="order 1, then order 2 + diffraction")
    args = parser.parse_args()
    settings = [(args.max_bounces, args.diffraction, args.path_rule)]
    if args.compare:
        settings = [(1, False, "strongest"), (2, True, "strongest"), (2, True, "first")]

    if args.synthetic:
        scene, anchors, tags, route_tags = build_scene(WALLS, BOXES), ANCHORS, tag_grid(args.step), None
        label = "synthetic hall"
    else:
        scene, anchors, tags, route_tags = scenario_geometry(args.scenario, args.step)
        label = args.scenario
    t0 = time.perf_counter()
    trace_links(scene, tags[:10], anchors, max_range_m=args.max_range)
    print(f"JIT warm-up (compile or cache load): {time.perf_counter() - t0:.2f} s")
    print(f"scene {label}: {scene.n_walls} walls, {scene.n_boxes} boxes, {scene.n_faces} faces")
    for max_bounces, diffraction, rule in settings:
        opts = {"max_range_m": args.max_range, "max_bounces": max_bounces, "diffraction": diffraction,
                "path_rule": rule}  # fmt: skip
        time_trace(scene, tags, anchors, opts, args.repeat, "floor grid")
        if route_tags is not None:
            reps = max(1, 1_000_000 // (route_tags.shape[0] * anchors.shape[0]))
            tiled = np.tile(route_tags, (reps, 1))
            time_trace(scene, tiled, anchors, opts, args.repeat, f"route cycles x {reps}")


if __name__ == "__main__":
    main()
