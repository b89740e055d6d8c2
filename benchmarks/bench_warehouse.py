"""Scale benchmark on a generated warehouse (run: ``python benchmarks/bench_warehouse.py``).

Geometry (docs/warehouse.md): a 120 m × 60 m hall, 10 reach-truck aisles (3.05 m), bays of
2.3 m cut into 3 pallet boxes each (``--granularity pallet``: 10,000+ faces), racks 10 m high,
32 anchors on an 8 × 4 grid above the aisles at 8 m, max range 30 m. Tags at 1.5 m on the aisle
centre lines and the dock zone, on a 0.5 m spacing along x.

Prints the face count, the time to generate and validate the scenario and to build the grid
tracer's index and per-anchor tables (both cached afterwards), and the link tracer's links/s (best
of the repeats, JIT warm-up excluded; wall time and this process's CPU time, which is the one-core
figure on a shared machine) for the brute-force tracer — every link visits every prism and face —
and the grid tracer of ``forktrack.scene.grid_tracer`` (docs/tracer-grid.md), with the link-class
mix and whether every ``LinkTrace`` field is identical.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from forktrack.buildings.warehouse import WarehouseSpec, generate_layout
from forktrack.commands.warehouse import write_warehouse
from forktrack.scenario import load_scenario
from forktrack.scene import LinkTrace, trace_links
from forktrack.scene.grid_tracer import bins_for, clear_cache, trace_index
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


def timed(fn, tags: np.ndarray, repeats: int):
    """(result, best wall time [s], best CPU time of this process [s]) over ``repeats`` calls."""
    fn(tags[:10])  # JIT warm-up (numba cache) and the per-anchor tables
    wall = cpu = np.inf
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn(tags)
        wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return out, wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step", type=float, default=0.5, help="tag spacing along the aisles [m]")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--brute-repeats", type=int, default=1, help="repeats of the (slow) brute-force tracer")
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
          f"(generated and validated in {t_gen:.1f} s); load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    n = tags.shape[0] * anchors.shape[0]
    trace_index(scene)  # compile
    clear_cache()
    t0 = time.perf_counter()
    index = trace_index(scene)
    t_index = time.perf_counter() - t0
    t0 = time.perf_counter()
    bins_for(scene, anchors, 30.0)
    t_bins = time.perf_counter() - t0
    g = index.grid
    print(f"index: {g.nx} x {g.ny} cells of {g.cell_m:g} m, {index.planes.offset.shape[0]} mirror planes, "
          f"built in {t_index:.3f} s; per-anchor tables in {t_bins:.3f} s (once per anchor set)")  # fmt: skip
    results = {}
    tracers = {
        "brute-force": (lambda t: trace_links(scene, t, anchors, max_range_m=30.0, tracer="brute_force"),
                        args.brute_repeats),
        "grid": (lambda t: trace_links(scene, t, anchors, max_range_m=30.0, tracer="grid"), args.repeats),
    }  # fmt: skip
    for label, (fn, repeats) in tracers.items():
        tr, wall, cpu = timed(fn, tags, repeats)
        results[label] = tr
        mix = ", ".join(f"{c} {f:.1%}" for c, f in zip(LINK_CLASS_NAMES, tr.class_counts() / n, strict=True))
        print(f"{label} tracer: {n} links in {wall:.3f} s wall = {n / wall:,.0f} links/s; CPU {cpu:.3f} s = "
              f"{n / cpu:,.0f} links/s (one core); {mix}")  # fmt: skip
    a, b = results["brute-force"], results["grid"]
    same = all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)
        for f in LinkTrace.__dataclass_fields__
    )
    print(f"grid output identical to brute force (every LinkTrace field): {same}; "
          f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
