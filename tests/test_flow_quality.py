"""Flow rows weighted by their PX4Flow quality and screened for outliers
(forktrack.estimation.models.flow_quality, prepare_flow)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2, norm

from forktrack.campaign import run_seed_sequence
from forktrack.errors import ForktrackError
from forktrack.estimation import LocatorConfig
from forktrack.estimation import observations as obs
from forktrack.estimation.models.builtin import prepare_flow
from forktrack.estimation.models.flow_quality import (
    FlowOutlierScreen,
    flow_velocity_variance,
    screen_flow_outliers,
)
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run


def test_variance_law_by_hand():
    cfg = LocatorConfig(flow_velocity_sigma_mps=0.01, flow_angular_sigma_rad=1e-3)
    # q = 100, h = 0.5 m, Δt = 0.05 s: σ_θ = 1e-3 · 2.55 rad, σ_u = σ_θ · 10 = 0.0255 m/s
    var = flow_velocity_variance(np.array([100, 255]), np.array([0.5, 0.5]), np.array([0.05, 0.05]), cfg)
    np.testing.assert_allclose(var, [1e-4 + 0.0255**2, 1e-4 + 0.01**2], rtol=1e-12)
    half = dataclasses.replace(cfg, flow_quality_exponent=0.5)
    np.testing.assert_allclose(
        flow_velocity_variance(100, 1.0, 0.1, half), 1e-4 + (1e-3 * 2.55**0.5 * 10) ** 2
    )
    # with the measured velocity the sonar term (u_c σ_h / h)² joins per component: u = (1, 0) m/s,
    # σ_h 2 mm, h 0.5 m → 1.6e-5 m²/s² on u_x only
    per = flow_velocity_variance(
        np.array([255]), np.array([0.5]), np.array([0.05]), cfg, u=np.array([[1.0, 0.0]])
    )
    np.testing.assert_allclose(per, [[2e-4 + 1.6e-5, 2e-4]], rtol=1e-12)
    off = dataclasses.replace(cfg, flow_angular_sigma_rad=0.0)
    np.testing.assert_allclose(flow_velocity_variance(np.array([3, 200]), 0.5, 0.05, off), [1e-4, 1e-4])


def test_negative_quality_law_parameters_are_refused():
    for name in ("flow_angular_sigma_rad", "flow_quality_exponent", "flow_outlier_sigmas"):
        with pytest.raises(ForktrackError, match=name):
            LocatorConfig(**{name: -1.0})


@pytest.fixture(scope="module")
def run_b():
    loaded = load_scenario("scenario-b")
    return loaded.scenario, simulate_run(loaded, run_seed_sequence(5, loaded.name, 0))


def truth_residuals(scn, run, cfg):
    """Prepared rows and their velocity residuals y − h(true state) at the processing stamps."""
    rows = prepare_flow(run.flow, cfg, {})
    tr = run.truth
    i = np.clip(np.searchsorted(tr.t_s, rows.t_s - 1e-6), 0, len(tr) - 1)
    y = rows.y.reshape(-1, 3)
    res = np.empty((len(rows), 2))
    for k, j in enumerate(i):
        x = np.array([tr.x_m[j], tr.y_m[j], tr.vx_mps[j], tr.vy_mps[j], tr.ax_mps2[j], tr.ay_mps2[j],
                      tr.yaw_rad[j], tr.omega_radps[j]])  # fmt: skip
        res[k] = (y[k] - obs.flow_h(x, cfg.flow_lever_arm_m, rows.aux[3 * k, 0]))[:2]
    return rows, res


def test_variance_law_explains_the_simulated_camera_per_quality(run_b):
    """With σ_0 → 0 and the camera's own σ_255, the residuals at the true state, normalised by the
    law's σ(q), have unit variance on the good floor and on the glossy strip alike (χ² bands of
    the sums of squares; outlier rows — |z| > 6 — excluded, they are the screen's job)."""
    scn, run = run_b
    f = scn.sensors.flow
    cfg = dataclasses.replace(
        locator_config_for(scn), flow_velocity_sigma_mps=1e-6, flow_angular_sigma_rad=f.noise_sigma_rad,
        flow_outlier_sigmas=0.0,
    )  # fmt: skip
    rows, res = truth_residuals(scn, run, cfg)
    q = run.flow.quality[rows.source[::3]]
    z = res / np.sqrt(rows.var[::3])[:, None]
    clean = np.max(np.abs(z), axis=1) < 6
    for band in (q >= 150, (q < 120) & (q >= f.fail_below_quality)):
        zz = z[band & clean].ravel()
        assert zz.size > 100
        lo, hi = chi2.ppf([0.0005, 0.9995], zz.size)
        # the law's σ at the median quality differs between the bands by > 2x, so a law without
        # quality could not pass both
        assert lo <= np.sum(zz**2) <= 1.15 * hi, (zz.size, np.sum(zz**2), lo, hi)


