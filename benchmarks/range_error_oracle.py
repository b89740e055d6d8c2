"""Diagnosis, not speed: is the yaw-drift state's over-confidence (issue 11) caused by the
time-correlated error of the bias-corrected ranges?

For scenario-b runs with the IMU-bias block (the set-up of tests/test_imu_bias_run.py: uniform
floor, gyro bias 0.005 rad/s) the locator runs twice on the same streams:

- **shipped**: ranges corrected by the campaign's offset inversion (``correct_range_bias``: the
  LOS curve's g⁻¹, mean of its solutions where g is not monotone);
- **oracle**: each range minus the LOS offset at its *true* distance, offset(d_true) — what is
  left is the sensor's white noise alone;
- **at the estimate**: each range minus the LOS offset at the distance of the shipped run's own
  estimate at that stamp — what a range model with the offset curve inside h, h = d + offset(d),
  would see (one fixed-point pass of it, without changing the filter);
- **offsets**: the shipped ranges again, with the anchor-offset block
  (``estimate_anchor_offsets``, estimation/anchor_offsets.py) modelling their correlated error —
  the fix; its levels come from the channel profile (channel/correction_error.py), not from these
  runs.

Printed per seed: the range errors' RMS and lag-1 autocorrelation per anchor, and the final z of
(b_ax, b_ay, b_ω, δψ) against the drawn values; then the RMS z over seeds 14–19. Every link of
scenario-b is LOS, so the LOS curve is the right one for every range.

    uv run python benchmarks/range_error_oracle.py [--seeds 11,14,15,16,17,18,19]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from bench_imu_bias import final_bias_z, gyro_biased_run  # the same runs (this directory)
from forktrack.campaign import correct_range_bias
from forktrack.channel import apparent_distance
from forktrack.estimation.locator import run_locator
from forktrack.streams import LinkClass

CONFIG = "uwb+imu+flow"


def true_distances(run) -> tuple[np.ndarray, np.ndarray]:
    """(anchor row, true tag–anchor distance [m]) of every range row, at its UWB cycle."""
    ids = list(run.anchors.anchor_id)
    rows = np.array([ids.index(i) for i in run.ranges.anchor_id])
    cycle = np.clip(np.searchsorted(run.cycle_t_s, run.ranges.t_s - 1e-9), 0, len(run.cycle_t_s) - 1)
    return rows, np.linalg.norm(run.cycle_tag_xyz[cycle] - run.anchors.positions()[rows], axis=1)


def lag1(e: np.ndarray, rows: np.ndarray) -> list[float]:
    out = []
    for k in np.unique(rows):
        x = e[rows == k] - e[rows == k].mean()
        out.append(float(np.dot(x[1:], x[:-1]) / np.dot(x, x)))
    return out


def located(run, ranges, cfg):
    return run_locator(run.anchors, ranges, run.imu, run.flow, CONFIG, cfg, keep_covariance=True)


def estimated_distances(run, est, rows, tag_z_m: float) -> np.ndarray:
    """Distance [m] from the estimate (interpolated to each range's stamp, at the tag height) to
    the range's anchor."""
    t = run.ranges.t_s
    x, y = np.interp(t, est.t_s, est.x_m), np.interp(t, est.t_s, est.y_m)
    p = np.column_stack([x, y, np.full(t.shape, tag_z_m)])
    return np.linalg.norm(p - run.anchors.positions()[rows], axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="11,14,15,16,17,18,19")
    seeds = [int(s) for s in ap.parse_args().seeds.split(",")]
    z = {"shipped": {}, "oracle": {}, "at-est": {}, "offsets": {}}

    def corrected_at(run, dist):
        offset = apparent_distance(run.profile, LinkClass.LOS, dist) - dist
        return dataclasses.replace(run.ranges, range_m=run.ranges.range_m - offset)

    for seed in seeds:
        run, cfg = gyro_biased_run(seed)
        rows, d = true_distances(run)
        shipped = correct_range_bias(run.ranges, run.profile)
        est = located(run, shipped, cfg)
        variants = (
            ("shipped", shipped, est),
            ("oracle", corrected_at(run, d), None),
            ("at-est", corrected_at(run, estimated_distances(run, est, rows, cfg.tag_z_m)), None),
            ("offsets", shipped, None),
        )
        for name, rng, e_run in variants:
            e = rng.range_m - d
            c = dataclasses.replace(cfg, estimate_anchor_offsets=True) if name == "offsets" else cfg
            z[name][seed] = final_bias_z(run, e_run if e_run is not None else located(run, rng, c))
            lags = " ".join(f"{r:+.2f}" for r in lag1(e, rows))
            zs = " ".join(f"{v:+.2f}" for v in z[name][seed])
            print(f"seed {seed:2d} {name:7s}: range error RMS {np.sqrt(np.mean(e**2)):.3f} m, "
                  f"lag-1 per anchor {lags}; z (b_ax, b_ay, b_ω, δψ) {zs}")  # fmt: skip
    held = [s for s in seeds if s != 11]
    if held:
        for name in z:
            rms = np.sqrt(np.mean([z[name][s] ** 2 for s in held], axis=0))
            print(f"RMS z over seeds {held} ({name}): " + " ".join(f"{v:.2f}" for v in rms))


if __name__ == "__main__":
    main()
