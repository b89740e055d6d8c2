"""Iterated extended Kalman filter update (paper eqs. 12–18) as a pure function.

Symbols (FilterPy style; x, P, F, Q in :mod:`forktrack.estimation.motion`, h, H, R in
:mod:`forktrack.estimation.models`): ``x⁻, P⁻`` the prior (predicted) state and covariance,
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
- the kernel is generic: the model is a :class:`Model` record (its compiled evaluate function
  from the registry, compact H columns, angle components, constants) and the measurement a
  :class:`Measurement` record (y, variances, aux rows, m) — no per-sensor code here;
- NIS is evaluated at the prior linearisation (i = 0), where the innovation is Gaussian under
  the filter's own model: ``ν = y − h(x⁻)``, ``S = H(x⁻) P⁻ H(x⁻)ᵀ + R``.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from forktrack.estimation.motion import wrap_angle

#: largest number of step halvings per iteration (µ ≥ 2⁻¹²).
MAX_HALVINGS = 12

#: one model resolved from the registry: compiled evaluate, compact H columns (nc of them),
#: angle components (nangles), constants
Model = namedtuple("Model", "fn cols nc angles nangles consts")
#: one event's measurement: components y (m,), variances var (m,), aux rows (m, w)
Measurement = namedtuple("Measurement", "y var aux m")
#: IEKF stopping rule: at most max_iter linearisations, relative decrease of Γ below tol
IekfSettings = namedtuple("IekfSettings", "max_iter tol")
#: work arrays of the update (rows up to max_m)
Work = namedtuple("Work", "h H hn Hn HP S L w g gn xc xn htw K A B")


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
def make_work(max_m, n):
    """Preallocated :class:`Work` arrays for :func:`iekf_kernel` (rows up to ``max_m``, state
    length ``n``)."""
    return Work(
        np.zeros(max_m),
        np.zeros((max_m, n)),
        np.zeros(max_m),
        np.zeros((max_m, n)),
        np.zeros((max_m, n)),
        np.zeros((max_m, max_m)),
        np.zeros((max_m, max_m)),
        np.zeros(max_m),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros((n, max_m)),
        np.zeros((n, n)),
        np.zeros((n, max_m)),
    )


@njit(cache=True, error_model="numpy", inline="always")
def state_columns(cols, nc, n):
    """How many of a model's (ascending) compact columns ``cols[:nc]`` exist in a state of length
    ``n``: a column past the state (the range-bias state of a run without it) is not used."""
    k = 0
    while k < nc and cols[k] < n:
        k += 1
    return k


@njit(cache=True, error_model="numpy", inline="always")
def resolve_model(table, code, consts, n):
    """The :class:`Model` record of registry code ``code`` with the sensor's constants."""
    return Model(
        table.fns[code],
        table.cols[code],
        state_columns(table.cols[code], table.ncols[code], n),
        table.angles[code],
        table.nangles[code],
        consts,
    )


@njit(cache=True, error_model="numpy", inline="always")
def model_functions(table):
    """The registry's model functions as a native list: indexing it per event costs nothing,
    where indexing the registry's typed list costs ~1 µs (boxing), so loops take this once."""
    return [table.fns[i] for i in range(len(table.fns))]


@njit(cache=True, error_model="numpy", inline="always")
def resolve_with(fns, table, code, consts, n):
    """:func:`resolve_model` with the functions of :func:`model_functions`."""
    return Model(
        fns[code],
        table.cols[code],
        state_columns(table.cols[code], table.ncols[code], n),
        table.angles[code],
        table.nangles[code],
        consts,
    )


@njit(cache=True, error_model="numpy", inline="always")
def residual(mdl, j, v):
    """Residual component j of ``y − h``; the model's angle components wrapped to (−π, π]."""
    for a in range(mdl.nangles):
        if mdl.angles[a] == j:
            return wrap_angle(v)
    return v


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
def innovation_cov(H, cols, nc, P, r_var, m, HP, S):
    """HP = H P (m×8) and S = HP Hᵀ + R (m×m), H compact on the columns ``cols[:nc]``."""
    for j in range(m):
        for k in range(P.shape[0]):
            HP[j, k] = 0.0
        for c in range(nc):
            hjc = H[j, c]
            q = cols[c]
            for k in range(P.shape[0]):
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
def map_cost(mdl, y, h, r_var, m, g, xn, xp):
    """Γ = Σ (y − h)²/r + gᵀ(x − x⁻), where x − x⁻ = P⁻ g."""
    c = 0.0
    for j in range(m):
        e = residual(mdl, j, y[j] - h[j])
        c += e * e / r_var[j]
    for k in range(xp.shape[0]):
        c += g[k] * (xn[k] - xp[k])
    return c


