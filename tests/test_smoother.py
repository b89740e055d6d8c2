"""The RTS smoother (forktrack.estimation.smoother) against an independent batch least-squares
solution of a linear-Gaussian problem, and on the locator's own passes."""

from __future__ import annotations

import numpy as np
import pytest

from forktrack.errors import ForktrackError
from forktrack.estimation import Estimate, LocatorConfig, ObsKind, iekf_update, predict, run_locator
from forktrack.estimation.motion import process_noise, transition_matrix
from forktrack.estimation.smoother import smooth
from forktrack.scenario import load_scenario

JERK, YAW_Q = 0.3, 0.2


def _filter_pass(seed=3, n=25, dt=0.1, split=10):
    """Linear position + heading fixes through the IEKF (exact for linear h); the fix at step
    ``split`` arrives as two events sharing its stamp (x first, then y and θ)."""
    rng = np.random.default_rng(seed)
    H = np.zeros((3, 8))
    H[0, 0] = H[1, 1] = H[2, 6] = 1.0
    r_var = np.array([0.2, 0.3, 0.05]) ** 2
    x0 = np.array([1.0, 2.0, 0.5, -0.3, 0.0, 0.0, 0.2, 0.05])
    P0 = np.diag([1.0, 1.0, 0.5, 0.5, 0.2, 0.2, 0.3, 0.1])
    truth = x0 + rng.normal(0, np.sqrt(np.diag(P0)))
    ys, states, covs, stamps = [], [], [], []
    x, P = x0.copy(), P0.copy()
    for k in range(n):
        if k:
            w = rng.multivariate_normal(np.zeros(8), process_noise(dt, JERK, YAW_Q))
            truth = transition_matrix(dt) @ truth + w
            x, P = predict(x, P, dt, JERK, YAW_Q)
        y = H @ truth + rng.normal(0, np.sqrt(r_var))
        ys.append(y)
        parts = [(slice(0, 1),), (slice(1, 3),)] if k == split else [(slice(0, 3),)]
        for (s,) in parts:
            u = iekf_update(x, P, y[s], r_var[s], ObsKind.LINEAR, lin_H=H[s])
            x, P = u.x, u.P
            states.append(x)
            covs.append(P)
            stamps.append(k * dt)
    return np.array(stamps), np.array(states), np.array(covs), np.array(ys), H, r_var, x0, P0


def _estimate(t, state, P) -> Estimate:
    n = t.shape[0]
    z = np.zeros(n)
    return Estimate(t, state[:, 0], state[:, 1], state[:, 6], P[:, 0, 0], P[:, 0, 1], P[:, 1, 1],
                    np.zeros(n, np.int64), np.ones(n, np.int64), np.ones(n, bool), z, state, {}, P=P,
                    process_noise=(JERK**2, YAW_Q))  # fmt: skip


def _batch_least_squares(ys, H, r_var, x0, P0, dt):
    """argmin over all states of the prior, dynamics and measurement costs; and the inverse of
    its information matrix (the smoothed covariances)."""
    n = ys.shape[0]
    Lam = np.zeros((8 * n, 8 * n))
    b = np.zeros(8 * n)
    P0i = np.linalg.inv(P0)
    Lam[:8, :8] += P0i
    b[:8] += P0i @ x0
    Ri = np.diag(1 / r_var)
    F, Qi = transition_matrix(dt), np.linalg.inv(process_noise(dt, JERK, YAW_Q))
    for k in range(n):
        s = slice(8 * k, 8 * k + 8)
        Lam[s, s] += H.T @ Ri @ H
        b[s] += H.T @ Ri @ ys[k]
        if k:
            p = slice(8 * (k - 1), 8 * k)
            Lam[s, s] += Qi
            Lam[p, p] += F.T @ Qi @ F
            Lam[s, p] -= Qi @ F
            Lam[p, s] -= F.T @ Qi
    cov = np.linalg.inv(Lam)
    X = np.linalg.solve(Lam, b).reshape(n, 8)
    return X, np.array([cov[8 * k : 8 * k + 8, 8 * k : 8 * k + 8] for k in range(n)])


