"""Planner speed on a large synthetic hall (issue 12 targets).

The hall: 100 m x 60 m, 4 outer walls (0.3 m, 10 m high), 7 rows of 10 racks (8 m x 1.2 m,
6 m high) and one 0.6 m pillar: 75 prisms = 300 wall/rack faces; 24 anchors on a 6 x 4 grid at
8 m; UWB max range 30 m (the gtec-2020 curves hold their last value beyond 14 m). A 0.25 m grid
is 400 x 240 = 96,000 cells, 2.3 M links.

    uv run python benchmarks/bench_planner.py            # plan maps (target <= 5 s, one core)
    uv run python benchmarks/bench_planner.py --place    # also `place --anchors 24` (target <= 2 min)
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # one core

import numpy as np
import yaml

from forktrack.scenario import load_scenario
from forktrack.simulation import anchors_of


def hall_dict() -> dict:
    walls = [
        {"start": [0.0, 0.0], "end": [100.0, 0.0]},
        {"start": [100.0, 0.0], "end": [100.0, 60.0]},
        {"start": [100.0, 60.0], "end": [0.0, 60.0]},
        {"start": [0.0, 60.0], "end": [0.0, 0.0]},
    ]
    walls = [w | {"thickness_m": 0.3, "height_m": 10.0} for w in walls]
    racks = [
        {
            "name": f"rack-{r}-{c}",
            "center": [7.0 + 9.5 * c, 8.0 + 7.0 * r],
            "size": [8.0, 1.2],
            "height_m": 6.0,
        }
        for r in range(7)
        for c in range(10)
    ]
    racks.append({"name": "pillar", "center": [50.0, 57.0], "size": [0.6, 0.6], "height_m": 10.0})
    anchors = [
        {"id": 1 + i + 6 * j, "x": 100.0 * (i + 0.5) / 6, "y": 60.0 * (j + 0.5) / 4, "z": 8.0}
        for j in range(4)
        for i in range(6)
    ]
    return {
        "name": "bench-hall",
        "description": "synthetic 100 m x 60 m hall, 300 wall/rack faces, 24 anchors",
        "building": {"walls": walls, "obstacles": racks},
        "anchors": anchors,
        "vehicle": {"start": {"x": 5.0, "y": 4.5, "yaw_deg": 0.0}},
        "sensors": {"uwb": {"max_range_m": 30.0}},
        "route": {"commands": ["move 1.5 0.0 40", "stop 1"]},
    }


def write_hall(directory: Path) -> Path:
    path = directory / "bench-hall.yaml"
    path.write_text(yaml.safe_dump(hall_dict(), sort_keys=False))
    return path


def bench_plan(path: Path, repeats: int = 3) -> None:
    from forktrack.planning.site import evaluate_layout, site_of

    scn = load_scenario(path, check_route=False).scenario
    site = site_of(scn)
    anchors = anchors_of(scn).positions()
    evaluate_layout(site, anchors, 2.0)  # warm numba's cache
    times, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        lm = evaluate_layout(site, anchors, 0.25)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    n = lm.cells.n_los.shape[0]
    ny, nx = lm.grid.shape
    print(
        f"hall: {site.scene.n_faces} faces, {anchors.shape[0]} anchors, {ny} x {nx} cells ({n} free), "
        f"{n * anchors.shape[0] / 1e6:.2f} M links"
    )
    print(
        f"plan maps at 0.25 m: best {min(times):.2f} s wall, median {np.median(times):.2f} s; "
        f"CPU {min(cpu):.2f} s (target <= 5 s)"
    )
    t0 = time.perf_counter()
    from forktrack.commands.plan import plan_to_dir

    with tempfile.TemporaryDirectory() as tmp:
        plan_to_dir(str(path), Path(tmp), cell_m=0.25, route_runs=0)
    print(
        "forktrack plan end to end (maps + npz + 10 figures, no route campaign): "
        f"{time.perf_counter() - t0:.2f} s"
    )


def bench_place(path: Path) -> None:
    from forktrack.commands.place import place_to_file

    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        place_to_file(
            str(path),
            Path(tmp) / "placed.yaml",
            anchors=24,
            mount="walls",
            area="floor",
            cell_m=1.0,
            validate_runs=2,
            select_runs=2,
        )
        print(
            "place --anchors 24 --mount walls --area floor --cell 1 --validate-runs 2 --select-runs 2 "
            f"on the hall: {time.perf_counter() - t0:.1f} s wall, {time.process_time() - c0:.1f} s CPU "
            "(target <= 120 s)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--place", action="store_true", help="also time `place --anchors 24`")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = write_hall(Path(tmp))
        bench_plan(path)
        if args.place:
            bench_place(path)


if __name__ == "__main__":
    main()