@njit(cache=True, error_model="numpy", inline="always")
def joseph_update(P, H, cols, nc, HP, L, r_var, m, K, A, B, P_out):
    """P_out = (I − KH)P(I − KH)ᵀ + K R Kᵀ with K = (S⁻¹ HP)ᵀ from the factor L of S."""
    n = P.shape[0]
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
def linearise(mdl, y, h, H, P, r_var, m, g, HP, S, L, w):
    """Linearise at the current iterate: HP, S, L, w = S⁻¹(y − h + HP g). False if S is not PD."""
    innovation_cov(H, mdl.cols, mdl.nc, P, r_var, m, HP, S)
    if not cholesky(S, L, m):
        return False
    for j in range(m):
        s = residual(mdl, j, y[j] - h[j])
        for k in range(P.shape[0]):
            s += HP[j, k] * g[k]
        w[j] = s
    chol_solve(L, m, w, w)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def start_iterate(mdl, xp, y, r_var, m, h, g, xc, nu_out):
    """Iterate 0 = the prior (g = 0); ν = y − h(x⁻) into nu_out; returns Γ(x⁻)."""
    for k in range(xp.shape[0]):
        g[k] = 0.0
        xc[k] = xp[k]
    gam = 0.0
    for j in range(m):
        nu_out[j] = residual(mdl, j, y[j] - h[j])
        gam += nu_out[j] * nu_out[j] / r_var[j]
    return gam


@njit(cache=True, error_model="numpy", inline="always")
def line_search(mdl, y, aux, xp, P, r_var, m, g, htw, gam, tol, gn, xn, hn, Hn):
    """Try g ← (1 − µ)g + µHᵀw for µ = 1, ½, ¼, … until Γ decreases; returns (accepted, Γ_new).
    A change of Γ within ``tol`` relative (either sign) ends the search; it is accepted if ≤."""
    mu = 1.0
    gam_n = gam
    for _ in range(MAX_HALVINGS + 1):
        for k in range(xp.shape[0]):
            gn[k] = (1.0 - mu) * g[k] + mu * htw[k]
        for k in range(xp.shape[0]):
            s = xp[k]
            for q in range(xp.shape[0]):
                s += P[k, q] * gn[q]
            xn[k] = s
        mdl.fn(xn, m, aux, mdl.consts, hn, Hn)
        gam_n = map_cost(mdl, y, hn, r_var, m, gn, xn, xp)
        if gam_n < gam or gam_n - gam <= tol * gam:
            return gam_n <= gam, gam_n
        mu *= 0.5
    return False, gam_n


@njit(cache=True, error_model="numpy", inline="always")
def ht_w(H, cols, nc, w, m, out):
    """out = Hᵀ w (8,) for the compact H."""
    for k in range(out.shape[0]):
        out[k] = 0.0
    for c in range(nc):
        s = 0.0
        for j in range(m):
            s += H[j, c] * w[j]
        out[cols[c]] = s


@njit(cache=True, error_model="numpy")
def iekf_kernel(mdl, xp, P, meas, settings, x_out, P_out, nu_out, work):
    """IEKF update of ``(x⁻ = xp, P⁻ = P)`` with ``meas`` (:class:`Measurement`) of model ``mdl``
    (:class:`Model`) into ``x_out`` (8,), ``P_out`` (8, 8), ``nu_out`` (≥ m,).

    Returns ``(iterations, converged, nis)``; on a non-positive-definite S the prior is returned
    with ``iterations = 0``.
    """
    y, r_var, aux, m = meas.y, meas.var, meas.aux, meas.m
    max_iter, tol = settings.max_iter, settings.tol
    h, H, hn, Hn, g, gn, xc, xn = work.h, work.H, work.hn, work.Hn, work.g, work.gn, work.xc, work.xn
    cols, nc = mdl.cols, mdl.nc
    mdl.fn(xp, m, aux, mdl.consts, h, H)
    gam = start_iterate(mdl, xp, y, r_var, m, h, g, xc, nu_out)
    it, converged, nis, last_in_n = 0, False, np.nan, False
    while it < max_iter:
        if not linearise(mdl, y, h, H, P, r_var, m, g, work.HP, work.S, work.L, work.w):
            it = 0  # S not positive definite (corrupt P): keep the prior
            break
        it += 1
        last_in_n = False
        if it == 1:
            nis = 0.0
            for j in range(m):
                nis += nu_out[j] * work.w[j]
        if gam <= 1e-300:
            converged = True
            break
        ht_w(H, cols, nc, work.w, m, work.htw)
        accepted, gam_n = line_search(mdl, y, aux, xp, P, r_var, m, g, work.htw, gam, tol, gn, xn, hn, Hn)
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
    joseph_update(
        P, Hn if last_in_n else H, cols, nc, work.HP, work.L, r_var, m, work.K, work.A, work.B, P_out
    )
    x_out[:] = xc
    x_out[6] = wrap_angle(x_out[6])
    return it, converged, nis


