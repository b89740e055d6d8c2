"""Calibrate the locator's measurable noise levels on the *tuning* seeds (prints figures).

What has a measurable truth is calibrated, not searched (docs/tuning.md): on replay 0 of the
tuning seeds (default 1–6) of scenarios A and B, with the true state at each flow row's
mid-interval stamp,

- σ_ω of the flow board's yaw rate: RMS of ω_flow − ω_true (→ ``flow_yaw_rate_sigma_radps``);
- the quality law: mean of (u − u_true)² / Var u(q) per axis with the camera's σ_255 (1 means
  the law explains the camera; outlier frames, |z| > 6, excluded);
- the yaw-acceleration density of the motion prior: the quadratic variation of the true yaw
  rate per second, Σ Δω² / T (→ ``yaw_accel_density``), and, for comparison, the jerk density
  Σ Δa² / (2T) per axis (its square root is the jerk_sigma that would match the route's
  acceleration steps on average; the shipped jerk_sigma is tuned instead, docs/tuning.md).

The IMU's gyro σ is the sensor's own white noise (``ImuSensor.gyro_noise_sigma_radps``).

    uv run python benchmarks/calibrate_noise.py [--seeds 1-6]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from forktrack.campaign import run_seed_sequence
from forktrack.estimation import observations as obs
from forktrack.estimation.models.builtin import prepare_flow
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def replay_figures(name: str, seed: int) -> dict[str, np.ndarray | float]:
    loaded = load_scenario(name)
    run = simulate_run(loaded, run_seed_sequence(seed, loaded.name, 0))
    cfg = dataclasses.replace(
        locator_config_for(loaded.scenario),
        flow_velocity_sigma_mps=1e-9,
        flow_angular_sigma_rad=loaded.scenario.sensors.flow.noise_sigma_rad,
        flow_outlier_sigmas=0.0,
    )
    rows = prepare_flow(run.flow, cfg, {})
    tr = run.truth
    i = np.clip(np.searchsorted(tr.t_s, rows.t_s - 1e-6), 0, len(tr) - 1)
    y = rows.y.reshape(-1, 3)
    z = np.empty((len(rows), 2))
    for k, j in enumerate(i):
        x = np.array(
            [tr.x_m[j], tr.y_m[j], tr.vx_mps[j], tr.vy_mps[j], 0.0, 0.0, tr.yaw_rad[j], tr.omega_radps[j]]
        )
        z[k] = (y[k] - obs.flow_h(x, cfg.flow_lever_arm_m, rows.aux[3 * k, 0]))[:2] / np.sqrt(
            rows.var[3 * k : 3 * k + 2]
        )
    span = tr.t_s[-1] - tr.t_s[0]
    return {
        "omega_residual": y[:, 2] - tr.omega_radps[i],
        "z": z[np.max(np.abs(z), axis=1) < 6],
        "q_yaw": float(np.sum(np.diff(tr.omega_radps) ** 2) / span),
        "q_jerk": float((np.sum(np.diff(tr.ax_mps2) ** 2) + np.sum(np.diff(tr.ay_mps2) ** 2)) / (2 * span)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1-6", help="tuning seeds, a-b")
    lo, hi = (int(v) for v in ap.parse_args().seeds.split("-"))
    figs = [replay_figures(name, seed) for seed in range(lo, hi + 1) for name in ("scenario-a", "scenario-b")]
    w = np.concatenate([f["omega_residual"] for f in figs])
    z = np.concatenate([f["z"] for f in figs])
    print(f"{len(figs)} replays (seeds {lo}-{hi}, scenarios A and B), {w.size} flow rows")
    print(f"flow yaw-rate residual RMS: {np.sqrt(np.mean(w**2)):.2e} rad/s  -> flow_yaw_rate_sigma_radps")
    print(f"quality law, mean z² per axis: u_x {np.mean(z[:, 0] ** 2):.3f}, u_y {np.mean(z[:, 1] ** 2):.3f}")
    q_yaw = np.mean([f["q_yaw"] for f in figs])
    print(f"yaw-rate quadratic variation: {q_yaw:.2e} rad²/s³  -> yaw_accel_density")
    q_jerk = np.mean([f["q_jerk"] for f in figs])
    print(f"acceleration quadratic variation: {q_jerk:.2f} m²/s⁵ per axis (jerk_sigma {np.sqrt(q_jerk):.2f})")


if __name__ == "__main__":
    main()
