"""Estimate per-anchor range offset and scale from a recording with a truth trajectory.

For every range row i to anchor a inside the truth's time span (the overlap only; no
extrapolation), the truth is interpolated linearly at the row's stamp, giving the true distance

    d_i = ‖(x(t_i), y(t_i), z̄) − p_a‖        (z̄: the tag height, ``--tag-z``)

and the model ``r_i = scale_a · d_i + offset_a + ε_i`` (forktrack.calibration.model) is fitted per
anchor by Huber M-estimation solved with iteratively reweighted least squares (IRLS):

    weights w_i = min(1, k·s / |e_i|),   k = 1.345,   s = 1.4826 · MAD(e)   (re-estimated each step)

until the parameters change by less than 1e-9 or after 100 iterations. The Huber loss keeps the
fit linear-regression-efficient on Gaussian errors while NLOS excess ranges (positive, heavy tail)
and timing outliers get bounded influence. Reported per anchor: ``sigma_m`` = 1.4826·MAD of the
final residuals (a robust σ), and ``rows`` used. An anchor with fewer than ``min_rows`` rows in the
overlap is refused by name; if its true distances span less than ``min_span_m`` (a static tag),
only the offset is fitted (scale 1) and the fit records it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..anchor_ids import natural_sorted
from ..errors import DataError
from ..streams import Anchors, RangeStream, Truth
from .model import AnchorCalibration, RangeCalibration

HUBER_K = 1.345
MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class FitOptions:
    tag_z_m: float
    min_rows: int = 30
    min_span_m: float = 1.0  #: below this spread (p95 − p5) of true distance, fit the offset only


def huber_line(d: np.ndarray, r: np.ndarray, *, fit_scale: bool = True) -> tuple[float, float, np.ndarray]:
    """Huber IRLS fit of ``r = scale·d + offset`` (or ``r − d = offset`` when not ``fit_scale``);
    returns (offset, scale, residuals)."""
    X = np.column_stack([np.ones_like(d), d]) if fit_scale else np.ones((d.size, 1))
    y = r if fit_scale else r - d
    w = np.ones_like(d)
    beta = np.full(X.shape[1], np.inf)
    for _ in range(100):
        sw = np.sqrt(w)
        new = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
        e = y - X @ new
        s = max(MAD_TO_SIGMA * float(np.median(np.abs(e - np.median(e)))), 1e-6)
        w = np.minimum(1.0, HUBER_K * s / np.maximum(np.abs(e), 1e-12))
        done = bool(np.max(np.abs(new - beta)) < 1e-9)
        beta = new
        if done:
            break
    offset, scale = (float(beta[0]), float(beta[1])) if fit_scale else (float(beta[0]), 1.0)
    return offset, scale, r - (scale * d + offset)


def true_distances(ranges: RangeStream, anchors: Anchors, truth: Truth, tag_z_m: float):
    """(rows inside the truth's span, true distance d of each of those rows)."""
    inside = (ranges.t_s >= truth.t_s[0]) & (ranges.t_s <= truth.t_s[-1])
    idx = np.flatnonzero(inside)
    x = np.interp(ranges.t_s[idx], truth.t_s, truth.x_m)
    y = np.interp(ranges.t_s[idx], truth.t_s, truth.y_m)
    row = {a: j for j, a in enumerate(anchors.anchor_id.tolist())}
    j = np.array([row[a] for a in ranges.anchor_id[idx].tolist()], dtype=np.int64)
    p = anchors.positions()
    d = np.sqrt((x - p[j, 0]) ** 2 + (y - p[j, 1]) ** 2 + (tag_z_m - p[j, 2]) ** 2)
    return idx, d


def fit_calibration(
    ranges: RangeStream, anchors: Anchors, truth: Truth, opts: FitOptions, *, source: str | None = None
) -> RangeCalibration:
    """Per-anchor offset and scale (module docstring); refuses anchors with too few rows."""
    if len(truth) < 2:
        raise DataError("the truth needs at least two samples", field="--truth")
    idx, d = true_distances(ranges, anchors, truth, opts.tag_z_m)
    ids = ranges.anchor_id[idx]
    out = {}
    few = []
    offset_only = []
    for aid in natural_sorted(set(anchors.anchor_id.tolist())):
        sel = ids == aid
        n = int(np.count_nonzero(sel))
        if n < opts.min_rows:
            few.append(f"{aid} ({n} rows)")
            continue
        da, ra = d[sel], ranges.range_m[idx][sel]
        span = float(np.percentile(da, 95) - np.percentile(da, 5))
        fit_scale = span >= opts.min_span_m
        if not fit_scale:
            offset_only.append(aid)
        offset, scale, e = huber_line(da, ra, fit_scale=fit_scale)
        sigma = MAD_TO_SIGMA * float(np.median(np.abs(e - np.median(e))))
        out[aid] = AnchorCalibration(round(offset, 6), round(scale, 8), round(sigma, 6), n)
    if few:
        reason = (
            f"too few ranges inside the truth's span for anchor(s) {', '.join(few)}; need {opts.min_rows}"
        )
        raise DataError(reason, file=source, field="anchor_id")
    fit = {
        "method": "Huber IRLS (k = 1.345, MAD scale) of range = scale * d + offset",
        "tag_z_m": opts.tag_z_m,
        "overlap_s": [float(truth.t_s[0]), float(truth.t_s[-1])],
        "rows_in_overlap": int(idx.size),
        "rows_outside_overlap": int(len(ranges) - idx.size),
    }
    if offset_only:
        fit["offset_only"] = offset_only
    return RangeCalibration(out, fit=fit)
