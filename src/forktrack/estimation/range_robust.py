"""The robust blocks' numerics on the range model (estimation/robust.py says what each block does):
IRLS weights and losses, the χ² gate's innovation variances, the leave-one-out deletion statistic
and the IRLS IEKF update, on the range model's columns as
:mod:`forktrack.estimation.column_update` holds them (scratch vector ``w``: P_oo, the model's rows
h and compact H, the information J, u and C's Cholesky factor).

IRLS (Huber / Cauchy) inside the Gauss-Newton iterations: at every iterate each range's
standardised residual ``e_l = (y_l − h_l(x)) / σ_l`` gives the weight ``w_l = ψ(e_l)/e_l`` and
the step uses ``R_l / w_l``; the line search works on the surrogate with the weights fixed, which
majorises the robust cost ``Γ_ρ = Σ 2ρ(e_l) + zᵀ(x − x⁻)_o``. Huber ``w = min(1, k/|e|)``,
``2ρ = e²`` (|e| ≤ k) or ``2k|e| − k²``; Cauchy ``w = 1/(1 + (e/c)²)``, ``2ρ = c² ln(1 + (e/c)²)``.

Leave-one-out at the least-squares solution (x̂, P̂): ``D_l = ê_l² / (R_l − H_l P̂ H_lᵀ)`` — for a
linear model exactly Γ − Γ₋ₗ, χ²(1) under the model (tests/test_robust.py checks it against
re-solving without l).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from forktrack.estimation.column_update import (
    O_POO,
    O_Z,
    O_ZS,
    STRIDE,
    THETA,
    accept_trial,
    cholesky_c,
    event_rows,
    information,
    line_search,
    newton_direction,
    prior_rows,
    range_cost,
    range_posterior,
    range_state,
)
from forktrack.estimation.motion import wrap_angle

IRLS_NONE, IRLS_HUBER, IRLS_CAUCHY = 0, 1, 2


@njit(cache=True, error_model="numpy")
def irls_weight(mode, e, k):
    """IRLS weight ψ(e)/e of a standardised residual e: Huber or Cauchy (IRLS_* codes)."""
    if mode == IRLS_HUBER:
        a = abs(e)
        return 1.0 if a <= k else k / a
    if mode == IRLS_CAUCHY:
        q = e / k
        return 1.0 / (1.0 + q * q)
    return 1.0


@njit(cache=True, error_model="numpy")
def irls_rho2(mode, e, k):
    """2ρ(e): the robust loss of a standardised residual (e² for least squares)."""
    if mode == IRLS_HUBER:
        a = abs(e)
        return e * e if a <= k else 2.0 * k * a - k * k
    if mode == IRLS_CAUCHY:
        return k * k * math.log1p((e / k) * (e / k))
    return e * e


@njit(cache=True, error_model="numpy")
def reweight(mode, kc, y, var, m, w, oh, r_eff, wts):
    """Weights of the residuals at the iterate (h in w[oh]) into ``wts`` and R_eff = R / w."""
    for j in range(m):
        e = (y[j] - w[oh + j]) / math.sqrt(var[j])
        q = irls_weight(mode, e, kc)
        if q < 1e-12:
            q = 1e-12
        wts[j] = q
        r_eff[j] = var[j] / q


@njit(cache=True, error_model="numpy")
def robust_cost(mode, kc, y, var, m, w, oh, xn, xp, cols):
    """Γ_ρ = Σ 2ρ(e_l) + zᵀ(x − x⁻)_o at the iterate (h in w[oh], z in w[O_Z])."""
    c = 0.0
    for j in range(m):
        c += irls_rho2(mode, (y[j] - w[oh + j]) / math.sqrt(var[j]), kc)
    for a in range(len(cols)):
        c += w[O_Z + a] * (xn[cols[a]] - xp[cols[a]])
    return c


@njit(cache=True, error_model="numpy")
def row_variance(w, oH, j, k, Pc, cols, start):
    """``start + H_j P H_jᵀ`` of range j (compact H row in w[oH + 4j]) with P on the columns:
    ``Pc`` None takes P_oo from the scratch, else the matrix's [cols, cols] block."""
    s = start
    for a in range(k):
        ha = w[oH + STRIDE * j + a]
        for b in range(k):
            p = w[O_POO + STRIDE * a + b] if Pc is None else Pc[cols[a], cols[b]]
            s += ha * p * w[oH + STRIDE * j + b]
    return s


@njit(cache=True, error_model="numpy")
def deletion_outlier(y, var, m, w, oh, oH, cols, P_hat):
    """The range whose deletion most reduces the minimum cost and its D_l (module docstring), at
    the solution whose rows are in w[oh], w[oH] and covariance is ``P_hat``; (−1, −1) if no range
    has leverage below 1."""
    best, best_l = -1.0, -1
    for j in range(m):
        den = var[j] - row_variance(w, oH, j, len(cols), P_hat, cols, 0.0)
        if not den > 1e-12 * var[j]:
            continue
        e = y[j] - w[oh + j]
        d = e * e / den
        if d > best:
            best = d
            best_l = j
    return best_l, best


