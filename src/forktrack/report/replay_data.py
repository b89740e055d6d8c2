"""What a replay page draws, sampled on a regular frame grid and quantised to small integers.

Frames: t_k = t0 + k / frame_hz, k = 0 … K−1 (``frame_hz`` 25 by default), spanning the truth,
the estimates and the UWB cycles. Every series is sampled at the t_k:

* truth (vehicle centre, world frame): linear interpolation of the truth samples, x(t_k), y(t_k);
* an estimate: the last locator output at or before t_k (a filter's state holds between its
  updates); ``null`` before the filter's first fix;
* covariance: σx = √Pxx, σy = √Pyy and ρ = Pxy / (σx σy) of that same output; the page draws the
  95 % ellipse {d : dᵀ P⁻¹ d ≤ χ²₂(0.95) = 5.991};
* error: e_k = |p̂(t_k) − p(t_k)|, the 2-D distance from the held estimate to the interpolated truth.

UWB cycles keep their own stamps: per cycle and anchor, the link class (0 LOS, 1 NLOS-soft,
2 NLOS-hard, 3 out of range, −1 unknown: real logs) and the measured range projected on the floor,
r_h = √(max(r² − (z_a − z̄)², 0)) with anchor height z_a and tag height z̄ (the page draws a tick at
r_h along the tag → anchor line, so a range longer than the true distance shows as a tick beyond
the anchor).

Quantisation (to keep a 78 s run's page well under 1.5 MB): positions and ranges in centimetres,
σ and errors in millimetres, ρ in thousandths, times in milliseconds, as JSON integers
(``null`` = missing). A centimetre grid moves a point by at most 0.71 cm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..streams import LINK_CLASS_COLOURS, LINK_CLASS_NAMES, Anchors, RangeStream
from .floorplan import FloorPlan

#: colours of the estimates, in configuration order (none of them a link-state colour)
ESTIMATE_COLOURS = ("#ff7f0e", "#9467bd", "#17becf", "#e377c2", "#8c564b", "#bcbd22")
TRUTH_COLOUR = "#000000"
UNKNOWN_LINK_COLOUR = "#9e9e9e"
PAYLOAD_VERSION = 1


@dataclass(frozen=True)
class Track:
    """A 2-D trajectory: stamps [s], position [m], optional position covariance [m²]."""

    name: str
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    cov_xx: np.ndarray | None = None
    cov_xy: np.ndarray | None = None
    cov_yy: np.ndarray | None = None
    mae_m: float | None = None  #: the run's score of this configuration, shown in the legend


@dataclass(frozen=True)
class Cycles:
    """UWB cycles: stamps (N,) [s], ranges (N, M) [m] (NaN = no range) and link classes (N, M)
    (−1 unknown), columns in the order of the replay's anchors."""

    t_s: np.ndarray
    range_m: np.ndarray
    link_class: np.ndarray


@dataclass(frozen=True)
class ReplaySource:
    """Everything a replay shows; ``truth`` and ``cycles`` may be None (a real log)."""

    title: str
    subtitle: str
    floor: FloorPlan | None
    anchors: Anchors | None
    tag_z_m: float
    estimates: Sequence[Track]
    truth: Track | None = None
    cycles: Cycles | None = None
    zones: Sequence[tuple[float, float, float, float, int]] = ()  #: (x_min, y_min, x_max, y_max, quality)
    notes: Sequence[str] = field(default_factory=tuple)


