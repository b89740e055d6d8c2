"""Iterated extended Kalman filter update (paper eqs. 12–18) as a pure function.

Symbols (FilterPy style; x, P, F, Q in :mod:`forktrack.estimation.motion`, h, H, R in
:mod:`forktrack.estimation.observations`): ``x⁻, P⁻`` the prior (predicted) state and covariance,
``y`` the measurement, ``S = H P⁻ Hᵀ + R`` the innovation covariance, ``K = P⁻ Hᵀ S⁻¹`` the gain,
``ν = y − h(x⁻)`` the innovation, ``NIS = νᵀ S⁻¹ ν`` its normalised squared size.

The update is Gauss-Newton on the MAP cost

    Γ(x) = (y − h(x))ᵀ R⁻¹ (y − h(x)) + (x⁻ − x)ᵀ P⁻⁻¹ (x⁻ − x)

(eq. 18 with the *prior* covariance in the second term — see docs/fidelity.md). Iteration i
linearises at xᵢ (Hᵢ = H(xᵢ)), Kᵢ = P⁻Hᵢᵀ(HᵢP⁻Hᵢᵀ + R)⁻¹ (eq. 15), direction
vᵢ = x⁻ − xᵢ + Kᵢ(y − h(xᵢ) − Hᵢ(x⁻ − xᵢ)) (eq. 14) and xᵢ₊₁ = xᵢ + µ vᵢ (eq. 13). µ restarts at 1
every iteration and is halved (the step re-tried) while Γ does not decrease (at most
:data:`MAX_HALVINGS` times). The loop stops when Γ's relative decrease is below ``tol``, when no
halved step decreases Γ (a numerical minimum), or after ``max_iter`` linearisations.

Implementation notes:

- every iterate is kept as ``xᵢ = x⁻ + P⁻ gᵢ``. Then ``vᵢ = P⁻(Hᵢᵀwᵢ − gᵢ)`` with
  ``wᵢ = Sᵢ⁻¹(y − h(xᵢ) + HᵢP⁻gᵢ)``, ``g ← (1 − µ) g + µ Hᵢᵀwᵢ``, and the prior term of Γ is
  ``gᵀP⁻g`` — no inverse of P⁻ is ever formed (only Cholesky solves with the m×m S);
- the iterates are not wrapped (h uses only cos/sin of θ, and x − x⁻ stays the true step);
  the final θ is wrapped to (−π, π]; residuals of angle measurements are wrapped;
- the covariance uses the last linearisation (the one the accepted step was computed from) in
  Joseph form, ``P = (I − KH)P⁻(I − KH)ᵀ + KRKᵀ``, evaluated as ``A = P⁻ − K(HP⁻)``,
  ``P = A − (AHᵀ)Kᵀ + K R Kᵀ``; with ``max_iter=1`` the result is exactly the EKF;
- ``iterations`` counts linearisations; a linear h therefore reports 2 (the second one confirms
  that Γ no longer decreases) although the first step already lands on the solution;
- NIS is evaluated at the prior linearisation (i = 0), where the innovation is Gaussian under
  the filter's own model: ``ν = y − h(x⁻)``, ``S = H(x⁻) P⁻ H(x⁻)ᵀ + R``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from forktrack.estimation.observations import (
    N_STATE,
    ObsKind,
    model_args,
    obs_cols,
    obs_eval,
    residual,
    wrap_angle,
)

#: largest number of step halvings per iteration (µ ≥ 2⁻¹²).
MAX_HALVINGS = 12


@dataclass(frozen=True)
class UpdateResult:
    """Posterior of one update plus its diagnostics."""

    x: np.ndarray  #: posterior state (8,)
    P: np.ndarray  #: posterior covariance (8, 8)
    iterations: int  #: linearisations used
    converged: bool  #: stopped by the Γ criterion rather than by max_iter
    innovation: np.ndarray  #: ν = y − h(x⁻) (m,), angle components wrapped
    nis: float  #: νᵀ S⁻¹ ν at the prior linearisation


@njit(cache=True, error_model="numpy")
def make_work(max_m):
    """Preallocated work arrays for :func:`iekf_kernel` (rows up to ``max_m``)."""
    n = N_STATE
    return (
        np.zeros(max_m), np.zeros((max_m, n)), np.zeros(max_m), np.zeros((max_m, n)),  # h H hn Hn
        np.zeros((max_m, n)), np.zeros((max_m, max_m)), np.zeros((max_m, max_m)), np.zeros(max_m),  # HP S L w
        np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),  # g gn xc xn Hᵀw
        np.zeros((n, max_m)), np.zeros((n, n)), np.zeros((n, max_m)),  # K A B
        np.zeros(n, dtype=np.int64),  # cols
    )  # fmt: skip


@njit(cache=True, error_model="numpy", inline="always")
def cholesky(S, L, m):
    """Lower Cholesky factor of the leading m×m block of S into L; False if not positive definite."""
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, m):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@njit(cache=True, error_model="numpy", inline="always")
def chol_solve(L, m, b, out):
    """out = (L Lᵀ)⁻¹ b (forward then back substitution); ``out`` may alias ``b``."""
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * out[k]
        out[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, m):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]


@njit(cache=True, error_model="numpy", inline="always")
def _innovation_cov(H, cols, nc, P, r_var, m, HP, S):
    """HP = H P (m×8) and S = HP Hᵀ + R (m×m), H compact on the columns ``cols[:nc]``."""
    for j in range(m):
        for k in range(N_STATE):
            HP[j, k] = 0.0
        for c in range(nc):
            hjc = H[j, c]
            q = cols[c]
            for k in range(N_STATE):
                HP[j, k] += hjc * P[q, k]
    for j in range(m):
        for i in range(j + 1):
            s = 0.0
            for c in range(nc):
                s += HP[j, cols[c]] * H[i, c]
            S[j, i] = s
            S[i, j] = s
        S[j, j] += r_var[j]


@njit(cache=True, error_model="numpy", inline="always")
def _cost(kind, y, h, r_var, m, g, xn, xp):
    """Γ = Σ (y − h)²/r + gᵀ(x − x⁻), where x − x⁻ = P⁻ g."""
    c = 0.0
    for j in range(m):
        e = residual(kind, j, y[j] - h[j])
        c += e * e / r_var[j]
    for k in range(N_STATE):
        c += g[k] * (xn[k] - xp[k])
    return c


@njit(cache=True, error_model="numpy", inline="always")
def _joseph(P, H, cols, nc, HP, L, r_var, m, K, A, B, P_out):
    """P_out = (I − KH)P(I − KH)ᵀ + K R Kᵀ with K = (S⁻¹ HP)ᵀ from the factor L of S."""
    n = N_STATE
    for k in range(n):
        for j in range(m):
            K[k, j] = HP[j, k]
        chol_solve(L, m, K[k], K[k])
    for i in range(n):
        for k in range(n):
            s = P[i, k]
            for j in range(m):
                s -= K[i, j] * HP[j, k]
            A[i, k] = s
    for i in range(n):
        for j in range(m):
            s = 0.0
            for c in range(nc):
                s += A[i, cols[c]] * H[j, c]
            B[i, j] = s
    for i in range(n):
        for k in range(i + 1):
            s = A[i, k]
            for j in range(m):
                s += K[k, j] * (K[i, j] * r_var[j] - B[i, j])
            P_out[i, k] = s
    for i in range(n):
        for k in range(i + 1, n):
            P_out[i, k] = P_out[k, i]


@njit(cache=True, error_model="numpy", inline="always")
def _step(kind, y, h, H, cols, nc, P, r_var, m, g, HP, S, L, w):
    """Linearise at the current iterate: HP, S, L, w = S⁻¹(y − h + HP g). False if S is not PD."""
    _innovation_cov(H, cols, nc, P, r_var, m, HP, S)
    if not cholesky(S, L, m):
        return False
    for j in range(m):
        s = residual(kind, j, y[j] - h[j])
        for k in range(N_STATE):
            s += HP[j, k] * g[k]
        w[j] = s
    chol_solve(L, m, w, w)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _start(kind, xp, y, r_var, m, h, g, xc, nu_out):
    """Iterate 0 = the prior (g = 0); ν = y − h(x⁻) into nu_out; returns Γ(x⁻)."""
    for k in range(N_STATE):
        g[k] = 0.0
        xc[k] = xp[k]
    gam = 0.0
    for j in range(m):
        nu_out[j] = residual(kind, j, y[j] - h[j])
        gam += nu_out[j] * nu_out[j] / r_var[j]
    return gam


@njit(cache=True, error_model="numpy", inline="always")
def _line_search(kind, y, xp, P, r_var, m, g, htw, gam, tol, anchors, rows, tag_z, lever, flow_dt, lin_H,
                 gn, xn, hn, Hn):  # fmt: skip
    """Try g ← (1 − µ)g + µHᵀw for µ = 1, ½, ¼, … until Γ decreases; returns (accepted, Γ_new).
    A change of Γ within ``tol`` relative (either sign) ends the search; it is accepted if ≤."""
    mu = 1.0
    gam_n = gam
    for _ in range(MAX_HALVINGS + 1):
        for k in range(N_STATE):
            gn[k] = (1.0 - mu) * g[k] + mu * htw[k]
        for k in range(N_STATE):
            s = xp[k]
            for q in range(N_STATE):
                s += P[k, q] * gn[q]
            xn[k] = s
        obs_eval(kind, xn, m, anchors, rows, tag_z, lever, flow_dt, lin_H, hn, Hn)
        gam_n = _cost(kind, y, hn, r_var, m, gn, xn, xp)
        if gam_n < gam or gam_n - gam <= tol * gam:
            return gam_n <= gam, gam_n
        mu *= 0.5
    return False, gam_n


@njit(cache=True, error_model="numpy", inline="always")
def _ht_w(H, cols, nc, w, m, out):
    """out = Hᵀ w (8,) for the compact H."""
    for k in range(N_STATE):
        out[k] = 0.0
    for c in range(nc):
        s = 0.0
        for j in range(m):
            s += H[j, c] * w[j]
        out[cols[c]] = s


@njit(cache=True, error_model="numpy")
def iekf_kernel(xp, P, y, r_var, m, kind, anchors, rows, tag_z, lever, flow_dt, lin_H, max_iter, tol,
                x_out, P_out, nu_out, work):  # fmt: skip
    """IEKF update into ``x_out`` (8,), ``P_out`` (8, 8), ``nu_out`` (≥ m,).

    Returns ``(iterations, converged, nis)``; on a non-positive-definite S the prior is returned
    with ``iterations = 0``.
    """
    h, H, hn, Hn, HP, S, L, w, g, gn, xc, xn, htw, K, A, B, cols = work
    nc = obs_cols(kind, cols)
    obs_eval(kind, xp, m, anchors, rows, tag_z, lever, flow_dt, lin_H, h, H)
    gam = _start(kind, xp, y, r_var, m, h, g, xc, nu_out)
    it, converged, nis, last_in_n = 0, False, np.nan, False
    while it < max_iter:
        if not _step(kind, y, h, H, cols, nc, P, r_var, m, g, HP, S, L, w):
            it = 0  # S not positive definite (corrupt P): keep the prior
            break
        it += 1
        last_in_n = False
        if it == 1:
            nis = 0.0
            for j in range(m):
                nis += nu_out[j] * w[j]
        if gam <= 1e-300:
            converged = True
            break
        _ht_w(H, cols, nc, w, m, htw)
        accepted, gam_n = _line_search(kind, y, xp, P, r_var, m, g, htw, gam, tol, anchors, rows, tag_z,
                                       lever, flow_dt, lin_H, gn, xn, hn, Hn)  # fmt: skip
        if not accepted:
            converged = True
            break
        rel = (gam - gam_n) / gam
        g, gn, xc, xn, h, hn, H, Hn = gn, g, xn, xc, hn, h, Hn, H
        last_in_n = True
        gam = gam_n
        if rel < tol:
            converged = True
            break
    if it == 0:
        x_out[:] = xp
        P_out[:, :] = P
        return 0, False, nis
    _joseph(P, Hn if last_in_n else H, cols, nc, HP, L, r_var, m, K, A, B, P_out)
    x_out[:] = xc
    x_out[6] = wrap_angle(x_out[6])
    return it, converged, nis


def iekf_update(
    x_prior: np.ndarray,
    P_prior: np.ndarray,
    y: np.ndarray,
    R: np.ndarray,
    kind: ObsKind | int,
    *,
    anchors_xyz: np.ndarray | None = None,
    tag_z_m: float = 1.5,
    lever_arm_m: tuple[float, float] = (0.0, 1.0),
    flow_dt_s: float = 0.1,
    lin_H: np.ndarray | None = None,
    max_iter: int = 50,
    tol: float = 1e-4,
) -> UpdateResult:
    """One IEKF update of ``(x⁻, P⁻)`` with measurement ``y`` of model ``kind``.

    ``R`` is the measurement covariance: its diagonal of variances (m,) or a diagonal (m, m)
    matrix. Model parameters: ``anchors_xyz`` (m, 3) one anchor per range (RANGE), ``tag_z_m``,
    ``lever_arm_m`` and ``flow_dt_s`` (FLOW), ``lin_H`` (m, 8) (LINEAR). The inputs are not
    modified.
    """
    m, anchors, rows, tag_z, lever, flow_dt, lin = model_args(
        kind, anchors_xyz=anchors_xyz, tag_z_m=tag_z_m, lever_arm_m=lever_arm_m, flow_dt_s=flow_dt_s,
        lin_H=lin_H,
    )  # fmt: skip
    r_var = _diag_variances(R, m)
    y = np.ascontiguousarray(y, dtype=float).reshape(-1)
    if y.shape[0] != m:
        raise ValueError(f"measurement has {y.shape[0]} components, the model has {m}")
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    x_out = np.zeros(N_STATE)
    P_out = np.zeros((N_STATE, N_STATE))
    nu = np.zeros(m)
    xp = np.ascontiguousarray(x_prior, dtype=float)
    Pp = np.ascontiguousarray(P_prior, dtype=float)
    it, conv, nis = iekf_kernel(
        xp, Pp, y, r_var, m, int(kind), anchors, rows, tag_z, lever, flow_dt, lin, int(max_iter),
        float(tol), x_out, P_out, nu, make_work(m),
    )  # fmt: skip
    return UpdateResult(x_out, P_out, int(it), bool(conv), nu, float(nis))


def _diag_variances(R: np.ndarray, m: int) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        if R.shape != (m, m) or np.any(R - np.diag(np.diag(R))):
            raise ValueError("R must be a diagonal (m, m) matrix (or its diagonal)")
        R = np.diag(R)
    if R.shape != (m,) or not np.all(R > 0):
        raise ValueError(f"R must hold {m} positive variances")
    return np.ascontiguousarray(R)
