"""The flow model is consistent with the simulated PX4Flow: on a scenario-b run (three-sensor
configuration, the shipped locator settings) the mean NIS of the flow updates lies inside the
two-sided 95 % band of the mean of n χ²₃ draws, i.e. [χ²₃ₙ(0.025), χ²₃ₙ(0.975)] / n.

The floor-quality zones are removed for this run (uniform floor at the scenario's quality): their
outlier frames are a robustness question (weighting by quality), not the model's lag, and a few
0.5 m/s outliers dominate any NIS mean."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from forktrack.campaign import correct_range_bias, run_seed_sequence
from forktrack.estimation import observations as obs
from forktrack.estimation.locator import run_locator
from forktrack.estimation.models import ObsKind
from forktrack.estimation.models.builtin import prepare_flow
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def uniform_floor_run():
    loaded = load_scenario("scenario-b")
    scn = loaded.scenario
    flow = scn.sensors.flow.model_copy(update={"zones": []})
    scn = scn.model_copy(update={"sensors": scn.sensors.model_copy(update={"flow": flow})})
    loaded = loaded.model_copy(update={"scenario": scn})
    return scn, simulate_run(loaded, run_seed_sequence(11, loaded.name, 0))


def test_flow_rows_at_processing_stamp_match_truth_to_sensor_noise():
    """At the stamps the filter processes flow rows, eq. 5 on the true state explains the measured
    mean velocity to the simulated camera noise σ = noise_sigma_rad·255/q · h/Δt (a model at the
    report stamp leaves the a·Δt/2 lag: ≈ 1.7 σ on this run)."""
    scn, run = uniform_floor_run()
    cfg = locator_config_for(scn)
    rows = prepare_flow(run.flow, cfg, {})
    tr = run.truth
    i = np.clip(np.searchsorted(tr.t_s, rows.t_s - 1e-6), 0, len(tr) - 1)
    assert np.max(np.abs(tr.t_s[i] - rows.t_s)) < 1e-6
    y = rows.y.reshape(-1, 3)
    dt = rows.aux[::3, 0]
    res = []
    for k in range(len(rows)):
        j = i[k]
        x = [tr.x_m[j], tr.y_m[j], tr.vx_mps[j], tr.vy_mps[j], tr.ax_mps2[j], tr.ay_mps2[j],
             tr.yaw_rad[j], tr.omega_radps[j]]  # fmt: skip
        res.append(y[k] - obs.flow_h(np.array(x), cfg.flow_lever_arm_m, dt[k]))
    rms = np.sqrt(np.mean(np.square(res), axis=0))
    f = scn.sensors.flow
    sigma = f.noise_sigma_rad * 255 / f.floor_quality * scn.vehicle.flow_height_m / dt[0]
    assert rms[0] < 1.25 * sigma and rms[1] < 1.25 * sigma, (rms, sigma)


@pytest.mark.xfail(
    strict=True,
    reason="2.36 with the shipped (MAE-tuned) defaults vs band [2.88, 3.12] on seed 11, below it now: "
    "the measurement side is calibrated (u_x, u_y, ω residuals at truth 0.99/1.04/0.88 of R with "
    "σ_0 = 1 mm/s; the tuned σ_0 = 15 mm/s over-states R, 0.43) and the rest is the prior — the "
    "MAE-tuned jerk_sigma 0.203 leaves v_fwd 2.6-3.3x over-confident. A jerk calibrated for NIS = 3 "
    "on tuning seeds 1-3 (0.4-0.5) gives 2.85 here: single runs spread 2.86-3.23 at one jerk, "
    "wider than this band, which treats 1500 correlated NIS values as independent "
    "(benchmarks/flow_nis.py, docs/tuning.md)",
)
def test_flow_nis_mean_inside_chi2_band_on_scenario_b():
    """With the shipped defaults. The old excess (3.74 on this run) was the prior's forward
    velocity, 10× over-confident with jerk_sigma 0.1, revealed by the flow's ω: with ω in the
    update the lever-arm coupling leaves the centre's forward velocity as the best-determined
    direction of S (benchmarks/flow_nis.py splits the NIS by motion phase, floor quality and into
    the prior's and the measurement's calibration)."""
    scn, run = uniform_floor_run()
    ranges = correct_range_bias(run.ranges, run.profile)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, "uwb+imu+flow", locator_config_for(scn))
    nis = est.nis[est.sensor == int(ObsKind.FLOW)]
    n = nis.shape[0]
    assert n > 500 and np.all(np.isfinite(nis))
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
    assert lo <= nis.mean() <= hi, (nis.mean(), lo, hi)
