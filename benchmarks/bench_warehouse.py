"""Scale benchmark on a generated warehouse (run: ``python benchmarks/bench_warehouse.py``).

Geometry (docs/warehouse.md): a 120 m × 60 m hall, 10 reach-truck aisles (3.05 m), bays of
2.3 m cut into 3 pallet boxes each (``--granularity pallet``: 10,000+ faces), racks 10 m high,
32 anchors on an 8 × 4 grid above the aisles at 8 m, max range 30 m. Tags at 1.5 m on the aisle
centre lines and the dock zone, on a 0.5 m spacing along x.

Prints the face count, the time to generate and validate the scenario, and the link tracer's
links/s on one core (best of the repeats, JIT warm-up excluded) for the brute-force tracer of
``forktrack.scene`` — every link visits every prism — and for the uniform-grid tracer of
``forktrack.scene.grid`` (same output, checked here), with the link-class mix.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from forktrack.buildings.warehouse import WarehouseSpec, generate_layout
from forktrack.commands.warehouse import write_warehouse
from forktrack.scenario import load_scenario
from forktrack.scene import trace_links
from forktrack.scene.grid import build_grid, trace_links_grid
from forktrack.simulation import anchors_of, scene_of
from forktrack.streams import LINK_CLASS_NAMES

SPEC = {"bay_width_m": 2.3, "granularity": "pallet"}
ANCHORS = {"placement": "grid", "grid": (8, 4), "height_m": 8.0}


def aisle_tags(spec: WarehouseSpec, step_m: float) -> np.ndarray:
    lay = generate_layout(spec)
    xs = np.arange(lay.floor[0] + 1.0, lay.floor[2] - 1.0, step_m)
    ys = np.array(lay.aisle_y)
    x, y = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 1.5)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=0.5, help="tag spacing along the aisles [m]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cell", type=float, default=2.0, help="grid cell [m]")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "w.yaml"
        t0 = time.perf_counter()
        info = write_warehouse(path, SPEC, ANCHORS, {"trucks": 1}, max_range_m=30.0, name="bench-warehouse")
        t_gen = time.perf_counter() - t0
        scn = load_scenario(path, check_route=False).scenario
    scene = scene_of(scn)
    anchors = anchors_of(scn).positions()
    tags = aisle_tags(WarehouseSpec(**SPEC), args.step)
    print(f"warehouse: {info['racks']} rack boxes, {info['faces']} faces, {len(anchors)} anchors "
          f"(generated and validated in {t_gen:.1f} s)")  # fmt: skip
    n = tags.shape[0] * anchors.shape[0]
    t0 = time.perf_counter()
    grid = build_grid(scene, args.cell)
    print(f"grid: {grid.nx} x {grid.ny} cells of {args.cell:g} m built in {time.perf_counter() - t0:.3f} s")
    results = {}
    tracers = {
        "brute-force": lambda t: trace_links(scene, t, anchors, max_range_m=30.0),
        "grid": lambda t: trace_links_grid(scene, t, anchors, max_range_m=30.0, grid=grid),
    }
    for label, fn in tracers.items():
        fn(tags[:10])  # JIT warm-up
        best = np.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            results[label] = fn(tags)
            best = min(best, time.perf_counter() - t0)
        tr = results[label]
        mix = ", ".join(f"{c} {f:.1%}" for c, f in zip(LINK_CLASS_NAMES, tr.class_counts() / n, strict=True))
        print(f"{label} tracer: {n} links in {best:.2f} s = {n / best:,.0f} links/s (one core); {mix}")
    a, b = results["brute-force"], results["grid"]
    same = np.array_equal(a.link_class, b.link_class) and np.array_equal(a.path_m, b.path_m, equal_nan=True)
    print(f"grid output identical to brute force: {same}")


if __name__ == "__main__":
    main()
