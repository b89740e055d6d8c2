"""The flow model is consistent with the simulated PX4Flow: on scenario-b runs (three-sensor
configuration, the shipped locator settings) the mean NIS of the flow updates lies inside the
two-sided 95 % band of the mean of χ²₃ draws — with the effective sample size of the
autocorrelated NIS series (forktrack.consistency), not the naive n (see the test's docstring).

The floor-quality zones are removed for these runs (uniform floor at the scenario's quality):
their outlier frames are a robustness question (weighting by quality), not the model's lag, and a
few 0.5 m/s outliers dominate any NIS mean. For the same reason the flow outlier screen is off: on
a clean floor it only rejects good rows with the largest innovations (5 % of them at the shipped
2.27 σ), which biases the NIS mean low by construction (seeds 11 and 12: 2.77, 2.77 with it on).
The noise parameters are calibrated on the same footing on tuning seeds 1–6
(forktrack.commands.noise_calibration, docs/tuning.md); the seeds here are never used there."""

from __future__ import annotations

import dataclasses

import numpy as np

from forktrack.campaign import correct_range_bias, run_seed_sequence
from forktrack.commands.noise_calibration import uniform_floor
from forktrack.consistency import chi2_mean_band, integrated_autocorrelation_time, nis_mean_band
from forktrack.estimation import observations as obs
from forktrack.estimation.locator import run_locator
from forktrack.estimation.models import ObsKind
from forktrack.estimation.models.builtin import prepare_flow
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def uniform_floor_run(seed: int = 11):
    loaded = uniform_floor(load_scenario("scenario-b"))
    return loaded.scenario, simulate_run(loaded, run_seed_sequence(seed, loaded.name, 0))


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


def flow_nis(seed: int) -> np.ndarray:
    """The flow NIS series of a uniform-floor scenario-b run (shipped defaults, outlier screen off)."""
    scn, run = uniform_floor_run(seed)
    ranges = correct_range_bias(run.ranges, run.profile)
    cfg = dataclasses.replace(locator_config_for(scn), flow_outlier_sigmas=0.0)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, "uwb+imu+flow", cfg)
    nis = est.nis[est.sensor == int(ObsKind.FLOW)]
    assert nis.shape[0] > 1000 and np.all(np.isfinite(nis))
    return nis


def test_flow_nis_mean_inside_chi2_band_on_scenario_b():
    """The issue's target on its run (seed 11), with the band that is right for this series.

    The naive band [χ²₃ₙ(0.025), χ²₃ₙ(0.975)] / n treats the ~1500 NIS values of a run as
    independent; they are not (a prior error persists over many updates: τ ≈ 2–4 updates), so it
    is statistically wrong here — on seed 11 the mean, 2.83, lies below it ([2.88, 3.12]) and on
    seed 8 (3.16) above it, while the seed-to-seed spread of the run means (σ ≈ 0.13) is twice the
    naive band's σ. The band used is the χ²₃ band of the effective sample size n / τ̂, τ̂ the
    batch-means autocorrelation time of the series itself (forktrack.consistency; its coverage is
    checked on synthetic series of known τ in tests/test_consistency.py)."""
    nis = flow_nis(11)
    assert integrated_autocorrelation_time(nis) > 1.5  # why the naive band does not apply
    n_eff, lo, hi = nis_mean_band(nis, 3)
    assert lo <= nis.mean() <= hi, (nis.mean(), n_eff, lo, hi)


SEEDS = range(8, 14)  # none of them a tuning (1–6), held-out (7) or reporting (2019) seed


def test_flow_nis_mean_inside_chi2_band_over_seeds():
    """Six more runs: each run's mean inside its own band, and the pooled mean inside the band of
    the summed effective sample sizes."""
    series = [flow_nis(s) for s in SEEDS]
    bands = [nis_mean_band(x, 3) for x in series]
    for seed, x, (n_eff, lo, hi) in zip(SEEDS, series, bands, strict=True):
        assert lo <= x.mean() <= hi, (seed, x.mean(), n_eff, lo, hi)
    pooled = np.concatenate(series).mean()
    lo, hi = chi2_mean_band(3, sum(b[0] for b in bands))
    assert lo <= pooled <= hi, (pooled, lo, hi)
