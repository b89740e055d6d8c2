"""Where the flow NIS comes from: a diagnosis script (prints figures; docs/tuning.md quotes them).

For a scenario-b replay (``--seed``, run 0; the uniform floor unless ``--zones``) and the
``uwb+imu+flow`` locator, every flow update's prior x⁻, P⁻ is recomputed from the previous
posterior (P⁻ = F P Fᵀ + Q, :mod:`forktrack.estimation.motion`) and split into

- NIS ν̃ᵀ S⁻¹ ν̃ (χ²₃ if the filter is consistent) per motion phase (stopped, turning in place,
  moving at |a| < 0.1 m/s², accelerating) and, with ``--zones``, per floor quality;
- the prior's calibration: mean e²/P of the body-frame forward and lateral velocity, θ and ω
  (e = x⁻ − truth; 1 if P⁻ is right, > 1 over-confident);
- the measurement's calibration: mean (y − h(x_true))² / R per component (1 if R is right).

Variants: ``shipped`` (the LocatorConfig defaults), ``no-screen`` (flow outlier screen off: on a
clean floor it only truncates the NIS, tests/test_flow_consistency.py), ``no-quality`` (σ(q) law
off, σ_0 alone),
``calibrated-R`` (R = what the simulated camera does: σ_0 → 1 mm/s, σ_ω 2.5 mrad/s) and
``calibrated-R+motion`` (plus process noise from the truth's own quadratic variation of the
acceleration and the yaw rate: Σ Δa² / (2T), Σ Δω² / T).

    uv run python benchmarks/flow_nis.py [--seed 11] [--zones] [VARIANT ...]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from forktrack.campaign import correct_range_bias, run_seed_sequence
from forktrack.consistency import chi2_mean_band, nis_mean_band
from forktrack.estimation import observations as obs
from forktrack.estimation.locator import run_locator
from forktrack.estimation.models import ObsKind
from forktrack.estimation.models.builtin import prepare_flow
from forktrack.estimation.motion import predict_inplace
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def replay(seed: int, zones: bool):
    loaded = load_scenario("scenario-b")
    scn = loaded.scenario
    if not zones:
        flow = scn.sensors.flow.model_copy(update={"zones": []})
        scn = scn.model_copy(update={"sensors": scn.sensors.model_copy(update={"flow": flow})})
        loaded = loaded.model_copy(update={"scenario": scn})
    return scn, simulate_run(loaded, run_seed_sequence(seed, loaded.name, 0))


def variant_config(name: str, scn, run):
    cfg = locator_config_for(scn)
    calibrated = dict(flow_velocity_sigma_mps=1e-3, flow_yaw_rate_sigma_radps=2.5e-3)
    if name == "no-screen":  # what tests/test_flow_consistency.py checks
        return dataclasses.replace(cfg, flow_outlier_sigmas=0.0)
    if name == "no-quality":
        return dataclasses.replace(cfg, flow_angular_sigma_rad=0.0)
    if name == "calibrated-R":
        return dataclasses.replace(cfg, **calibrated)
    if name == "calibrated-R+motion":
        tr = run.truth
        span = tr.t_s[-1] - tr.t_s[0]
        q_lin = (np.sum(np.diff(tr.ax_mps2) ** 2) + np.sum(np.diff(tr.ay_mps2) ** 2)) / (2 * span)
        q_ang = np.sum(np.diff(tr.omega_radps) ** 2) / span
        return dataclasses.replace(
            cfg, **calibrated, jerk_sigma=float(np.sqrt(q_lin)), yaw_accel_density=float(q_ang)
        )
    return cfg


def truth_state(tr, j) -> np.ndarray:
    return np.array([tr.x_m[j], tr.y_m[j], tr.vx_mps[j], tr.vy_mps[j], tr.ax_mps2[j], tr.ay_mps2[j],
                     tr.yaw_rad[j], tr.omega_radps[j]])  # fmt: skip


def flow_update_table(scn, run, cfg) -> np.ndarray:
    """Per flow update: NIS, prior e²/P (v_fwd, v_lat, θ, ω), (y − h_true)²/R (3), speed, |a|, |ω|, q."""
    est = run_locator(run.anchors, correct_range_bias(run.ranges, run.profile), run.imu, run.flow,
                      "uwb+imu+flow", cfg, keep_covariance=True)  # fmt: skip
    rows = prepare_flow(run.flow, cfg, {})
    q_lin, q_ang = est.process_noise[:2]
    tr = run.truth
    out = []
    for k in np.flatnonzero(est.sensor == int(ObsKind.FLOW)):
        x, P = est.state[k - 1].copy(), est.P[k - 1].copy()
        predict_inplace(x, P, est.t_s[k] - est.t_s[k - 1], q_lin, q_ang, 0.0)
        j = int(np.clip(np.searchsorted(tr.t_s, est.t_s[k] - 1e-6), 0, len(tr) - 1))
        xt = truth_state(tr, j)
        e = x - xt
        e[6] = (e[6] + np.pi) % (2 * np.pi) - np.pi
        c, s = np.cos(x[6]), np.sin(x[6])
        rot = np.array([[c, s], [-s, c]])
        ev, pv = rot @ e[2:4], rot @ P[2:4, 2:4] @ rot.T
        r = int(np.searchsorted(rows.t_s, est.t_s[k] - 1e-9))
        y, var, fdt = rows.y[3 * r : 3 * r + 3], rows.var[3 * r : 3 * r + 3], rows.aux[3 * r, 0]
        h_true = obs.flow_h(xt, cfg.flow_lever_arm_m, fdt)
        out.append([est.nis[k], ev[0] ** 2 / pv[0, 0], ev[1] ** 2 / pv[1, 1], e[6] ** 2 / P[6, 6],
                    e[7] ** 2 / P[7, 7], *((y - h_true) ** 2 / var), np.hypot(tr.vx_mps[j], tr.vy_mps[j]),
                    np.hypot(tr.ax_mps2[j], tr.ay_mps2[j]), abs(tr.omega_radps[j]),
                    run.flow.quality[rows.source[3 * r]]])  # fmt: skip
    return np.array(out)


def report(name: str, t: np.ndarray, zones: bool) -> None:
    nis = t[:, 0]
    print(
        f"== {name}: {len(t)} flow updates, NIS mean {nis.mean():.3f} (χ²₃: 3), median {np.median(nis):.2f}"
    )
    n_eff, lo, hi = nis_mean_band(nis, 3)
    naive = chi2_mean_band(3, len(nis))
    print(f"   95 % band: naive [{naive[0]:.3f}, {naive[1]:.3f}]; with τ̂ "
          f"{len(nis) / n_eff:.2f} (n_eff {n_eff:.0f}) [{lo:.3f}, {hi:.3f}]")  # fmt: skip
    print("   prior e²/P  v_fwd {:.2f}  v_lat {:.2f}  θ {:.2f}  ω {:.2f}".format(*t[:, 1:5].mean(0)))
    print("   (y − h_true)²/R  u_x {:.2f}  u_y {:.2f}  ω {:.2f}".format(*t[:, 5:8].mean(0)))
    speed, acc, om, q = t[:, 8], t[:, 9], t[:, 10], t[:, 11]
    groups = {
        "stopped": (speed < 0.05) & (om < 0.05),
        "turning in place": (speed < 0.05) & (om >= 0.05),
        "moving, |a| < 0.1": (speed >= 0.05) & (acc < 0.1),
        "accelerating": (speed >= 0.05) & (acc >= 0.1),
    }
    if zones:
        groups.update({"quality >= 150": q >= 150, "quality < 150": q < 150})
    for label, m in groups.items():
        if m.any():
            print(f"   {label:18s} n {m.sum():4d}  NIS {t[m, 0].mean():5.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "variants", nargs="*", default=["shipped", "no-screen", "calibrated-R", "calibrated-R+motion"]
    )
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--zones", action="store_true", help="keep scenario-b's floor-quality zones")
    args = ap.parse_args()
    scn, run = replay(args.seed, args.zones)
    for name in args.variants:
        report(name, flow_update_table(scn, run, variant_config(name, scn, run)), args.zones)


if __name__ == "__main__":
    main()
