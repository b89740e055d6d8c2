"""The IEKF update on a compile-time set of state columns: UWB ranges, the IMU and flow.

The same update as the generic :func:`~forktrack.estimation.iekf.iekf_kernel` — the same MAP cost
Γ, Gauss-Newton steps in information coordinates z (x = x⁻ + P_xo z), line search,
predicted-decrease stop rule, NIS at the prior and posterior ``P = P⁻ − P_xo N P_xoᵀ`` — written
for the state columns o a model observes as a tuple whose length is a compile-time constant
(:func:`column_iekf`). The model's rows (h and compact H) come from :func:`event_rows`:

- **ranges**: :func:`range_rows`, the range model's equations (models/range.py) computed in
  place, on 2 to 4 columns (x, y; θ when the tag has a lever arm; b when the state has the range
  offset: :func:`range_columns`); :func:`range_iekf` is this update;
- **a registered model** (the IMU's, the flow's): :func:`model_rows` calls the model's own
  evaluate function, so its equations live in its model module only.

The Gauss-Newton target ``z* = (I + J P_oo)⁻¹ (u + J P_oo z)`` (J = Hᵀ R⁻¹ H, u = Hᵀ R⁻¹ (y − h))
is solved through the symmetric positive-definite ``C = P_oo + P_oo J P_oo = P_oo (I + J P_oo)``:

    d = z* − z = C⁻¹ P_oo (u − z),   predicted decrease dᵀ P_oo (I + J P_oo) d = dᵀ P_oo (u − z),
    N = (I + J P_oo)⁻¹ J = C⁻¹ (P_oo J)  (symmetrised),

with a Cholesky factor of C (no pivoting: C is SPD whenever P_oo is; a failed factor means a
corrupt prior, which is returned unchanged with 0 iterations, as the generic kernel does). The
generic kernel's LU of I + J P_oo gives the same numbers to rounding
(``tests/test_column_update.py`` compares both on random problems).

Why a specialisation: these updates run once per UWB batch or single range and once per IMU or
flow row — the locator's events. With the columns' count a compile-time constant (the tuple's length) every
small loop here has a constant trip count that LLVM unrolls into registers; the generic
kernel's loops over a run-time column count, its model call through a function pointer and its
work records cost about four times the arithmetic (benchmarks/README.md: 1.78 µs against 0.40 µs
per 4-range update; an IMU event of a scenario-B run, its prediction included, 2.7 against
1.8 µs). The generic kernel stays the reference and serves every other model.

Frames and units: world-frame metres, θ [rad]; for ranges ``aux`` rows (b_x, b_y, b_z) [m] are the
anchors and ``var`` [m²] the range variances; for a registered model its own aux rows and variances.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types
from numba.extending import overload

from forktrack.estimation.iekf import MAX_HALVINGS
from forktrack.estimation.motion import MAX_STATE, wrap_angle

THETA = 6  #: the heading's state index (the lever arm's column)

#: row stride of the scratch's matrices: the most columns an update on columns can have (the
#: IMU model's nine: ax, ay, θ, ω, the range offset's column and the IMU-bias block's four)
STRIDE = MAX_STATE - 4
DIAG = STRIDE + 1  #: step between diagonal entries of a STRIDE-strided matrix
# offsets of the scratch vector (make_range_scratch): P_oo, C's Cholesky factor, J, P_oo J, N
# (STRIDE×STRIDE each, row-major), then u, z, z*, the trial z, g = P_oo(u − z), d (STRIDE each);
# P_xo (n×STRIDE) and P_xo N (n×STRIDE); then h, H (m×STRIDE), 1/r and R⁻¹(y − h) (m each), h
# and H at the trial point
O_POO, O_L, O_J, O_PJ, O_N = (i * STRIDE * STRIDE for i in range(5))
O_U, O_Z, O_ZS, O_ZN, O_G, O_D = (5 * STRIDE * STRIDE + i * STRIDE for i in range(6))
O_PXO = 5 * STRIDE * STRIDE + 6 * STRIDE


def make_range_scratch(max_m, n):
    """The scratch vector of :func:`range_iekf` for batches of up to ``max_m`` ranges and a state
    of length ``n``."""
    return np.zeros(O_PXO + 2 * STRIDE * n + (2 * STRIDE + 4) * max_m)


@njit(cache=True, error_model="numpy")
def range_rows(x, aux, s, m, consts, cols, w, oh, oH):
    """h_j and the compact H row on ``cols`` (of x, y, θ, b) of ranges s … s+m−1 at state x into
    w[oh + j] and w[oH + STRIDE·j + a] (models/range.py's equations; ``consts`` its constants).
    The rows of :func:`column_iekf` for ranges (``ext`` None, :func:`event_rows`)."""
    tag_z, lx, ly, rb = range_geometry(consts, x.shape[0])
    c = math.cos(x[THETA])
    sn = math.sin(x[THETA])
    px = x[0] + lx * c - ly * sn
    py = x[1] + lx * sn + ly * c
    tx = -lx * sn - ly * c
    ty = lx * c - ly * sn
    b = x[rb] if rb >= 0 else 0.0
    for j in range(m):
        dx = px - aux[s + j, 0]
        dy = py - aux[s + j, 1]
        dz = tag_z - aux[s + j, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        w[oh + j] = d + b
        q = oH + STRIDE * j
        inv = 1.0 / d if d > 1e-12 else 0.0
        for a in range(len(cols)):
            col = cols[a]
            if col == 0:
                w[q + a] = dx * inv
            elif col == 1:
                w[q + a] = dy * inv
            elif col == THETA:
                w[q + a] = (dx * tx + dy * ty) * inv
            else:
                w[q + a] = 1.0


@njit(cache=True, error_model="numpy")
def residual(e, j, angle):
    """Residual e of component j, wrapped to (−π, π] if j is the event's angle component."""
    return wrap_angle(e) if j == angle else e


@njit(cache=True, error_model="numpy")
def model_rows(x, aux, s, m, consts, cols, w, oh, oH, ext):
    """The rows of :func:`column_iekf` for a registered model: ``ext = (evaluate, h, H)`` — the
    model's compiled evaluate function (a first-class function of models/base.py's signature: h
    and compact H on its columns) and work arrays it writes into — then h_j → w[oh + j],
    H_ja → w[oH + STRIDE·j + a] for the ``cols`` (the model's columns that exist in the state, in
    its order)."""
    fn, h, H = ext
    fn(x, m, aux[s : s + m], consts, h, H)
    for j in range(m):
        w[oh + j] = h[j]
        q = oH + STRIDE * j
        for a in range(len(cols)):
            w[q + a] = H[j, a]


@njit(cache=True, error_model="numpy")
def event_rows(x, aux, s, m, consts, cols, w, oh, oH, ext):
    """The event's rows at x: :func:`range_rows` when ``ext`` is None, else
    :func:`extension_rows` (a registered model's, or one range with its anchor offset). The
    choice is by ``ext``'s type, so numba compiles only the branch a call site uses (a compiled
    function passed as a value instead would make every caller uncacheable)."""
    if ext is None:
        range_rows(x, aux, s, m, consts, cols, w, oh, oH)
    else:
        extension_rows(x, aux, s, m, consts, cols, w, oh, oH, ext)


def extension_rows(x, aux, s, m, consts, cols, w, oh, oH, ext):
    """:func:`model_rows` for ``ext = (evaluate, h, H)``; for an integer ``ext`` = i, the rows of
    *one* range (m = 1) whose anchor offset o is state i, the last of ``cols``
    (estimation/anchor_offsets.py): :func:`range_rows` — whose H is 1 on every column past x, y,
    θ, so on b and on o — with h += x_i. (The plain range rows are left exactly as they are: a
    per-row offset test inside them cost every range update ~12 %.)"""


@overload(extension_rows, inline="always", jit_options={"cache": True, "error_model": "numpy"})
def _extension_rows_impl(x, aux, s, m, consts, cols, w, oh, oH, ext):
    if isinstance(ext, types.Integer):

        def offset_range_rows(x, aux, s, m, consts, cols, w, oh, oH, ext):
            range_rows(x, aux, s, m, consts, cols, w, oh, oH)
            w[oh] += x[ext]

        return offset_range_rows

    def registered(x, aux, s, m, consts, cols, w, oh, oH, ext):
        model_rows(x, aux, s, m, consts, cols, w, oh, oH, ext)

    return registered


@njit(cache=True, error_model="numpy")
def tag_anchor_distance(x, aux, j, consts):
    """‖(p_tag, z̄) − b_j‖ [m] at state x for range row j (the h of :func:`range_rows` without
    the offsets)."""
    tag_z, lx, ly, _ = range_geometry(consts, x.shape[0])
    c = math.cos(x[THETA])
    sn = math.sin(x[THETA])
    dx = x[0] + lx * c - ly * sn - aux[j, 0]
    dy = x[1] + lx * sn + ly * c - aux[j, 1]
    dz = tag_z - aux[j, 2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@njit(cache=True, error_model="numpy")
def range_cost(y, var, s, m, w, oh, oz, xn, xp, cols, angle):
    """Γ = Σ (y − h)²/r + zᵀ(x − x⁻)_o (component ``angle``'s residual wrapped; −1: none)."""
    g = 0.0
    for j in range(m):
        e = residual(y[s + j] - w[oh + j], j, angle)
        g += e * e / var[s + j]
    for a in range(len(cols)):
        g += w[oz + a] * (xn[cols[a]] - xp[cols[a]])
    return g


@njit(cache=True, error_model="numpy")
def range_state(xp, w, oz, n, k, out):
    """out = x⁻ + P_xo z for the z at w[oz:oz+k]."""
    for i in range(n):
        q = O_PXO + STRIDE * i
        t = xp[i]
        for a in range(k):
            t += w[q + a] * w[oz + a]
        out[i] = t


@njit(cache=True, error_model="numpy")
def information(y, var, s, m, k, w, oh, oH, angle):
    """J = Hᵀ R⁻¹ H (k×k, stride STRIDE) into w[O_J], u = Hᵀ R⁻¹ (y − h) into w[O_U] (1/r and
    R⁻¹(y − h) per component in w[oe], w[oe + m], as the generic kernel sums them; component
    ``angle``'s residual wrapped, −1: none)."""
    oe = oH + STRIDE * m
    for j in range(m):
        iv = 1.0 / var[s + j]
        w[oe + j] = iv
        w[oe + m + j] = residual(y[s + j] - w[oh + j], j, angle) * iv
    for a in range(k):
        t = 0.0
        for j in range(m):
            t += w[oH + STRIDE * j + a] * w[oe + m + j]
        w[O_U + a] = t
        for b in range(a + 1):
            t = 0.0
            for j in range(m):
                t += w[oH + STRIDE * j + a] * w[oH + STRIDE * j + b] * w[oe + j]
            w[O_J + STRIDE * a + b] = t
            w[O_J + STRIDE * b + a] = t


@njit(cache=True, error_model="numpy")
def cholesky_c(k, w):
    """C = P_oo + P_oo J P_oo and its lower Cholesky factor into w[O_L] (P_oo J kept in w[O_PJ]).
    False if C is not positive definite."""
    for a in range(k):
        for b in range(k):
            t = 0.0
            for c in range(k):
                t += w[O_POO + STRIDE * a + c] * w[O_J + STRIDE * c + b]
            w[O_PJ + STRIDE * a + b] = t
    for a in range(k):
        for b in range(a + 1):
            t = w[O_POO + STRIDE * a + b]
            for c in range(k):
                t += w[O_PJ + STRIDE * a + c] * w[O_POO + STRIDE * c + b]
            w[O_L + STRIDE * a + b] = t  # C's lower triangle, factored in place below
    for j in range(k):
        d = w[O_L + DIAG * j]
        for c in range(j):
            d -= w[O_L + STRIDE * j + c] * w[O_L + STRIDE * j + c]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        w[O_L + DIAG * j] = d
        for i in range(j + 1, k):
            t = w[O_L + STRIDE * i + j]
            for c in range(j):
                t -= w[O_L + STRIDE * i + c] * w[O_L + STRIDE * j + c]
            w[O_L + STRIDE * i + j] = t / d
    return True


@njit(cache=True, error_model="numpy")
def chol_solve_c(k, w, ob):
    """w[ob:ob+k] ← C⁻¹ w[ob:ob+k] with the factor in w[O_L]."""
    for i in range(k):
        t = w[ob + i]
        for c in range(i):
            t -= w[O_L + STRIDE * i + c] * w[ob + c]
        w[ob + i] = t / w[O_L + DIAG * i]
    for i in range(k - 1, -1, -1):
        t = w[ob + i]
        for c in range(i + 1, k):
            t -= w[O_L + STRIDE * c + i] * w[ob + c]
        w[ob + i] = t / w[O_L + DIAG * i]


@njit(cache=True, error_model="numpy")
def newton_direction(k, w):
    """g = P_oo (u − z) into w[O_G], d = C⁻¹ g into w[O_D], z* = z + d into w[O_ZS]; returns the
    predicted decrease dᵀg."""
    for a in range(k):
        t = 0.0
        for b in range(k):
            t += w[O_POO + STRIDE * a + b] * (w[O_U + b] - w[O_Z + b])
        w[O_G + a] = t
        w[O_D + a] = t
    chol_solve_c(k, w, O_D)
    pred = 0.0
    for a in range(k):
        pred += w[O_D + a] * w[O_G + a]
        w[O_ZS + a] = w[O_Z + a] + w[O_D + a]
    return pred


@njit(cache=True, error_model="numpy")
def range_posterior(P, n, k, w, P_out):
    """P_out = P⁻ − P_xo N P_xoᵀ with N = C⁻¹ (P_oo J), symmetrised, from the last linearisation."""
    for b in range(k):  # N's column b: C⁻¹ (P_oo J)[:, b]
        for a in range(k):
            w[O_G + a] = w[O_PJ + STRIDE * a + b]
        chol_solve_c(k, w, O_G)
        for a in range(k):
            w[O_N + STRIDE * a + b] = w[O_G + a]
    for a in range(k):
        for b in range(a):
            t = 0.5 * (w[O_N + STRIDE * a + b] + w[O_N + STRIDE * b + a])
            w[O_N + STRIDE * a + b] = t
            w[O_N + STRIDE * b + a] = t
    opn = O_PXO + STRIDE * n
    for i in range(n):
        for b in range(k):
            t = 0.0
            for a in range(k):
                t += w[O_PXO + STRIDE * i + a] * w[O_N + STRIDE * a + b]
            w[opn + STRIDE * i + b] = t
    for i in range(n):
        for c in range(i + 1):
            t = P[i, c]
            for b in range(k):
                t -= w[opn + STRIDE * i + b] * w[O_PXO + STRIDE * c + b]
            P_out[i, c] = t
            P_out[c, i] = t


@njit(cache=True, error_model="numpy")
def load_prior(P, n, cols, w):
    """P_oo and P_xo of the columns ``cols`` into w (stride 4); z = 0."""
    k = len(cols)
    for a in range(k):
        ca = cols[a]
        for i in range(n):
            w[O_PXO + STRIDE * i + a] = P[i, ca]
        for b in range(k):
            w[O_POO + STRIDE * a + b] = P[ca, cols[b]]
        w[O_Z + a] = 0.0


@njit(cache=True, error_model="numpy")
def prior_rows(xp, P, aux, s, m, consts, cols, w, ext):
    """P_oo, P_xo (:func:`load_prior`) and the rows h, H of components s … s+m−1 at the prior x⁻
    (:func:`event_rows`) into the scratch; returns their offsets (oh, oH)."""
    oh, oH, _, _ = row_offsets(xp.shape[0], m)
    load_prior(P, xp.shape[0], cols, w)
    event_rows(xp, aux, s, m, consts, cols, w, oh, oH, ext)
    return oh, oH


@njit(cache=True, error_model="numpy")
def row_offsets(n, m):
    """Offsets in the scratch of h, H at the iterate and at the trial point for m ranges and a
    state of length n (after H: 1/r and R⁻¹(y − h), :func:`information`'s)."""
    oh = O_PXO + 2 * STRIDE * n
    oH = oh + m
    ohn = oH + (STRIDE + 2) * m
    return oh, oH, ohn, ohn + m


@njit(cache=True, error_model="numpy")
def line_search(xp, y, r_var, aux, s, m, consts, cols, ext, angle, gam, tol, x_out, w):
    """Trial z ← (1 − µ)z + µz* (w[O_ZN]) for µ = 1, ½, ¼, … until Γ (variances ``r_var``)
    decreases; the trial state is left in x_out and its rows at the trial offsets. Returns
    ``(accepted, Γ_trial)``; a change within ``tol`` relative (either sign) ends the search,
    accepted if ≤. At most :data:`~forktrack.estimation.iekf.MAX_HALVINGS` halvings."""
    n = xp.shape[0]
    k = len(cols)
    _, _, ohn, oHn = row_offsets(n, m)
    mu = 1.0
    gam_n = gam
    halvings = 0
    while halvings <= MAX_HALVINGS:  # a while loop: a constant trip count would be unrolled
        halvings += 1
        for a in range(k):
            w[O_ZN + a] = (1.0 - mu) * w[O_Z + a] + mu * w[O_ZS + a]
        range_state(xp, w, O_ZN, n, k, x_out)
        event_rows(x_out, aux, s, m, consts, cols, w, ohn, oHn, ext)
        gam_n = range_cost(y, r_var, s, m, w, ohn, O_ZN, x_out, xp, cols, angle)
        if gam_n < gam or gam_n - gam <= tol * gam:
            return gam_n <= gam, gam_n
        mu *= 0.5
    return False, gam_n


@njit(cache=True, error_model="numpy")
def accept_trial(n, m, k, w):
    """The trial point becomes the iterate: z, h and H copied from the trial slots (x_out already
    holds the trial state)."""
    oh, oH, ohn, oHn = row_offsets(n, m)
    for a in range(k):
        w[O_Z + a] = w[O_ZN + a]
    for j in range(m):
        w[oh + j] = w[ohn + j]
    for j in range(STRIDE * m):
        w[oH + j] = w[oHn + j]


@njit(cache=True, error_model="numpy")
def range_iekf(xp, P, y, var, aux, s, m, consts, cols, max_iter, tol, x_out, P_out, nu_out, w):
    """IEKF update of (x⁻ = xp, P⁻ = P) with ranges s … s+m−1 of the table arrays ``y``, ``var``,
    ``aux``; ``consts`` = the range model's (z̄, l_x, l_y, b index) (models/range.py), ``cols``
    the state columns the ranges observe (:func:`range_columns`: a tuple whose length is a
    compile-time constant). Outputs as :func:`~forktrack.estimation.iekf.iekf_kernel`: returns
    ``(iterations, converged, nis)`` and writes x_out, P_out, ν into nu_out[:m]."""
    return column_iekf(
        xp, P, y, var, aux, s, m, consts, cols, None, -1, max_iter, tol, x_out, P_out, nu_out, w
    )


@njit(cache=True, error_model="numpy")
def column_iekf(xp, P, y, var, aux, s, m, consts, cols, ext, angle, max_iter, tol, x_out, P_out, nu_out, w):
    """The IEKF update of components s … s+m−1 on the compile-time columns ``cols``, the model's
    h and compact H written into the scratch by :func:`event_rows` (``ext`` None: the range
    model's :func:`range_rows`; else :func:`model_rows` with a registered model's evaluate
    function); component ``angle`` of the event is an angle (residual wrapped; −1: none).
    Returns and writes as :func:`range_iekf`."""
    n = xp.shape[0]
    k = len(cols)
    oh, oH = prior_rows(xp, P, aux, s, m, consts, cols, w, ext)
    gam = 0.0
    for j in range(m):
        e = residual(y[s + j] - w[oh + j], j, angle)
        nu_out[j] = e
        gam += e * e / var[s + j]
    for i in range(n):
        x_out[i] = xp[i]
    it, converged, nis = 0, False, np.nan
    while it < max_iter:
        information(y, var, s, m, k, w, oh, oH, angle)
        if not cholesky_c(k, w):
            it = 0
            break
        pred = newton_direction(k, w)
        it += 1
        if it == 1:  # Woodbury: νᵀS⁻¹ν = Γ(x⁻) − u₀ᵀ P_oo z*₁ = Γ(x⁻) − dᵀg at z = 0
            nis = gam - pred
        if gam <= 1e-300:
            converged = True
            break
        if pred <= tol * gam:  # the full step, without evaluating h there
            for a in range(k):
                w[O_Z + a] = w[O_ZS + a]
            range_state(xp, w, O_Z, n, k, x_out)
            converged = True
            break
        accepted, gam_n = line_search(xp, y, var, aux, s, m, consts, cols, ext, angle, gam, tol, x_out, w)
        if not accepted:
            range_state(xp, w, O_Z, n, k, x_out)  # back to the iterate
            converged = True
            break
        rel = (gam - gam_n) / gam
        accept_trial(n, m, k, w)
        gam = gam_n
        if rel < tol:
            converged = True
            break
    if it == 0:
        for i in range(n):
            x_out[i] = xp[i]
            for c in range(n):
                P_out[i, c] = P[i, c]
        return 0, False, nis
    range_posterior(P, n, k, w, P_out)
    x_out[THETA] = wrap_angle(x_out[THETA])
    return it, converged, nis


@njit(cache=True, error_model="numpy")
def range_geometry(consts, n):
    """(z̄, l_x, l_y, b index) from the range model's constants (models/range.py: a one-element
    row is the legacy tag height alone, b at index 8 of a longer state)."""
    if consts.shape[0] > 3:
        return consts[0], consts[1], consts[2], int(consts[3])
    return consts[0], 0.0, 0.0, 8 if n > 8 else -1


def range_columns(consts: np.ndarray, n: int) -> tuple[int, ...]:
    """The state columns the range model observes with constants ``consts`` in a state of length
    ``n``: x, y, then θ when the tag has a lever arm, then b when the state has the range offset.
    The tuple's length selects :func:`range_iekf`'s compiled specialisation (the locator passes
    it into its loop, so a run compiles only the one it uses)."""
    _, lx, ly, rb = range_geometry.py_func(np.asarray(consts, float), n)
    cols = [0, 1]
    if lx != 0.0 or ly != 0.0:
        cols.append(THETA)
    if rb >= 0:
        cols.append(int(rb))
    return tuple(cols)
