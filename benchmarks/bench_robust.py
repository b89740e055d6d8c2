"""Robust UWB strategies (docs/nlos.md): locator speed per strategy, and the campaign tables.

Speed: the synthetic circle problem of ``bench_locator.py`` (4 anchors, 10 Hz, σ 0.05 m) with
every robust strategy, updates/s after a warm-up, one core. Campaign: scenario-a and scenario-b,
the paper's three configurations and their robust variants on the same streams; per configuration
the MAE and, for robust ones, the fraction of NLOS-hard ranges caught (rejected or weight < 0.5)
and of LOS ranges wrongly caught.

Run: ``PYTHONPATH=src python benchmarks/bench_robust.py speed [--batches 50000]``
     ``PYTHONPATH=src python benchmarks/bench_robust.py campaign [--runs 100] [--workers 2]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_locator import SIGMA_M, TAG_Z_M, circle_ranges, perimeter_anchors
from forktrack.estimation import LocatorConfig, run_locator

SPEED_CONFIGS = ("uwb", "uwb+gate", "uwb+loo", "uwb+huber", "uwb+cauchy", "uwb+nlos")
STRATEGIES = ("gate", "loo", "huber", "cauchy", "nlos", "oracle")
SENSORS = ("uwb", "uwb+imu", "uwb+imu+flow")


def speed(batches: int, repeats: int = 5) -> dict[str, float]:
    anchors = perimeter_anchors(4)
    ranges = circle_ranges(anchors, batches)
    cfg = LocatorConfig(range_sigma_m=SIGMA_M, tag_z_m=TAG_Z_M)
    out = {}
    for c in SPEED_CONFIGS:
        run_locator(anchors, circle_ranges(anchors, 200), None, None, c, cfg)  # warm-up (compile)
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            est = run_locator(anchors, ranges, None, None, c, cfg)
            best = min(best, time.perf_counter() - t0)
        out[c] = (len(est) - 1) / best
        print(f"  {c:<12} {out[c]:>12,.0f} updates/s  {1e6 / out[c]:6.2f} µs/update")
    return out


def campaign(runs: int, workers: int, seed: int, out: Path | None) -> dict:
    from forktrack.campaign import run_campaign

    configs = [s for s in SENSORS] + [f"{s}+{r}" for s in SENSORS for r in STRATEGIES]
    t0 = time.perf_counter()
    res = run_campaign(["scenario-a", "scenario-b"], runs=runs, configs=configs, seed=seed, workers=workers,
                       keep_runs=0)  # fmt: skip
    table: dict = {"runs": runs, "seed": seed, "scenarios": {}}
    for name, sr in res.scenarios.items():
        rows = {}
        print(f"\n{name} ({len(sr.runs)} runs)")
        print(f"  {'configuration':<22} {'MAE [m]':>8} {'95% CI [m]':>17} {'p95':>6}  {'hard caught':>11} "
              f"{'hard rej.':>9} {'LOS caught':>10} {'LOS rej.':>8}")  # fmt: skip
        for c in configs:
            s = sr.config_summary(c)
            sc = sr.screening_summary(c)
            rows[c] = {
                "mae_m": s["mae_m"],
                "mae_ci95_m": s["mae_ci95_m"],
                "p95_m": s["p95_m"],
                "screening": sc,
            }
            lo, hi = s["mae_ci95_m"]

            def pct(v):
                return "     —" if v is None else f"{100 * v:6.1f}%"

            scr = ("" if sc is None else f"  {pct(sc['nlos_hard_caught_fraction']):>11} "
                   f"{pct(sc['nlos_hard_rejected_fraction']):>9} {pct(sc['los_caught_fraction']):>10} "
                   f"{pct(sc['los_rejected_fraction']):>8}")  # fmt: skip
            print(f"  {c:<22} {s['mae_m']:8.3f} [{lo:6.3f}, {hi:6.3f}] {s['p95_m']:6.3f}{scr}")
        table["scenarios"][name] = rows
    print(f"\n{time.perf_counter() - t0:.0f} s")
    if out:
        out.write_text(json.dumps(table, indent=2) + "\n")
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("speed")
    sp.add_argument("--batches", type=int, default=50_000)
    cp = sub.add_parser("campaign")
    cp.add_argument("--runs", type=int, default=100)
    cp.add_argument("--workers", type=int, default=2)
    cp.add_argument("--seed", type=int, default=2019)
    cp.add_argument("--out", type=Path, default=None, help="write the table as JSON")
    a = ap.parse_args()
    if a.cmd == "speed":
        speed(a.batches)
    else:
        campaign(a.runs, a.workers, a.seed, a.out)


if __name__ == "__main__":
    main()
