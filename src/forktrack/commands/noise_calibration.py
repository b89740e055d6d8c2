"""Calibrate the locator's *noise* parameters for consistency on tuning seeds (docs/tuning.md).

The noise parameters (measurement σ's, process-noise densities) say how wrong the filter's inputs
and its motion prior are; they are calibrated so that the filter's normalised errors have the
statistics they claim, not searched for the lowest MAE (only the robust parameters are,
:mod:`forktrack.commands.tune`). Two stages, both on replay 0 of the *tuning* seeds only:

1. **Measured at the truth** (every given scenario, its floor zones kept; flow rows with
   |z| > 6 at the truth — the outlier frames — excluded):
   - ``flow_velocity_sigma_mps`` σ_0: the root of mean_k (u_k − u_true)² / (σ_0² + Var_q u_k) = 1
     over both axes, Var_q the camera's quality law (models/flow_quality.py) — the part of the
     flow velocity error the law does not explain (floored at :data:`FLOW_SIGMA0_FLOOR_MPS`);
   - ``flow_yaw_rate_sigma_radps``: RMS of ω_flow − ω_true (mid-interval stamp);
   - ``imu_gyro_sigma_radps``: RMS of the gyro z − ω_true; ``imu_yaw_sigma_rad``: RMS of the IMU
     yaw − θ_true (its alignment offset and drift included: without the bias block the filter
     has nothing else to absorb them);
   - ``yaw_accel_density`` [rad²/s³]: the true yaw rate's quadratic variation Σ Δω² / T.
2. **Matched for consistency** on the consistency scenario (scenario-b, uniform floor at its
   quality, no outlier frames; ``uwb+imu+flow`` with the flow outlier screen off — a screen
   rejects the rows of largest innovation and so biases the NIS low by construction), a
   fixed-point iteration until every ratio is within ``tol`` of 1:
   - ``range_sigma_m`` σ_r ← σ_r √(Σ NIS_range / number of ranges used) (range NIS per degree of
     freedom → 1: the bias-corrected ranges' scatter; scenario-b's links are all LOS);
   - ``imu_accel_sigma_mps2`` σ_a and ``jerk_sigma`` q^½ so that the flow NIS per degree of
     freedom and the acceleration NEES per degree of freedom, (a − a_true)ᵀ P_aa⁻¹ (a − a_true) / 2,
     are both 1: σ_a ← σ_a · (NIS_flow / 3)^1.2, q^½ ← q^½ · (NEES_a / 2)^0.67 (exponents from the
     measured slopes, NIS_flow ∝ σ_a^−0.8 and NEES_a ∝ q^−0.75). σ_a is not matched on the IMU's
     own NIS: without bias states its 0.1 m/s² bias is an error correlated over the whole run, and
     a white σ_a equal to its RMS makes the velocity prior over-confident (flow NIS 12 instead of
     3); the level that is consistent is the one the velocity and acceleration errors see.

The other consistency figures (IMU NIS, velocity, position and heading NEES) are reported, not
matched: the position NEES stays far above 1 (≈ 17 per degree of freedom) because the
bias-corrected range errors are correlated in time (lag-1 autocorrelation 0.3–0.7 per anchor on a
scenario-b run), which a white σ_r cannot express; the heading NEES (≈ 600) because the IMU yaw's
error is an alignment offset plus drift, correlated over the whole run, taken as white noise at
the IMU rate — inflating σ_yaw lowers it but it does not reach 1 (≈ 3.7 with the IMU yaw ignored),
so it is no fixed point to match (docs/tuning.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ..campaign import correct_range_bias, run_seed_sequence
from ..errors import ForktrackError
from ..estimation import LocatorConfig
from ..estimation import observations as obs
from ..estimation.locator import run_locator
from ..estimation.models import ObsKind
from ..estimation.models.builtin import prepare_flow
from ..locator_config import locator_config_for
from ..scenario import LoadedScenario, load_scenario
from ..simulation import simulate_run
from ..streams import Truth

MEASURED_FIELDS = (
    "flow_velocity_sigma_mps",
    "flow_yaw_rate_sigma_radps",
    "imu_gyro_sigma_radps",
    "imu_yaw_sigma_rad",
    "yaw_accel_density",
)
MATCHED_FIELDS = ("range_sigma_m", "imu_accel_sigma_mps2", "jerk_sigma")
CALIBRATED_FIELDS = MEASURED_FIELDS + MATCHED_FIELDS
#: the consistency scenario of stage 2 and its configuration
CONSISTENCY_SCENARIO = "scenario-b"
CONSISTENCY_CONFIG = "uwb+imu+flow"
#: lower bound of σ_0 [m/s] (the tune search space's) when the quality law explains all the error
FLOW_SIGMA0_FLOOR_MPS = 1e-3
#: |z| at the truth beyond which a flow row is an outlier frame (excluded from stage 1)
OUTLIER_Z = 6.0


@dataclass(frozen=True)
class Calibration:
    values: dict[str, float]  #: calibrated LocatorConfig field → value
    measured: dict[str, float]  #: stage-1 figures (mean z² of the flow law at σ_0 = 0, counts)
    consistency: dict[str, float]  #: stage-2 figures per degree of freedom at the result
    history: list[dict[str, float]]  #: stage-2 iterations (fields and ratios)
    seeds: list[int]


def uniform_floor(loaded: LoadedScenario) -> LoadedScenario:
    """``loaded`` without floor-quality zones (the whole floor at the scenario's quality)."""
    scn = loaded.scenario
    flow = scn.sensors.flow.model_copy(update={"zones": []})
    scn = scn.model_copy(update={"sensors": scn.sensors.model_copy(update={"flow": flow})})
    return loaded.model_copy(update={"scenario": scn})


def truth_state(tr: Truth, j: np.ndarray | int) -> np.ndarray:
    """The locator's 8 core states (x, y, vx, vy, ax, ay, θ, ω) at truth row(s) ``j``."""
    return np.stack([tr.x_m[j], tr.y_m[j], tr.vx_mps[j], tr.vy_mps[j], tr.ax_mps2[j], tr.ay_mps2[j],
                     tr.yaw_rad[j], tr.omega_radps[j]], axis=-1)  # fmt: skip


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _replay_residuals(name: str, seed: int) -> dict[str, np.ndarray | float]:
    """Stage-1 residuals of replay 0 of ``seed``: flow (r², Var_q u) pairs, flow ω, gyro, yaw."""
    loaded = load_scenario(name)
    run = simulate_run(loaded, run_seed_sequence(seed, loaded.name, 0))
    cfg = dataclasses.replace(locator_config_for(loaded.scenario), flow_velocity_sigma_mps=1e-9,
                              flow_outlier_sigmas=0.0, flow_min_quality=1)  # fmt: skip
    rows = prepare_flow(run.flow, cfg, {})
    tr = run.truth
    i = np.clip(np.searchsorted(tr.t_s, rows.t_s - 1e-6), 0, len(tr) - 1)
    y, var = rows.y.reshape(-1, 3), rows.var.reshape(-1, 3)
    h = np.array([obs.flow_h(truth_state(tr, j), cfg.flow_lever_arm_m, rows.aux[3 * k, 0])
                  for k, j in enumerate(i)])  # fmt: skip
    r = (y - h)[:, :2]
    inlier = np.max(np.abs(r) / np.sqrt(var[:, :2]), axis=1) < OUTLIER_Z
    yaw = np.interp(run.imu.t_s, tr.t_s, np.unwrap(tr.yaw_rad))
    omega = np.interp(run.imu.t_s, tr.t_s, tr.omega_radps)
    return {
        "flow_r2": r[inlier].ravel() ** 2,
        "flow_var": var[inlier, :2].ravel(),
        "flow_omega": y[:, 2] - tr.omega_radps[i],
        "gyro": run.imu.wz_radps - omega,
        "yaw": _wrap(run.imu.yaw_rad - yaw),
        "q_yaw": float(np.sum(np.diff(tr.omega_radps) ** 2) / (tr.t_s[-1] - tr.t_s[0])),
    }


def measured_levels(scenarios: Sequence[str], seeds: Sequence[int]) -> tuple[dict[str, float], dict]:
    """Stage 1 (module docstring): (field → value, figures)."""
    parts = [_replay_residuals(name, s) for s in seeds for name in scenarios]
    cat = {
        k: np.concatenate([p[k] for p in parts]) for k in ("flow_r2", "flow_var", "flow_omega", "gyro", "yaw")
    }
    r2, var = cat["flow_r2"], cat["flow_var"]

    def excess(s0: float) -> float:
        return float(np.mean(r2 / (s0 * s0 + var)) - 1.0)

    z2_law = excess(0.0) + 1.0
    sigma0 = brentq(excess, 0.0, 1.0) if z2_law > 1.0 else 0.0
    values = {
        "flow_velocity_sigma_mps": max(float(sigma0), FLOW_SIGMA0_FLOOR_MPS),
        "flow_yaw_rate_sigma_radps": float(np.sqrt(np.mean(cat["flow_omega"] ** 2))),
        "imu_gyro_sigma_radps": float(np.sqrt(np.mean(cat["gyro"] ** 2))),
        "imu_yaw_sigma_rad": float(np.sqrt(np.mean(cat["yaw"] ** 2))),
        "yaw_accel_density": float(np.mean([p["q_yaw"] for p in parts])),
    }
    figures = {"replays": len(parts), "flow_components": int(r2.size), "flow_law_mean_z2": z2_law,
               "flow_sigma0_root_mps": float(sigma0)}  # fmt: skip
    return values, figures


def _consistency_run(seed: int, cfg: LocatorConfig, scenario: str) -> dict[str, float]:
    """Sums and degrees of freedom of the NIS per sensor and the NEES per state block, one run."""
    loaded = uniform_floor(load_scenario(scenario))
    run = simulate_run(loaded, run_seed_sequence(seed, loaded.name, 0))
    ranges = correct_range_bias(run.ranges, run.profile)
    cfg = dataclasses.replace(locator_config_for(loaded.scenario, cfg), flow_outlier_sigmas=0.0)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, CONSISTENCY_CONFIG, cfg, keep_covariance=True)
    out: dict[str, float] = {}
    used = (
        int(np.count_nonzero(np.isfinite(est.range_weight))) if est.range_weight is not None else len(ranges)
    )
    for key, kind, dim in (("range", ObsKind.RANGE, 0), ("imu", ObsKind.IMU, 4), ("flow", ObsKind.FLOW, 3)):
        m = (est.sensor == int(kind)) & np.isfinite(est.nis)
        out[f"{key}_nis"], out[f"{key}_dof"] = (
            float(est.nis[m].sum()),
            float(used if dim == 0 else dim * m.sum()),
        )
    tr = run.truth
    t = est.t_s[1:]
    truth = np.column_stack([np.interp(t, tr.t_s, c) for c in
                             (tr.x_m, tr.y_m, tr.vx_mps, tr.vy_mps, tr.ax_mps2, tr.ay_mps2)])  # fmt: skip
    e = est.state[1:, :6] - truth
    for key, ix in (("pos", [0, 1]), ("vel", [2, 3]), ("accel", [4, 5])):
        ee, pp = e[:, ix], est.P[1:][:, ix][:, :, ix]
        out[f"{key}_nees"] = float(np.einsum("ni,ni->", ee, np.linalg.solve(pp, ee[..., None])[..., 0]))
        out[f"{key}_dof"] = float(2 * len(t))
    e_yaw = (est.state[1:, 6] - np.interp(t, tr.t_s, np.unwrap(tr.yaw_rad)) + np.pi) % (2 * np.pi) - np.pi
    out["heading_nees"], out["heading_dof"] = float(np.sum(e_yaw**2 / est.P[1:, 6, 6])), float(len(t))
    return out


