"""Per-cell accuracy maps of a layout: link counts, k-th best anchor, HDOP, CRLB and NLOS bias.

Symbols (per cell p, anchor i; metres):

- dᵢ direct 3-D distance, Lᵢ propagation path (the bounce path for NLOS-hard), class cᵢ;
- apparent distance L'ᵢ = max(Lᵢ + μ_c(Lᵢ), 0) and range noise σᵢ = σ_c(L'ᵢ) from the channel
  profile (as the UWB sensor draws them);
- detection probability qᵢ = Φ((P̄_c(L'ᵢ) − P_min) / σ_P,c(L'ᵢ)) from the profile's RSS mean and
  spread and its minimum power (qᵢ = 1 without a minimum power; 0 for OUT); a link *counts* in the
  class maps when qᵢ ≥ ½;
- uᵢ = ∂dᵢ/∂(x, y) = (p − aᵢ)_xy / dᵢ, the row of the locator's range Jacobian (eq. 4: the 3-D
  distance with the tag height fixed, so |uᵢ| = cos(elevation) ≤ 1).

Fisher information of one UWB cycle (two-way ranges independent, Gaussian):

    J = Σᵢ wᵢ uᵢ uᵢᵀ,   wᵢ = qᵢ / σᵢ²         (a missed range carries no information)

**CRLB** = √tr(J⁻¹) [m], the smallest RMS 2-D error of any unbiased single-cycle position
estimate; with the 2 × 2 closed form tr(J⁻¹) = (J_xx + J_yy) / (J_xx J_yy − J_xy²).
**HDOP** = √tr((Σ uᵢuᵢᵀ)⁻¹) over the counted links (geometry only, unit σ).
**Range bias**: the locator models every range as dᵢ, after the campaigns' range-bias
correction r ↦ C(r) that inverts the LOS offset curve (:func:`forktrack.channel.invert_offset`:
the locator cannot know a link's class). A link therefore keeps the residual

    βᵢ = ρ_c(Lᵢ) + (Lᵢ − dᵢ),   ρ_c(L) = C(max(L + μ_c(L), 0)) − L

(ρ is tabulated once per profile on a 1 cm grid and interpolated): for NLOS-hard the bounce
path's excess Lᵢ − dᵢ (metres), for NLOS-soft the soft-minus-LOS offset, for LOS what the
inversion of a jagged offset table cannot undo (the gtec tables jump by up to 0.2 m between
rows). The locator weighs every range with one σ (``LocatorConfig.range_sigma_m``), so through
its least-squares gain the position shifts by

    b = H⁻¹ Σᵢ qᵢ uᵢ βᵢ,   H = Σᵢ qᵢ uᵢ uᵢᵀ

Maps: ``bias`` = |b| over all links, ``nlos_hard_bias`` = |b| with only the NLOS-hard βᵢ (the
bounce term alone: what a bound that ignores bias misses in NLOS cells).
**Total** = √(CRLB² + |b|²), the RMS error bound of that biased
estimator to first order. Cells with fewer than 3 counted links (the locator cannot initialise)
and cells with a singular J get CRLB, HDOP, bias and total = +inf.
**k-th best anchor**: the mean RSS [dBm] of the k-th strongest counted link (NaN if fewer).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import ndtr

from ..channel import invert_offset
from ..streams import LinkClass
from .links import FloorLinks

MIN_LINKS = 3  #: counted links a cell needs to be covered (the locator initialises from 3 ranges)
_SINGULAR = 1e-9  #: det(J) below this fraction of tr(J)² counts as singular


@dataclass(frozen=True)
class LinkWeights:
    """Per-link quantities of the bound: detection probability q, weight w = q/σ² [1/m²], excess
    β [m], counted flag, mean RSS [dBm]."""

    q: np.ndarray
    w: np.ndarray
    beta_m: np.ndarray
    hard: np.ndarray
    counted: np.ndarray
    rss_dbm: np.ndarray


RESIDUAL_STEP_M = 0.01  #: grid of the tabulated correction residual ρ_c(L) [m]


@lru_cache(maxsize=8)
def correction_residual(profile) -> tuple[np.ndarray, np.ndarray]:
    """(grid L [m], (3, n) ρ_c(L) [m]): what remains of a noise-free range of path L and class c
    after the LOS range-bias correction (module docstring)."""
    grid = np.arange(0.0, profile.max_range_m + 1.0, RESIDUAL_STEP_M)
    rho = np.empty((3, grid.shape[0]))
    for c in range(3):
        cls = np.full(grid.shape[0], c)
        apparent = np.maximum(grid + profile.lookup("offset_m", cls, grid), 0.0)
        corrected = invert_offset(profile, np.zeros_like(cls), apparent)
        rho[c] = np.where(np.isfinite(corrected), corrected, apparent) - grid
    return grid, rho


def link_weights(links: FloorLinks, profile) -> LinkWeights:
    """Evaluate the channel profile on every usable link (module docstring); OUT links get w = 0."""
    cls = links.link_class
    usable = (cls != int(LinkClass.OUT)) & np.isfinite(links.path_m)
    idx = np.flatnonzero(usable)
    c = cls.ravel()[idx]
    path = links.path_m.ravel()[idx]
    offset = profile.lookup("offset_m", c, path)
    apparent = np.maximum(path + offset, 0.0)
    _, sigma, rss, rss_sigma = profile.curves(c, apparent)
    if profile.min_power_dbm is None:
        q = np.ones_like(apparent)
    else:
        q = ndtr((rss - profile.min_power_dbm) / np.maximum(rss_sigma, 1e-6))
    grid, rho = correction_residual(profile)
    pos = np.clip(path / RESIDUAL_STEP_M, 0.0, grid.shape[0] - 1.000001)
    i0 = pos.astype(np.int64)
    frac = pos - i0
    residual = rho[c, i0] * (1.0 - frac) + rho[c, i0 + 1] * frac + (path - links.distance_m.ravel()[idx])
    hard = c == int(LinkClass.NLOS_HARD)

    def dense(v: np.ndarray, fill: float) -> np.ndarray:
        out = np.full(cls.shape, fill)
        out.ravel()[idx] = v
        return out

    return LinkWeights(
        q=dense(q, 0.0),
        w=dense(q / np.maximum(sigma, 1e-4) ** 2, 0.0),
        beta_m=dense(residual, 0.0),
        hard=dense(hard, 0.0).astype(bool),
        counted=dense(q >= 0.5, 0.0).astype(bool),
        rss_dbm=dense(rss, np.nan),
    )


def _inv_trace(jxx: np.ndarray, jxy: np.ndarray, jyy: np.ndarray, ok: np.ndarray):
    """(tr(J⁻¹), det, ok) of 2 × 2 symmetric matrices; ``ok`` also requires det > 0 (relative)."""
    tr = jxx + jyy
    det = jxx * jyy - jxy * jxy
    ok = ok & (det > _SINGULAR * tr * tr) & (tr > 0)
    safe = np.where(ok, det, 1.0)
    return np.where(ok, tr / safe, np.inf), safe, ok


@dataclass(frozen=True)
class CellMaps:
    """(N,) per-cell values for N tag positions (see module docstring for each)."""

    n_los: np.ndarray
    n_soft: np.ndarray
    n_hard: np.ndarray
    n_counted: np.ndarray
    kth_best_rss_dbm: np.ndarray
    hdop: np.ndarray
    crlb_m: np.ndarray
    bias_m: np.ndarray
    hard_bias_m: np.ndarray
    total_m: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        return np.isfinite(self.crlb_m)


def cell_maps(links: FloorLinks, profile, *, kth: int = 4) -> CellMaps:
    """All per-cell maps of one layout (module docstring)."""
    lw = link_weights(links, profile)
    return maps_from_weights(links, lw, kth=kth)


def maps_from_weights(links: FloorLinks, lw: LinkWeights, *, kth: int = 4) -> CellMaps:
    cls, cnt = links.link_class, lw.counted
    n_counted = cnt.sum(axis=1)
    enough = n_counted >= MIN_LINKS
    ux, uy, w = links.ux, links.uy, lw.w
    jxx, jxy, jyy = (w * ux * ux).sum(1), (w * ux * uy).sum(1), (w * uy * uy).sum(1)
    tr_inv, _, ok = _inv_trace(jxx, jxy, jyy, enough)
    q = lw.q
    qxx, qxy, qyy = (q * ux * ux).sum(1), (q * ux * uy).sum(1), (q * uy * uy).sum(1)
    _, qdet, qok = _inv_trace(qxx, qxy, qyy, ok)

    def bias_of(beta: np.ndarray) -> np.ndarray:
        gx, gy = (q * ux * beta).sum(1), (q * uy * beta).sum(1)
        bx, by = (qyy * gx - qxy * gy) / qdet, (qxx * gy - qxy * gx) / qdet
        return np.where(qok, np.hypot(bx, by), np.inf)

    bias = bias_of(lw.beta_m)
    hard_bias = bias_of(np.where(lw.hard, lw.beta_m, 0.0))
    c1 = cnt.astype(float)
    hxx, hxy, hyy = (c1 * ux * ux).sum(1), (c1 * ux * uy).sum(1), (c1 * uy * uy).sum(1)
    h_tr, _, _ = _inv_trace(hxx, hxy, hyy, enough)
    crlb = np.sqrt(tr_inv)
    rss = np.where(cnt, lw.rss_dbm, -np.inf)
    kth_rss = np.full(cls.shape[0], np.nan)
    if cls.shape[1] >= kth:
        part = -np.partition(-rss, kth - 1, axis=1)[:, kth - 1]
        kth_rss = np.where(np.isfinite(part), part, np.nan)
    return CellMaps(
        n_los=(cnt & (cls == int(LinkClass.LOS))).sum(1),
        n_soft=(cnt & (cls == int(LinkClass.NLOS_SOFT))).sum(1),
        n_hard=(cnt & (cls == int(LinkClass.NLOS_HARD))).sum(1),
        n_counted=n_counted,
        kth_best_rss_dbm=kth_rss,
        hdop=np.sqrt(h_tr),
        crlb_m=crlb,
        bias_m=bias,
        hard_bias_m=hard_bias,
        total_m=np.sqrt(crlb**2 + bias**2),
    )
