"""Rauch–Tung–Striebel smoothing of a filter pass (``forktrack locate --smooth``).

The motion model is linear (:mod:`forktrack.estimation.motion`: x⁻ = F(dt) x, P⁻ = F P Fᵀ + Q(dt)),
so the smoother needs only the filter's posteriors (x_k, P_k) and the stamps: between output
rows k and k+1 (dt = t_{k+1} − t_k ≥ 0; F = I and Q = 0 for dt = 0, events sharing a stamp)

    x⁻_{k+1} = F x_k,   P⁻_{k+1} = F P_k Fᵀ + Q
    C_k = P_k Fᵀ (P⁻_{k+1})⁻¹                      (a Cholesky solve, no inverse)
    xˢ_k = x_k + C_k (xˢ_{k+1} − x⁻_{k+1})         (θ difference wrapped to (−π, π])
    Pˢ_k = P_k + C_k (Pˢ_{k+1} − P⁻_{k+1}) C_kᵀ

backwards from xˢ_N = x_N. Every configuration works, robust ones included: what the update did
with each range (rejected, down-weighted, IRLS) is in the posteriors. Where a robust update
re-opened a lost track it inflated its prior's position variances (P⁻ ← D P⁻ D, D = diag(√α,
√α, 1, …); ``Estimate.prior_inflation``); the smoother uses that prior too — the inflation acts as
extra process noise on the step into that row (F P_k, the cross-covariance, is unchanged), so
the smoothed track is not pulled back onto the lost one. For a linear-Gaussian
problem the result is the batch least-squares solution over the whole pass (tests/test_smoother.py).
The estimate must carry its full covariances (``run_locator(..., keep_covariance=True)``) and the
process noise it was run with (``Estimate.process_noise``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from forktrack.errors import ForktrackError
from forktrack.estimation.linalg import chol_solve, cholesky
from forktrack.estimation.locator import Estimate
from forktrack.estimation.motion import (
    RANGE_BIAS,
    inflate_position,
    predict_inplace,
    transition_rows,
    wrap_angle,
)


@njit(cache=True, error_model="numpy")
def rts_kernel(t, x, P, q_lin, q_ang, q_bias, infl, xs, Ps):
    """Backward RTS pass over posteriors x (n, 8), P (n, 8, 8) at stamps t (n,) into xs, Ps;
    ``infl`` (n,) the filter's lost-track inflation of each row's prior (module docstring).
    Returns the number of steps whose predicted covariance was not positive definite (those
    rows keep their filtered values)."""
    n = t.shape[0]
    n_bad = 0
    xs[n - 1] = x[n - 1]
    Ps[n - 1] = P[n - 1]
    ns = x.shape[1]
    xp = np.zeros(ns)
    Pp = np.zeros((ns, ns))
    FP = np.zeros((ns, ns))
    L = np.zeros((ns, ns))
    C = np.zeros((ns, ns))
    col = np.zeros(ns)
    d = np.zeros(ns)
    D = np.zeros((ns, ns))
    for k in range(n - 2, -1, -1):
        dt = t[k + 1] - t[k]
        xp[:] = x[k]
        Pp[:, :] = P[k]
        if dt > 0.0:
            predict_inplace(xp, Pp, dt, q_lin, q_ang, q_bias)
        if infl[k + 1] > 1.0:  # the prior the filter used: P⁻ ← D P⁻ D
            inflate_position(Pp, infl[k + 1], Pp)
        # F P_k: apply F to the rows of P_k (predict with zero noise on P_k's columns)
        FP[:, :] = P[k]
        transition_rows(FP, dt, q_bias)
        if not cholesky(Pp, L, ns):
            xs[k] = x[k]
            Ps[k] = P[k]
            n_bad += 1
            continue
        # C_kᵀ = (P⁻)⁻¹ F P_k, column by column
        for j in range(ns):
            for i in range(ns):
                col[i] = FP[i, j]
            chol_solve(L, ns, col, col)
            for i in range(ns):
                C[j, i] = col[i]
        for i in range(ns):
            d[i] = xs[k + 1, i] - xp[i]
        d[6] = wrap_angle(d[6])
        for i in range(ns):
            s = x[k, i]
            for j in range(ns):
                s += C[i, j] * d[j]
            xs[k, i] = s
        xs[k, 6] = wrap_angle(xs[k, 6])
        for i in range(ns):
            for j in range(ns):
                D[i, j] = Ps[k + 1, i, j] - Pp[i, j]
        for i in range(ns):
            for j in range(ns):
                s = P[k, i, j]
                for a in range(ns):
                    ca = C[i, a]
                    for b in range(ns):
                        s += ca * D[a, b] * C[j, b]
                Ps[k, i, j] = s
        for i in range(ns):
            for j in range(i + 1, ns):
                v = 0.5 * (Ps[k, i, j] + Ps[k, j, i])
                Ps[k, i, j] = v
                Ps[k, j, i] = v
    return n_bad


def smooth(est: Estimate) -> Estimate:
    """The RTS-smoothed estimate (same rows; state, covariances, position and yaw columns
    replaced; ``counts['smoother_not_pd']`` steps skipped for a non-positive-definite prior)."""
    if est.P is None or est.process_noise is None:
        reason = "smoothing needs the filter's covariances: run_locator(..., keep_covariance=True)"
        raise ForktrackError(reason)
    if est.layout.anchor_offsets:
        reason = ("the RTS smoother does not model the anchor offsets' transition (applied inside "
                  "the range update, estimation/anchor_offsets.py): smooth a run without them")  # fmt: skip
        raise ForktrackError(reason, field="estimate_anchor_offsets")
    n = len(est)
    if n == 0:
        return est
    x = np.ascontiguousarray(est.state, float)
    P = np.ascontiguousarray(est.P, float)
    xs = np.zeros_like(x)
    Ps = np.zeros_like(P)
    q_lin, q_ang, q_bias = (*est.process_noise, 0.0)[:3]
    q_bias = q_bias if isinstance(q_bias, tuple) else float(q_bias)  # motion.AugmentedNoise or q_b
    t = np.ascontiguousarray(est.t_s, float)
    infl = np.ones(n) if est.prior_inflation is None else np.ascontiguousarray(est.prior_inflation, float)
    n_bad = rts_kernel(t, x, P, float(q_lin), float(q_ang), q_bias, infl, xs, Ps)
    counts = dict(est.counts, smoother_not_pd=int(n_bad))
    if est.range_bias_m is not None:
        est = dataclasses.replace(
            est,
            range_bias_m=xs[:, RANGE_BIAS].copy(),
            range_bias_sigma_m=np.sqrt(Ps[:, RANGE_BIAS, RANGE_BIAS]),
        )
    return dataclasses.replace(
        est, state=xs, P=Ps, x_m=xs[:, 0].copy(), y_m=xs[:, 1].copy(), yaw_rad=xs[:, 6].copy(),
        cov_xx=Ps[:, 0, 0].copy(), cov_xy=Ps[:, 0, 1].copy(), cov_yy=Ps[:, 1, 1].copy(), counts=counts,
    )  # fmt: skip
