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
:data:`MAX_HALVINGS` times). The loop stops when the decrease of Γ that the Gauss-Newton model at xᵢ
predicts for the full step is below ``tol`` relative to Γ(xᵢ) — the full step is then taken
without evaluating h there: near the minimum it is the step the line search would accept, and
the evaluation only confirmed it —, when the line search's relative decrease is below ``tol``,
when no halved step decreases Γ (a numerical minimum), or after ``max_iter`` linearisations.

Implementation: the information form on the model's columns. A model's h depends only on its
``k`` state columns ``o`` (its compact H, ``H = Hc E_o``: a range on (x, y), flow on
(vx, vy, θ, ω)), so with ``P_oo = P⁻[o, o]`` (k×k), ``P_xo = P⁻[:, o]`` (n×k) and the diagonal R:

- every iterate is ``xᵢ = x⁻ + P_xo zᵢ`` (z ∈ ℝᵏ; z₀ = 0), and the prior term of Γ is
  ``zᵀ P_oo z``;
- with ``J = Hcᵀ R⁻¹ Hc`` (k×k) and ``u = Hcᵀ R⁻¹ (y − h(xᵢ))`` (sums over the m components), the
  push-through identity ``Hcᵀ S⁻¹ = (I + J P_oo)⁻¹ Hcᵀ R⁻¹`` turns eq. 14 into the target
  ``z* = (I + J P_oo)⁻¹ (u + J P_oo zᵢ)`` and the line search into ``z ← (1 − µ) z + µ z*`` —
  one k×k LU solve per linearisation instead of the m×m innovation factor, so the cost is
  O(m k²) + O(k³) and grows linearly with the number of ranges;
- NIS at the prior (Woodbury): ``νᵀS⁻¹ν = νᵀR⁻¹ν − u₀ᵀ P_oo (I + J₀ P_oo)⁻¹ u₀``;
- the posterior covariance uses the last linearisation (the one the accepted step was computed
  from): ``P = P⁻ − P_xo N P_xoᵀ`` with ``N = Hcᵀ S⁻¹ Hc = (I + J P_oo)⁻¹ J`` (symmetric, k×k),
  i.e. ``(I − KH) P⁻`` with the optimal gain of that linearisation — equal to the Joseph form
  there; with ``max_iter=1`` the result is exactly the EKF. The o-block of the result is
  ``(P_oo⁻¹ + J)⁻¹`` and stays positive definite to rounding (ε‖P_oo‖‖J‖ relative);
- the iterates are not wrapped (h uses only cos/sin of θ, and x − x⁻ stays the true step);
  the final θ is wrapped to (−π, π]; residuals of angle measurements are wrapped;
- ``iterations`` counts linearisations; a linear h therefore reports 2 (the second one predicts
  no further decrease) although the first step already lands on the solution; a converged
  update evaluates h twice (at x⁻ and at x₁), the stop test needing only the second
  linearisation's J (predicted decrease ``dᵀ P_oo (I + J P_oo) d``, d = z* − z);
- the kernel is generic: the model is a :class:`Model` record (its compiled evaluate function
  from the registry, compact H columns, angle components, constants) and the measurement a
  :class:`Measurement` record (y, variances, aux rows, m) — no per-sensor code here;
- NIS is evaluated at the prior linearisation (i = 0), where the innovation is Gaussian under
  the filter's own model: ``ν = y − h(x⁻)``, ``S = H(x⁻) P⁻ H(x⁻)ᵀ + R``.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from forktrack.estimation.linalg import copy_matrix, copy_vector, lu_factor, lu_solve, lu_solve_matrix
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
#: work arrays of the update: h, compact H (rows up to max_m) at the iterate and the trial point;
#: z, z_trial, z* (k); x at the iterate and the trial point (n); the prior blocks P_oo, P_xo; the
#: information J, u (with 1/r and R⁻¹(y − h) per component: iv, e); the LU factors A of
#: I + J P_oo and its pivots; N, P_xo N
Work = namedtuple("Work", "h H hn Hn iv e z zn zs xc xn Poo Pxo J u A piv N PN")