def cycles_from_ranges(ranges: RangeStream, anchors: Anchors) -> Cycles:
    """UWB cycles of a range stream: rows grouped by ``seq``, stamped with the cycle's first row.

    An anchor without a row in a cycle whose other links carry link classes is out of range (3);
    without link classes (a real log) it is unknown (−1). Missing ``seq`` numbers (cycles where no
    anchor answered) are filled in at stamps interpolated between their neighbours, with every
    link out of range (or unknown)."""
    ids = [str(a) for a in anchors.anchor_id]
    column = {a: j for j, a in enumerate(ids)}
    seq = np.asarray(ranges.seq, np.int64)
    if seq.shape[0] == 0:
        empty = np.zeros((0, len(ids)))
        return Cycles(np.zeros(0), empty, empty.astype(np.int64))
    known, first = np.unique(seq, return_index=True)
    all_seq = np.arange(known[0], known[-1] + 1)
    t = np.interp(all_seq, known, np.asarray(ranges.t_s, float)[first])
    row = seq - known[0]
    has_class = np.asarray(ranges.link_class) >= 0
    labelled = np.zeros(all_seq.shape[0], bool)
    labelled[row[has_class]] = True
    if has_class.all():
        labelled[:] = True  # a simulated run: an empty cycle is all out of range
    r = np.full((all_seq.shape[0], len(ids)), np.nan)
    cls = np.full((all_seq.shape[0], len(ids)), -1, np.int64)
    cls[labelled] = 3
    col = np.array([column.get(str(a), -1) for a in ranges.anchor_id], np.int64)
    ok = col >= 0
    r[row[ok], col[ok]] = np.asarray(ranges.range_m, float)[ok]
    cls[row[ok], col[ok]] = np.asarray(ranges.link_class, np.int64)[ok]
    return Cycles(t, r, cls)


def frame_times(source: ReplaySource, frame_hz: float) -> np.ndarray:
    """The regular frame grid covering the truth, every estimate and the cycles."""
    spans = [tr.t_s for tr in source.estimates if len(tr.t_s)]
    if source.truth is not None:
        spans.append(source.truth.t_s)
    if source.cycles is not None and len(source.cycles.t_s):
        spans.append(source.cycles.t_s)
    t0 = min(float(s[0]) for s in spans)
    t1 = max(float(s[-1]) for s in spans)
    return t0 + np.arange(math.floor((t1 - t0) * frame_hz + 1e-9) + 1) / frame_hz


def held_index(t_s: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Index of the last sample at or before each frame (−1 before the first sample)."""
    return np.searchsorted(np.asarray(t_s, float), frames + 1e-9, side="right") - 1


def _ints(values: np.ndarray, scale: float, limit: float = 2e9) -> list:
    """round(values · scale) as a list of ints, None where not finite."""
    v = np.asarray(values, float) * scale
    good = np.isfinite(v)
    q = np.round(np.clip(np.where(good, v, 0.0), -limit, limit)).astype(np.int64)
    return [int(a) if g else None for a, g in zip(q.tolist(), good.tolist(), strict=True)]


def sample_estimate(track: Track, frames: np.ndarray, truth_xy: np.ndarray | None) -> dict:
    """One configuration's series on the frame grid (see the module docstring for units)."""
    i = held_index(track.t_s, frames)
    have = i >= 0
    j = np.maximum(i, 0)

    def held(a):
        return np.where(have, np.asarray(a, float)[j], np.nan)

    x, y = held(track.x_m), held(track.y_m)
    mae = track.mae_m if track.mae_m is not None and math.isfinite(track.mae_m) else None
    out = {"name": track.name, "mae_m": mae, "x": _ints(x, 100), "y": _ints(y, 100)}
    if track.cov_xx is not None:
        sx, sy = np.sqrt(np.maximum(held(track.cov_xx), 0)), np.sqrt(np.maximum(held(track.cov_yy), 0))
        with np.errstate(invalid="ignore", divide="ignore"):
            rho = np.clip(held(track.cov_xy) / (sx * sy), -1.0, 1.0)
        out |= {"sx": _ints(sx, 1000), "sy": _ints(sy, 1000), "rho": _ints(np.nan_to_num(rho), 1000)}
    if truth_xy is not None:
        out["err"] = _ints(np.hypot(x - truth_xy[:, 0], y - truth_xy[:, 1]), 1000)
    return out


def horizontal_ranges(cycles: Cycles, anchors: Anchors, tag_z_m: float) -> np.ndarray:
    """(N, M) measured ranges projected on the floor, r_h = √(max(r² − (z_a − z̄)², 0)) [m]."""
    dz = np.asarray(anchors.z_m, float)[None, :] - tag_z_m
    return np.sqrt(np.maximum(cycles.range_m**2 - dz**2, 0.0))


def _floor_payload(source: ReplaySource) -> dict:
    out = {"walls": [], "boxes": [], "zones": [], "anchors": []}
    if source.floor is not None:
        walls, boxes = source.floor.polygons()
        out["walls"] = [_ints(p.ravel(), 100) for p in walls]
        out["boxes"] = [_ints(p.ravel(), 100) for p in boxes]
    out["zones"] = [[*_ints(np.array(z[:4]), 100), int(z[4])] for z in source.zones]
    if source.anchors is not None:
        a = source.anchors
        out["anchors"] = [
            {"id": str(i), "x": round(x * 100), "y": round(y * 100), "z": round(z * 100)}
            for i, x, y, z in zip(a.anchor_id.tolist(), a.x_m.tolist(), a.y_m.tolist(), a.z_m.tolist(),
                                  strict=True)
        ]  # fmt: skip
    return out


def _bounds(source: ReplaySource, truth_xy: np.ndarray | None, margin_m: float = 0.8) -> list[float]:
    """(xmin, xmax, ymin, ymax) [m] of the view: the building and the anchors when there is a
    building (a diverged estimate far outside it must not shrink the hall), else every point."""
    pts = [] if source.anchors is None else [source.anchors.positions()[:, :2]]
    if source.floor is not None and len(source.floor.walls):
        pts += [p.reshape(-1, 2) for p in source.floor.polygons()]
    else:  # the middle 99 % of each estimate: a diverged stretch must not shrink the view to a dot
        for tr in source.estimates:
            xy = np.column_stack([tr.x_m, tr.y_m])
            xy = xy[np.all(np.isfinite(xy), axis=1)]
            if len(xy):
                pts.append(np.percentile(xy, [0.5, 99.5], axis=0))
        pts += [] if truth_xy is None else [truth_xy]
    allp = np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in pts] + [np.zeros((0, 2))])
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if allp.shape[0] == 0:
        allp = np.array([[-1.0, -1.0], [1.0, 1.0]])
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    return [round(float(v), 3) for v in (lo[0], hi[0], lo[1], hi[1])]