def consistency_figures(
    cfg: LocatorConfig, seeds: Sequence[int], scenario: str = CONSISTENCY_SCENARIO
) -> dict:
    """Pooled NIS and NEES per degree of freedom over replay 0 of ``seeds`` (1 = consistent)."""
    runs = [_consistency_run(s, cfg, scenario) for s in seeds]
    tot = {k: sum(r[k] for r in runs) for k in runs[0]}
    keys = ("range", "imu", "flow", "pos", "vel", "accel", "heading")
    return {f"{k}_per_dof": tot[f"{k}_nis" if f"{k}_nis" in tot else f"{k}_nees"] / tot[f"{k}_dof"]
            for k in keys if tot[f"{k}_dof"] > 0}  # fmt: skip


def match_consistency(
    cfg: LocatorConfig, seeds: Sequence[int], *, tol: float = 0.01, iterations: int = 20,
    scenario: str = CONSISTENCY_SCENARIO,
) -> tuple[LocatorConfig, dict, list[dict]]:  # fmt: skip
    """Stage 2 (module docstring): (matched cfg, its figures, the iterations)."""
    history: list[dict] = []
    for _ in range(iterations):
        fig = consistency_figures(cfg, seeds, scenario)
        history.append({**{f: getattr(cfg, f) for f in MATCHED_FIELDS}, **fig})
        ratios = (fig["range_per_dof"], fig["flow_per_dof"], fig["accel_per_dof"])
        if max(abs(r - 1.0) for r in ratios) < tol:
            return cfg, fig, history
        cfg = dataclasses.replace(
            cfg,
            range_sigma_m=cfg.range_sigma_m * float(np.sqrt(fig["range_per_dof"])),
            imu_accel_sigma_mps2=cfg.imu_accel_sigma_mps2 * float(fig["flow_per_dof"] ** 1.2),
            jerk_sigma=cfg.jerk_sigma * float(fig["accel_per_dof"] ** 0.67),
        )
    raise ForktrackError(f"the consistency match did not converge in {iterations} iterations "
                         f"(last ratios {history[-1]})", field="calibrate")  # fmt: skip


def calibrate_noise(
    scenarios: Sequence[str], seeds: Sequence[int], base: LocatorConfig | None = None,
    consistency_scenario: str = CONSISTENCY_SCENARIO,
) -> Calibration:  # fmt: skip
    """Both stages on replay 0 of ``seeds`` (the caller checks they are tuning seeds): stage 1 on
    ``scenarios``, stage 2 on ``consistency_scenario``'s uniform floor."""
    if not seeds:
        raise ForktrackError("no calibration seed given", field="--seeds")
    values, measured = measured_levels(scenarios, seeds)
    cfg = dataclasses.replace(base or LocatorConfig(), **values)
    cfg, fig, history = match_consistency(cfg, seeds, scenario=consistency_scenario)
    values.update({f: float(getattr(cfg, f)) for f in MATCHED_FIELDS})
    return Calibration(values, measured, fig, history, list(seeds))
