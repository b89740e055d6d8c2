"""Calibrate the locator's noise parameters for consistency on the *tuning* seeds (prints figures).

The library does the work (:mod:`forktrack.commands.noise_calibration`, docs/tuning.md): stage 1
measures what has a truth (flow σ_0 over the camera's quality law, flow and IMU gyro σ, IMU yaw σ,
the yaw-acceleration density) on replay 0 of the tuning seeds of scenarios A and B; stage 2 matches
range σ, σ_a and the jerk density on scenario-b's uniform floor so that the range NIS, the flow
NIS and the acceleration NEES per degree of freedom are 1, and reports the others (IMU NIS,
velocity and position NEES). ``forktrack tune --calibrate`` runs the same before its search.

    uv run python benchmarks/calibrate_noise.py [--seeds 1-6]
"""

from __future__ import annotations

import argparse
import time

from forktrack.commands.noise_calibration import MATCHED_FIELDS, calibrate_noise


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1-6", help="tuning seeds, a-b (never 7, 11-19 or 2019)")
    lo, hi = (int(v) for v in ap.parse_args().seeds.split("-"))
    t0 = time.perf_counter()
    cal = calibrate_noise(["scenario-a", "scenario-b"], list(range(lo, hi + 1)))
    m = cal.measured
    print(f"{m['replays']} replays (seeds {lo}-{hi}, A and B), {m['flow_components']} flow components")
    z2, root = m["flow_law_mean_z2"], m["flow_sigma0_root_mps"]
    print(f"quality law alone: mean z² {z2:.3f}, σ_0 root {root:.2e} m/s")
    for field, value in sorted(cal.values.items()):
        print(f"  {field:28s} {value:.4g}  ({'matched' if field in MATCHED_FIELDS else 'measured'})")
    print("stage-2 iterations (range σ, σ_a, jerk -> range NIS, flow NIS, accel NEES per dof):")
    for h in cal.history:
        print("  {range_sigma_m:.4f} {imu_accel_sigma_mps2:.4f} {jerk_sigma:.4f} -> {range_per_dof:.3f} "
              "{flow_per_dof:.3f} {accel_per_dof:.3f}".format(**h))  # fmt: skip
    c = cal.consistency
    print(f"at the result, per dof: NIS range {c['range_per_dof']:.3f}, flow {c['flow_per_dof']:.3f}, "
          f"IMU {c['imu_per_dof']:.3f}; NEES accel {c['accel_per_dof']:.3f}, vel {c['vel_per_dof']:.3f}, "
          f"pos {c['pos_per_dof']:.2f}, heading {c['heading_per_dof']:.1f}")  # fmt: skip
    print(f"{time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