def test_quality_threshold_drops_and_counts(run_b):
    scn, run = run_b
    cfg = dataclasses.replace(locator_config_for(scn), flow_min_quality=90, flow_outlier_sigmas=0.0)
    counts = {}
    rows = prepare_flow(run.flow, cfg, counts)
    low = int(np.count_nonzero(run.flow.quality < 90))
    assert low > 50 and counts["flow_low_quality"] == low
    assert len(rows) == len(run.flow) - low and counts["flow_outliers"] == 0
    assert np.all(run.flow.quality[rows.source[::3]] >= 90)


def test_screen_rejects_the_simulated_outliers_and_little_else(run_b):
    scn, run = run_b
    base = locator_config_for(scn)
    # outliers judged against the camera's own noise (σ_0 → 1 mm/s), the screen run as shipped
    camera = dataclasses.replace(base, flow_outlier_sigmas=0.0, flow_velocity_sigma_mps=1e-3)
    rows_off, res = truth_residuals(scn, run, camera)
    counts = {}
    rows_on = prepare_flow(run.flow, base, counts)
    kept = np.isin(rows_off.source[::3], rows_on.source[::3])
    z = np.max(np.abs(res) / np.sqrt(rows_off.var[::3])[:, None], axis=1)
    outlier = z > 6
    assert outlier.sum() > 20
    assert counts["flow_outliers"] == np.count_nonzero(~kept)
    assert np.count_nonzero(outlier & ~kept) >= 0.65 * outlier.sum()
    # good rows rejected: at most twice the nominal false-alarm rate of an n-σ test on two Gaussian
    # components, 1 − (1 − 2 Q(n))² (the excess: the line's prediction error in manoeuvres). With
    # the calibrated σ_0 (3.3 mm/s) and the tuned n = 2.27 that is 4.6 %, bound 9.2 %: 44 of 1277
    # here (3.4 %; 35 of 37 outliers caught). The previous 4 σ on a Var over-stated by σ_0 = 15 mm/s
    # rejected 7 of 1287.
    n = base.flow_outlier_sigmas
    nominal = 1 - (1 - 2 * norm.sf(n)) ** 2
    assert np.count_nonzero(~outlier & ~kept) <= 2 * nominal * np.count_nonzero(~outlier)


def test_screen_on_a_synthetic_ramp():
    """u_x ramps with an acceleration step, u_y constant, σ 0.01 m/s: the 8 rows given a 0.3 m/s
    error (30 σ) are the rejected ones, and only they; the same rows one at a time agree; after
    a gap longer than the restart gap the first row is accepted whatever it is."""
    rng = np.random.default_rng(3)
    t = np.arange(200) * 0.05
    ux = np.where(t < 5, 0.5 * t, 2.5 + 1.0 * (t - 5))  # 0.5 → 1.0 m/s² at t = 5 s
    u = np.column_stack([ux, np.full(t.size, 0.2)]) + 0.01 * rng.standard_normal((t.size, 2))
    bad = np.array([20, 47, 48, 99, 101, 130, 160, 190])
    u[bad, bad % 2] += np.where(bad % 3 == 0, 0.3, -0.3)
    var = np.full(t.size, 1e-4)
    cfg = LocatorConfig()
    keep = screen_flow_outliers(t, u, var, cfg)
    np.testing.assert_array_equal(np.flatnonzero(~keep), bad)
    screen = FlowOutlierScreen(cfg)
    np.testing.assert_array_equal([screen.accept(t[k], u[k], var[k]) for k in range(t.size)], keep)
    assert screen.accept(t[-1] + 1.0, np.array([50.0, -50.0]), 1e-4)
    off = screen_flow_outliers(t, u, var, dataclasses.replace(cfg, flow_outlier_sigmas=0.0))
    assert off.all()