@dataclass(frozen=True)
class UpdateResult:
    """Posterior of one update plus its diagnostics."""

    x: np.ndarray  #: posterior state (8,)
    P: np.ndarray  #: posterior covariance (8, 8)
    iterations: int  #: linearisations used
    converged: bool  #: stopped by the Γ criterion rather than by max_iter
    innovation: np.ndarray  #: ν = y − h(x⁻) (m,), angle components wrapped
    nis: float  #: νᵀ S⁻¹ ν at the prior linearisation


def make_work(max_m, n):
    """Preallocated :class:`Work` arrays for :func:`iekf_kernel` (rows up to ``max_m``, state
    length ``n``; allocated in Python, where numba types the record exactly as one built in a
    kernel, without the ~1 s its compiled allocator cost on a cold cache)."""
    return Work(
        np.zeros(max_m),
        np.zeros((max_m, n)),
        np.zeros(max_m),
        np.zeros((max_m, n)),
        np.zeros(max_m),
        np.zeros(max_m),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros((n, n)),
        np.zeros(n),
        np.zeros((n, n)),
        np.zeros(n, np.int64),
        np.zeros((n, n)),
        np.zeros((n, n)),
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
def prior_blocks(P, cols, nc, Poo, Pxo):
    """P_oo = P[o, o] (nc×nc) and P_xo = P[:, o] (n×nc) for the columns o = ``cols[:nc]``."""
    for a in range(nc):
        ca = cols[a]
        for i in range(P.shape[0]):
            Pxo[i, a] = P[i, ca]
        for b in range(nc):
            Poo[a, b] = P[ca, cols[b]]


@njit(cache=True, error_model="numpy", inline="always")
def information(mdl, y, h, H, r_var, m, iv, e, J, u):
    """J = Hcᵀ R⁻¹ Hc and u = Hcᵀ R⁻¹ (y − h) (angle residuals wrapped) on the model's columns
    (scalar accumulation over the m components; iv, e receive 1/r and R⁻¹(y − h))."""
    nc = mdl.nc
    for j in range(m):
        w = 1.0 / r_var[j]
        iv[j] = w
        e[j] = residual(mdl, j, y[j] - h[j]) * w
    for a in range(nc):
        s = 0.0
        for j in range(m):
            s += H[j, a] * e[j]
        u[a] = s
        for b in range(a + 1):
            s = 0.0
            for j in range(m):
                s += H[j, a] * H[j, b] * iv[j]
            J[a, b] = s
            J[b, a] = s


@njit(cache=True, error_model="numpy", inline="always")
def gauss_newton_target(nc, J, Poo, u, z, A, piv, zs):
    """z* = (I + J P_oo)⁻¹ (u + J P_oo z) into ``zs``; A holds the LU factors of I + J P_oo
    afterwards. False if I + J P_oo is singular (a corrupt P⁻)."""
    for a in range(nc):
        for b in range(nc):
            s = 0.0
            for c in range(nc):
                s += J[a, c] * Poo[c, b]
            A[a, b] = s
    for a in range(nc):
        s = u[a]
        for b in range(nc):
            s += A[a, b] * z[b]
        zs[a] = s
        A[a, a] += 1.0
    if not lu_factor(A, piv, nc):
        return False
    lu_solve(A, piv, nc, zs)
    return True


@njit(cache=True, error_model="numpy", inline="always")
def linearise(mdl, y, h, H, r_var, m, z, iv, e, J, u, Poo, A, piv, zs):
    """Linearise at the iterate (h, H there): J, u (:func:`information`) and the target z* of
    :func:`gauss_newton_target` into ``zs``. False if the prior is corrupt."""
    information(mdl, y, h, H, r_var, m, iv, e, J, u)
    return gauss_newton_target(mdl.nc, J, Poo, u, z, A, piv, zs)


@njit(cache=True, error_model="numpy", inline="always")
def prior_nis(gam0, nc, u, Poo, zs):
    """νᵀS⁻¹ν = Γ(x⁻) − u₀ᵀ P_oo z*₁ (Woodbury, module docstring) from the first linearisation."""
    s = 0.0
    for a in range(nc):
        t = 0.0
        for b in range(nc):
            t += Poo[a, b] * zs[b]
        s += u[a] * t
    return gam0 - s


@njit(cache=True, error_model="numpy", inline="always")
def map_cost(mdl, y, h, r_var, m, z, xn, xp):
    """Γ = Σ (y − h)²/r + zᵀ(x − x⁻)_o, where (x − x⁻)_o = P_oo z."""
    c = 0.0
    for j in range(m):
        e = residual(mdl, j, y[j] - h[j])
        c += e * e / r_var[j]
    for a in range(mdl.nc):
        q = mdl.cols[a]
        c += z[a] * (xn[q] - xp[q])
    return c


@njit(cache=True, error_model="numpy", inline="always")
def start_iterate(mdl, xp, y, r_var, m, h, z, xc, nu_out):
    """Iterate 0 = the prior (z = 0); ν = y − h(x⁻) into nu_out; returns Γ(x⁻)."""
    for a in range(z.shape[0]):
        z[a] = 0.0
    for k in range(xp.shape[0]):
        xc[k] = xp[k]
    gam = 0.0
    for j in range(m):
        nu_out[j] = residual(mdl, j, y[j] - h[j])
        gam += nu_out[j] * nu_out[j] / r_var[j]
    return gam


@njit(cache=True, error_model="numpy", inline="always")
def line_search(mdl, y, aux, xp, Pxo, r_var, m, z, zs, gam, tol, zn, xn, hn, Hn):
    """Try z ← (1 − µ)z + µz* for µ = 1, ½, ¼, … until Γ decreases; returns (accepted, Γ_new).
    A change of Γ within ``tol`` relative (either sign) ends the search; it is accepted if ≤."""
    nc = mdl.nc
    mu = 1.0
    gam_n = gam
    for _ in range(MAX_HALVINGS + 1):
        for a in range(nc):
            zn[a] = (1.0 - mu) * z[a] + mu * zs[a]
        state_at(nc, xp, Pxo, zn, xn)
        mdl.fn(xn, m, aux, mdl.consts, hn, Hn)
        gam_n = map_cost(mdl, y, hn, r_var, m, zn, xn, xp)
        if gam_n < gam or gam_n - gam <= tol * gam:
            return gam_n <= gam, gam_n
        mu *= 0.5
    return False, gam_n


@njit(cache=True, error_model="numpy", inline="always")
def predicted_decrease(nc, Poo, J, z, zs, tmp):
    """Decrease of Γ that the Gauss-Newton model at the iterate predicts for the full step
    d = z* − z: ``dᵀ P_oo (I + J P_oo) d = dᵀe + eᵀJe`` with e = P_oo d (``tmp`` receives e)."""
    for a in range(nc):
        s = 0.0
        for b in range(nc):
            s += Poo[a, b] * (zs[b] - z[b])
        tmp[a] = s
    pred = 0.0
    for a in range(nc):
        t = zs[a] - z[a]
        for b in range(nc):
            t += J[a, b] * tmp[b]
        pred += tmp[a] * t
    return pred


@njit(cache=True, error_model="numpy", inline="always")
def state_at(nc, xp, Pxo, z, out):
    """The state of information coordinates z: out = x⁻ + P_xo z."""
    for k in range(xp.shape[0]):
        s = xp[k]
        for a in range(nc):
            s += Pxo[k, a] * z[a]
        out[k] = s


@njit(cache=True, error_model="numpy", inline="always")
def full_step(nc, xp, Pxo, zs, z, xc):
    """The iterate becomes the Gauss-Newton target: z ← z*, x = x⁻ + P_xo z* (no line search:
    taken when the predicted decrease is below the stop tolerance)."""
    for a in range(nc):
        z[a] = zs[a]
    state_at(nc, xp, Pxo, zs, xc)


@njit(cache=True, error_model="numpy", inline="always")
def accept_trial(nc, m, z, zn, xc, xn, h, hn, H, Hn):
    """The trial point becomes the iterate: z, x, h and the compact H copied from the trial
    buffers (copies, not a swap of the arrays: swapping array references inside the loop costs
    more in reference counting than copying a few numbers)."""
    for a in range(nc):
        z[a] = zn[a]
    for k in range(xc.shape[0]):
        xc[k] = xn[k]
    for j in range(m):
        h[j] = hn[j]
        for a in range(nc):
            H[j, a] = Hn[j, a]


@njit(cache=True, error_model="numpy", inline="always")
def posterior_cov(P, nc, Pxo, J, A, piv, N, PN, P_out):
    """P_out = P⁻ − P_xo N P_xoᵀ, N = (I + J P_oo)⁻¹ J from the last linearisation's J and LU
    factors (module docstring)."""
    n = P.shape[0]
    for a in range(nc):  # N = A⁻¹ J
        for b in range(nc):
            N[a, b] = J[a, b]
    lu_solve_matrix(A, piv, nc, N, nc)
    for i in range(n):
        for b in range(nc):
            s = 0.0
            for a in range(b):  # N symmetrised on the fly: ½(N_ab + N_ba)
                s += Pxo[i, a] * (0.5 * (N[a, b] + N[b, a]))
            s += Pxo[i, b] * N[b, b]
            for a in range(b + 1, nc):
                s += Pxo[i, a] * (0.5 * (N[a, b] + N[b, a]))
            PN[i, b] = s
    for i in range(n):
        for k in range(i + 1):
            s = P[i, k]
            for b in range(nc):
                s -= PN[i, b] * Pxo[k, b]
            P_out[i, k] = s
            P_out[k, i] = s


@njit(cache=True, error_model="numpy", inline="always")
def iekf_kernel(mdl, xp, P, meas, settings, x_out, P_out, nu_out, work):
    """IEKF update of ``(x⁻ = xp, P⁻ = P)`` with ``meas`` (:class:`Measurement`) of model ``mdl``
    (:class:`Model`) into ``x_out`` (n,), ``P_out`` (n, n), ``nu_out`` (≥ m,).

    Returns ``(iterations, converged, nis)``; on a corrupt prior (I + J P_oo singular or NaN) the
    prior is returned with ``iterations = 0``.
    """
    y, r_var, aux, m = meas.y, meas.var, meas.aux, meas.m
    max_iter, tol = settings.max_iter, settings.tol
    # the records' arrays into locals once (a field read inside the loop costs a reference count)
    h, H, hn, Hn, iv, e, z, zn, zs, xc, xn, Poo, Pxo, J, u, A, piv, N, PN = work
    prior_blocks(P, mdl.cols, mdl.nc, Poo, Pxo)
    mdl.fn(xp, m, aux, mdl.consts, h, H)
    gam = start_iterate(mdl, xp, y, r_var, m, h, z, xc, nu_out)
    it, converged, nis = 0, False, np.nan
    while it < max_iter:
        if not linearise(mdl, y, h, H, r_var, m, z, iv, e, J, u, Poo, A, piv, zs):
            it = 0  # corrupt prior: keep it
            break
        it += 1
        if it == 1:
            nis = prior_nis(gam, mdl.nc, u, Poo, zs)
        if gam <= 1e-300:
            converged = True
            break
        if predicted_decrease(mdl.nc, Poo, J, z, zs, zn) <= tol * gam:
            full_step(mdl.nc, xp, Pxo, zs, z, xc)
            converged = True
            break
        accepted, gam_n = line_search(mdl, y, aux, xp, Pxo, r_var, m, z, zs, gam, tol, zn, xn, hn, Hn)
        if not accepted:
            converged = True
            break
        rel = (gam - gam_n) / gam
        accept_trial(mdl.nc, m, z, zn, xc, xn, h, hn, H, Hn)
        gam = gam_n
        if rel < tol:
            converged = True
            break
    if it == 0:
        copy_vector(xp, x_out)
        copy_matrix(P, P_out)
        return 0, False, nis
    posterior_cov(P, mdl.nc, Pxo, J, A, piv, N, PN, P_out)
    copy_vector(xc, x_out)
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