def test_rts_equals_batch_least_squares():
    t, state, P, ys, H, r_var, x0, P0 = _filter_pass()
    sm = smooth(_estimate(t, state, P))
    X, C = _batch_least_squares(ys, H, r_var, x0, P0, 0.1)
    row_of_step = np.concatenate([np.arange(11), np.arange(11, 25) + 1])  # step 10 has two rows
    np.testing.assert_allclose(sm.state[row_of_step], X, atol=1e-8)
    np.testing.assert_allclose(sm.P[row_of_step], C, atol=1e-9)
    np.testing.assert_allclose(sm.state[10], sm.state[11], atol=1e-12)  # same stamp, same state
    # the last row is the filter's; earlier rows are more certain than filtered
    np.testing.assert_array_equal(sm.state[-1], state[-1])
    assert np.all(sm.cov_xx[:-1] <= P[:-1, 0, 0] + 1e-15) and sm.cov_xx[5] < 0.9 * P[5, 0, 0]


@pytest.fixture(scope="module")
def run_a2(tmp_path_factory):
    from forktrack.campaign import correct_range_bias
    from forktrack.channel import get_profile
    from forktrack.cli import main
    from forktrack.io.run_dir import read_run_dir

    out = tmp_path_factory.mktemp("smooth") / "run-a"
    assert main(["simulate", "scenario-a", "--seed", "2", "--out", str(out)]) == 0
    inp = read_run_dir(out)
    cfg = LocatorConfig(tag_z_m=inp.meta["tag_z_m"], flow_lever_arm_m=tuple(inp.meta["flow_lever_arm_m"]))
    return inp, cfg, correct_range_bias(inp.ranges, get_profile(inp.meta["profile"]))


PLAIN_UWB_IN_NLOS = (
    "plain uwb takes scenario A's NLOS-hard ranges as they come; with the jerk calibrated for "
    "consistency (1.03 instead of the MAE-tuned 0.203) the smoothed track follows them: mean error "
    "0.70 -> 1.00 m, p99 7.6 -> 14.9 m on this run (0.61 -> 0.56 m at jerk 0.203)"
)


@pytest.mark.parametrize(
    "config", [pytest.param("uwb", marks=pytest.mark.xfail(strict=True, reason=PLAIN_UWB_IN_NLOS)),
               "uwb+imu+flow+nlos"],
)  # fmt: skip
def test_smoother_on_the_locator(run_a2, config):
    from forktrack.metrics import position_errors

    inp, cfg, ranges = run_a2
    tr = inp.truth
    est = run_locator(inp.anchors, ranges, inp.imu, inp.flow, config, cfg, keep_covariance=True)
    sm = smooth(est)
    assert sm.counts["smoother_not_pd"] == 0
    e_f, _ = position_errors(est.t_s, est.x_m, est.y_m, tr.t_s, tr.x_m, tr.y_m)
    e_s, _ = position_errors(sm.t_s, sm.x_m, sm.y_m, tr.t_s, tr.x_m, tr.y_m)
    assert np.mean(e_s) < np.mean(e_f), config


def test_smoother_needs_the_covariances(run_a2):
    inp, cfg, ranges = run_a2
    with pytest.raises(ForktrackError, match="keep_covariance"):
        smooth(run_locator(inp.anchors, ranges, None, None, "uwb", cfg))


def test_smoother_uses_the_inflated_prior_of_a_reopened_track():
    """A robust run whose lost-track monitor re-opens the track (scenario A, seed 2, uwb+nlos):
    the filter inflated those priors (Estimate.prior_inflation > 1), and a smoother that ignored
    it pulled the track back onto the lost one (mean error 2.0 m smoothed against 0.45 m
    filtered); with the filter's priors the smoothed error stays near the filtered one."""
    import forktrack.campaign as campaign
    from forktrack.locator_config import locator_config_for

    run = campaign.simulate_replay("scenario-a", 0, 2)
    ranges = campaign.correct_range_bias(run.ranges, run.profile)
    cfg = locator_config_for(load_scenario("scenario-a").scenario)
    est = run_locator(run.anchors, ranges, run.imu, run.flow, "uwb+nlos", cfg, keep_covariance=True)
    assert np.count_nonzero(est.prior_inflation > 1.0) > 0
    sm = smooth(est)

    def mean_error(e):
        tr = run.truth
        ok = (tr.t_s >= e.t_s[0]) & (tr.t_s <= e.t_s[-1])
        x, y = np.interp(tr.t_s, e.t_s, e.x_m), np.interp(tr.t_s, e.t_s, e.y_m)
        return float(np.mean(np.hypot(x - tr.x_m, y - tr.y_m)[ok]))

    assert mean_error(sm) < 1.25 * mean_error(est), (mean_error(sm), mean_error(est))
