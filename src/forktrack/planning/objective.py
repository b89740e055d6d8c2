"""The placement objective: a layout's score from per-cell information sums (lower is better).

Per evaluation cell, from the links of the layout's anchors (:mod:`.bound` symbols):
S = (J, H, g, n, n_LOS) with J = Σ wᵢuᵢuᵢᵀ, H = Σ qᵢuᵢuᵢᵀ, g = Σ qᵢuᵢβᵢ, the counted links n and
the counted LOS links n_LOS (10 sums). The per-cell error is

    e = √(tr J⁻¹ + |H⁻¹ g|²)                     if n ≥ 3 and J is regular (CRLB with NLOS bias)
    e = E_CAP · (1 − n / 6)                       otherwise (not covered: a penalty that still
                                                  rewards hearing more anchors)

with E_CAP = 2 m, above any covered cell's error in practice. Objectives over the M cells of the
work area (``f₄`` = fraction of cells with n_LOS ≥ 4):

- ``p95``       P₉₅(e) + 0.1 · mean(e)          [m]
- ``coverage4`` (1 − f₄) + 0.01 · mean(e) / E_CAP
- ``mix``       ½ P₉₅(e) + ½ mean(e) + 0.5 m · (1 − f₄)
- ``mean``      mean(e)                          [m]: on the route work area, whose points weigh
                                                  the time spent there, the bound's estimate of
                                                  the campaign's MAE (the mean error over time)

The small mean terms break ties between layouts of equal percentile or coverage (common while
few anchors are placed). Arrays may carry a trailing candidate axis: every function works on
(M,) or (M, C) and returns a scalar or (C,).
"""

from __future__ import annotations

import numpy as np

from .bound import MIN_LINKS, LinkWeights
from .links import FloorLinks

E_CAP_M = 2.0  #: error charged to a cell with fewer than 3 anchors heard [m]
OBJECTIVES = ("p95", "coverage4", "mix", "mean")
_SINGULAR = 1e-9


N_TERMS = 10  #: rows of :func:`link_terms`
N_ROW, LOS_ROW = 8, 9


def link_terms(links: FloorLinks, lw: LinkWeights) -> np.ndarray:
    """(10, N, M) per-link terms: w ux², w ux uy, w uy², q ux², q ux uy, q uy², q ux β, q uy β,
    counted, counted LOS."""
    w, q, ux, uy, beta = lw.w, lw.q, links.ux, links.uy, lw.beta_m
    los = lw.counted & (links.link_class == 0)
    return np.stack(
        [
            w * ux * ux,
            w * ux * uy,
            w * uy * uy,
            q * ux * ux,
            q * ux * uy,
            q * uy * uy,
            q * ux * beta,
            q * uy * beta,
            lw.counted.astype(float),
            los.astype(float),
        ]
    )


def _regular(xx, xy, yy):
    tr = xx + yy
    det = xx * yy - xy * xy
    return (det > _SINGULAR * tr * tr) & (tr > 0), tr, det


def cell_errors(sums: np.ndarray) -> np.ndarray:
    """Per-cell error e (module docstring) from summed terms (10, M[, C]) → (M[, C])."""
    n = sums[N_ROW]
    ok_j, tr, det = _regular(sums[0], sums[1], sums[2])
    ok_h, _, hdet = _regular(sums[3], sums[4], sums[5])
    ok = (n >= MIN_LINKS - 1e-9) & ok_j & ok_h
    d, hd = np.where(ok, det, 1.0), np.where(ok, hdet, 1.0)
    gx, gy = sums[6], sums[7]
    bx, by = (sums[5] * gx - sums[4] * gy) / hd, (sums[3] * gy - sums[4] * gx) / hd
    e = np.sqrt(np.abs(tr / d) + bx * bx + by * by)
    return np.where(ok, e, E_CAP_M * (1.0 - np.minimum(n, 6.0) / 6.0))


def score(name: str, sums: np.ndarray) -> np.ndarray | float:
    """The objective ``name`` of summed terms (10, M[, C])."""
    e = cell_errors(sums)
    mean = e.mean(axis=0)
    if name == "mean":
        return mean
    f4 = (sums[LOS_ROW] >= 4 - 1e-9).mean(axis=0)
    if name == "coverage4":
        return (1.0 - f4) + 0.01 * mean / E_CAP_M
    p95 = np.percentile(e, 95, axis=0, method="inverted_cdf")
    if name == "p95":
        return p95 + 0.1 * mean
    if name == "mix":
        return 0.5 * p95 + 0.5 * mean + 0.5 * (1.0 - f4)
    raise ValueError(f"unknown objective {name!r}")


def objective_parts(sums: np.ndarray) -> dict:
    """Readable parts of a layout's objective (for the report): p95 / mean error, coverage."""
    e = cell_errors(sums)
    return {
        "p95_error_m": round(float(np.percentile(e, 95, method="inverted_cdf")), 6),
        "mean_error_m": round(float(e.mean()), 6),
        "fraction_covered": round(float((sums[N_ROW] >= MIN_LINKS - 1e-9).mean()), 6),
        "fraction_los_ge_4": round(float((sums[LOS_ROW] >= 4 - 1e-9).mean()), 6),
    }