def replay_payload(source: ReplaySource, frame_hz: float = 25.0) -> dict:
    """The JSON-able data of a replay page (module docstring: sampling, units, quantisation)."""
    frames = frame_times(source, frame_hz)
    truth_xy = None
    payload: dict = {"version": PAYLOAD_VERSION, "title": source.title, "subtitle": source.subtitle}
    if source.truth is not None:
        tt = source.truth
        truth_xy = np.column_stack([np.interp(frames, tt.t_s, tt.x_m), np.interp(frames, tt.t_s, tt.y_m)])
        outside = (frames < tt.t_s[0] - 1e-9) | (frames > tt.t_s[-1] + 1e-9)
        truth_xy[outside] = np.nan
    payload |= {
        "t0": round(float(frames[0]), 6),
        "hz": frame_hz,
        "frames": int(frames.shape[0]),
        "bounds": _bounds(source, truth_xy),
        "tag_z_cm": round(source.tag_z_m * 100),
        "link_names": list(LINK_CLASS_NAMES),
        "link_colours": list(LINK_CLASS_COLOURS),
        "unknown_colour": UNKNOWN_LINK_COLOUR,
        "truth_colour": TRUTH_COLOUR,
        "notes": list(source.notes),
        **_floor_payload(source),
    }
    payload["truth"] = (
        None if truth_xy is None else {"x": _ints(truth_xy[:, 0], 100), "y": _ints(truth_xy[:, 1], 100)}
    )
    payload["configs"] = [
        sample_estimate(tr, frames, truth_xy) | {"colour": ESTIMATE_COLOURS[k % len(ESTIMATE_COLOURS)]}
        for k, tr in enumerate(source.estimates)
    ]
    payload["cycles"] = _cycles_payload(source)
    return payload


def _cycles_payload(source: ReplaySource) -> dict | None:
    c = source.cycles
    if c is None or source.anchors is None or len(c.t_s) == 0:
        return None
    rh = horizontal_ranges(c, source.anchors, source.tag_z_m)
    digits = np.where(c.link_class >= 0, c.link_class, 9).astype(np.int64)
    return {
        "t_ms": _ints(c.t_s, 1000),
        "range_cm": [_ints(rh[:, j], 100) for j in range(rh.shape[1])],
        # one character per cycle: '0'…'3' the link class, '-' unknown
        "cls": [
            "".join("-" if d == 9 else str(d) for d in digits[:, j].tolist()) for j in range(rh.shape[1])
        ],
    }