def iekf_update(
    x_prior: np.ndarray,
    P_prior: np.ndarray,
    y: np.ndarray,
    R: np.ndarray,
    kind,
    *,
    anchors_xyz: np.ndarray | None = None,
    tag_z_m: float = 1.5,
    lever_arm_m: tuple[float, float] = (0.0, 1.0),
    flow_dt_s: float = 0.1,
    lin_H: np.ndarray | None = None,
    aux: np.ndarray | None = None,
    consts: np.ndarray | None = None,
    max_iter: int = 50,
    tol: float = 1e-4,
) -> UpdateResult:
    """One IEKF update of ``(x⁻, P⁻)`` with measurement ``y`` of model ``kind`` (an
    :class:`~forktrack.estimation.models.ObsKind`, any registered model code, or a
    :class:`~forktrack.estimation.models.MeasurementModel`).

    ``R`` is the measurement covariance: its diagonal of variances (m,) or a diagonal (m, m)
    matrix. Built-in model parameters: ``anchors_xyz`` (m, 3) one anchor per range (RANGE),
    ``tag_z_m``, ``lever_arm_m`` and ``flow_dt_s`` (FLOW), ``lin_H`` (m, 8) (LINEAR); any model:
    ``aux`` (m, w) and ``consts`` directly. The inputs are not modified.
    """
    from forktrack.estimation.models import builtin_aux, registry

    code = kind if isinstance(kind, int | np.integer) else registry.model_code(kind)
    y = np.ascontiguousarray(y, dtype=float).reshape(-1)
    if aux is None or consts is None:
        a, c = builtin_aux(int(code), y.shape[0], anchors_xyz, tag_z_m, lever_arm_m, flow_dt_s, lin_H)
        aux = a if aux is None else aux
        consts = c if consts is None else consts
    aux = np.ascontiguousarray(np.atleast_2d(np.asarray(aux, float)))
    m = y.shape[0]
    if aux.shape[0] != m:
        raise ValueError(f"measurement has {m} components, the model's aux rows {aux.shape[0]}")
    r_var = _diag_variances(R, m)
    if max_iter < 1:
        raise ValueError(f"max_iter must be >= 1, got {max_iter}")
    xp = np.ascontiguousarray(x_prior, dtype=float)
    Pp = np.ascontiguousarray(P_prior, dtype=float)
    x_out = np.zeros(xp.shape[0])
    P_out = np.zeros(Pp.shape)
    nu = np.zeros(m)
    it, conv, nis = update_coded(
        registry.model_table(),
        int(code),
        np.ascontiguousarray(consts, float),
        xp,
        Pp,
        Measurement(y, r_var, aux, m),
        IekfSettings(int(max_iter), float(tol)),
        x_out,
        P_out,
        nu,
        make_work(m, xp.shape[0]),
    )
    return UpdateResult(x_out, P_out, int(it), bool(conv), nu, float(nis))


@njit(cache=True, error_model="numpy")
def update_coded(table, code, consts, xp, P, meas, settings, x_out, P_out, nu_out, work):
    """:func:`iekf_kernel` with the model of registry code ``code`` (:func:`resolve_model`)."""
    return iekf_kernel(
        resolve_model(table, code, consts, xp.shape[0]), xp, P, meas, settings, x_out, P_out, nu_out, work
    )


def _diag_variances(R: np.ndarray, m: int) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        if R.shape != (m, m) or np.any(R - np.diag(np.diag(R))):
            raise ValueError("R must be a diagonal (m, m) matrix (or its diagonal)")
        R = np.diag(R)
    if R.shape != (m,) or not np.all(R > 0):
        raise ValueError(f"R must hold {m} positive variances")
    return np.ascontiguousarray(R)
