"""Small dense linear algebra for the compiled filter kernels (numba, no allocation).

Matrices here are the filter's own small blocks (k ≤ the state length), so textbook loops beat a
LAPACK call, whose dispatch alone costs more than the arithmetic:

- :func:`cholesky` / :func:`chol_solve`: ``S = L Lᵀ`` of a symmetric positive-definite leading
  m×m block, then ``x = S⁻¹ b`` by forward and back substitution (the smoother's predicted
  covariance);
- :func:`lu_factor` / :func:`lu_solve`: ``P A = L U`` with partial pivoting of a general leading
  k×k block stored in place (unit-lower L below the diagonal, U on and above it, row swaps in
  ``piv``), then ``x = A⁻¹ b`` (:func:`lu_solve_matrix`: ``B ← A⁻¹ B``) — the IEKF's
  ``I + J P_oo`` (:mod:`forktrack.estimation.iekf`), which is not symmetric;
- :func:`copy_vector` / :func:`copy_matrix`: explicit copies for the kernels' hot loops.
"""

from __future__ import annotations

import math

from numba import njit

#: a pivot whose magnitude is not above this makes :func:`lu_factor` report a singular matrix
TINY_PIVOT = 1e-300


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
def lu_factor(A, piv, k):
    """In-place LU factorisation with partial pivoting of the leading k×k block of A; row i of
    the factors came from row ``piv[i]``'s swap history (LAPACK getrf style: at step j rows j and
    piv[j] were exchanged). False if a pivot is not above :data:`TINY_PIVOT` (or is NaN)."""
    for j in range(k):
        p = j
        big = abs(A[j, j])
        for i in range(j + 1, k):
            v = abs(A[i, j])
            if v > big:
                big = v
                p = i
        if not big > TINY_PIVOT:
            return False
        piv[j] = p
        if p != j:
            for c in range(k):
                t = A[j, c]
                A[j, c] = A[p, c]
                A[p, c] = t
        inv = 1.0 / A[j, j]
        for i in range(j + 1, k):
            f = A[i, j] * inv
            A[i, j] = f
            for c in range(j + 1, k):
                A[i, c] -= f * A[j, c]
    return True


@njit(cache=True, error_model="numpy", inline="always")
def lu_solve(A, piv, k, b):
    """b ← A⁻¹ b in place with the factors of :func:`lu_factor`."""
    for j in range(k):
        p = piv[j]
        if p != j:
            t = b[j]
            b[j] = b[p]
            b[p] = t
    for i in range(k):
        s = b[i]
        for c in range(i):
            s -= A[i, c] * b[c]
        b[i] = s
    for i in range(k - 1, -1, -1):
        s = b[i]
        for c in range(i + 1, k):
            s -= A[i, c] * b[c]
        b[i] = s / A[i, i]


@njit(cache=True, error_model="numpy", inline="always")
def lu_solve_matrix(A, piv, k, B, ncol):
    """B ← A⁻¹ B in place on B's leading k×ncol block with the factors of :func:`lu_factor`
    (:func:`lu_solve` for every column at once, without taking column views)."""
    for j in range(k):
        p = piv[j]
        if p != j:
            for b in range(ncol):
                t = B[j, b]
                B[j, b] = B[p, b]
                B[p, b] = t
    for i in range(k):
        for c in range(i):
            f = A[i, c]
            for b in range(ncol):
                B[i, b] -= f * B[c, b]
    for i in range(k - 1, -1, -1):
        for c in range(i + 1, k):
            f = A[i, c]
            for b in range(ncol):
                B[i, b] -= f * B[c, b]
        inv = 1.0 / A[i, i]
        for b in range(ncol):
            B[i, b] *= inv


@njit(cache=True, error_model="numpy", inline="always")
def copy_vector(src, dst):
    """dst[:] = src for 1-D arrays of equal length (an explicit loop: numba's slice assignment
    goes through its generic broadcasting path, ~10× slower on the filter's 8-vectors)."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@njit(cache=True, error_model="numpy", inline="always")
def copy_matrix(src, dst):
    """dst[:, :] = src for 2-D arrays of equal shape (see :func:`copy_vector`)."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]