@njit(cache=True, error_model="numpy")
def range_irls(xp, P, y, var, aux, m, consts, cols, settings, mode, kc, loo_thr, out, w_out, r_eff, w, ext):
    """IEKF update of ranges 0 … m−1 of ``y``, ``var``, ``aux`` with IRLS weights (IRLS_HUBER,
    IRLS_CAUCHY, or IRLS_NONE: plain) on the columns ``cols``; ``out`` = (x_out, P_out, ν).

    Returns ``(iterations, converged, nis, cost, loo_out)``: NIS at the prior with the nominal
    variances, ``cost`` the final Γ (plain) or Γ_ρ (IRLS); ``w_out`` the final weights. With
    ``loo_thr`` > 0 the leave-one-out test runs at the least-squares solution (the end of the plain
    phase): if the largest deletion statistic exceeds it, the kernel stops there and returns that
    range as ``loo_out`` (the caller solves again without it; the other outputs are then not the
    update's), else ``loo_out`` = −1. IRLS_NONE with ``loo_thr`` ≤ 0 is exactly
    :func:`~forktrack.estimation.column_update.range_iekf`. IRLS starts from the least-squares
    solution, so a prior far off does not make every range an outlier of the redescending Cauchy
    loss. ``ext``: None, or (one range, m = 1) its anchor offset's state index
    (column_update.extension_rows)."""
    x_out, P_out, nu_out = out
    n = xp.shape[0]
    k = len(cols)
    max_iter, tol = settings.max_iter, settings.tol
    oh, oH = prior_rows(xp, P, aux, 0, m, consts, cols, w, ext)
    gam = 0.0
    for j in range(m):
        r_eff[j] = var[j]
        w_out[j] = 1.0
        e = y[j] - w[oh + j]
        nu_out[j] = e
        gam += e * e / var[j]
    for i in range(n):
        x_out[i] = xp[i]
    nis = np.nan
    rob = gam
    phase = 0  # 0: the plain IEKF to its minimum; 1 (IRLS modes): reweighting from there
    it, converged = 0, False
    while it < max_iter:
        information(y, r_eff, 0, m, k, w, oh, oH, -1)
        if not cholesky_c(k, w):
            it = 0
            break
        pred = newton_direction(k, w)
        it += 1
        if it == 1:
            nis = gam - pred
        done = gam <= 1e-300
        if not done and phase == 0 and pred <= tol * gam:  # the plain stop rule: the full step
            for a in range(k):
                w[O_Z + a] = w[O_ZS + a]
            range_state(xp, w, O_Z, n, k, x_out)
            gam -= pred
            rob = gam
            done = True
            if mode != IRLS_NONE or loo_thr > 0.0:  # IRLS and LOO need h at the LS solution
                event_rows(x_out, aux, 0, m, consts, cols, w, oh, oH, ext)
        if not done:
            accepted, gam_n = line_search(xp, y, r_eff, aux, 0, m, consts, cols, ext, -1, gam, tol, x_out, w)
            if accepted:
                accept_trial(n, m, k, w)
                if phase == 1:
                    rob_n = robust_cost(mode, kc, y, var, m, w, oh, x_out, xp, cols)
                    rel = (rob - rob_n) / rob if rob > 0.0 else 0.0
                    rob = rob_n
                    reweight(mode, kc, y, var, m, w, oh, r_eff, w_out)
                    gam = range_cost(y, r_eff, 0, m, w, oh, O_Z, x_out, xp, cols, -1)
                else:
                    rel = (gam - gam_n) / gam
                    gam = gam_n
                    rob = gam
                done = rel < tol
            else:
                range_state(xp, w, O_Z, n, k, x_out)  # back to the iterate
                done = True
        if done:
            if phase == 0 and loo_thr > 0.0:
                range_posterior(P, n, k, w, P_out)  # P̂ of the LS solution
                loo_l, loo_d = deletion_outlier(y, var, m, w, oh, oH, cols, P_out)
                if loo_l >= 0 and loo_d > loo_thr:
                    return it, False, nis, rob, loo_l
            if mode != IRLS_NONE and phase == 0:
                phase = 1  # IRLS from the least-squares solution (h, H are there)
                reweight(mode, kc, y, var, m, w, oh, r_eff, w_out)
                gam = range_cost(y, r_eff, 0, m, w, oh, O_Z, x_out, xp, cols, -1)
                rob = robust_cost(mode, kc, y, var, m, w, oh, x_out, xp, cols)
                continue
            converged = True
            break
    if it > 0 and mode != IRLS_NONE:  # the covariance at the final iterate with the final weights
        information(y, r_eff, 0, m, k, w, oh, oH, -1)
        if not cholesky_c(k, w):
            it = 0
    if it == 0:
        for i in range(n):
            x_out[i] = xp[i]
            for c in range(n):
                P_out[i, c] = P[i, c]
        return 0, False, nis, rob, -1
    range_posterior(P, n, k, w, P_out)
    x_out[THETA] = wrap_angle(x_out[THETA])
    return it, converged, nis, rob, -1
