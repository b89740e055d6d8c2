"""The GTEC UWB plugin tables (shipped in ``forktrack/data/gtec-uwb-tables``) as channel profiles.

The CSV files are read unmodified (columns in mm / dBm / dB, row i at d = 0.1·i m); every change
needed to use them safely is made here, with a comment, an entry in the profile's ``notes`` and a
test (tests/test_channel.py). docs/channel.md explains each decision.

Also here: the offset model shared by the UWB sensor and the locator,

    L' = g(L) = max(L + offset_c(L), 0)        (apparent distance, m)

with its inverse for range-bias correction (paper §4.2), and the rostoa range-bias tables.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from typing import Any

import numpy as np

from ..errors import ProfileError
from ..streams import LinkClass
from .profile import ChannelProfile

DATA_DIR = "gtec-uwb-tables"
LUT_2020 = "uwb_plugin_lut_2020-01-30_c9958e7.csv"
LUT_2019 = "uwb_plugin_lut_2019-09-06_397d05c.csv"
GTEC_STEP_M = 0.1  #: LUT row spacing [m]
GTEC_MIN_POWER_DBM = -94.5  #: 2020 plugin power cut, all three classes [dBm]
GTEC_2020_MAX_RANGE_M = 14.0  #: 2020 plugin: no measurement when path length L > 14 m
GTEC_2019_MAX_RANGE_M = 15.0  #: 2019 table end (151 rows); chosen as its max range
GTEC_2020_VALID_SPAN_M = (4.0, 12.0)  #: span of the measurements behind the 2020 networks [m]
RSS_SIGMA_FLOOR_DB = 0.1  #: minimum RSS σ [dB] (2019 NLOS_H falls to 1e-4 dB)
#: CSV column suffix per LinkClass row (soft = ``NLOS_S``, hard = ``NLOS_H``).
CSV_SUFFIX: tuple[str, ...] = ("LOS", "NLOS_S", "NLOS_H")

_SOURCE_2020 = (
    "GTEC Gazebo UWB plugin LUT, valentinbarral/gazebosensorplugins src/UwbPlugin.cpp, "
    "commits 6a229c3..c9958e7 (2020-01); MIT, (c) 2020 GTEC, University of A Coruna"
)
_SOURCE_2019 = (
    "GTEC Gazebo UWB plugin LUT, valentinbarral/gazebosensorplugins src/UwbPlugin.cpp, "
    "commit 397d05c (2019-09-06); MIT, (c) 2020 GTEC, University of A Coruna"
)


def data_file(*parts: str) -> Traversable:
    """A file of the shipped GTEC data (works from an installed wheel: importlib.resources)."""
    node = resources.files("forktrack") / "data" / DATA_DIR
    for p in parts:
        node = node / p
    return node


def read_lut(filename: str) -> dict[str, np.ndarray]:
    """Raw columns of a shipped plugin LUT CSV (original units), checking the 0.1 m row grid."""
    text = data_file(filename).read_text(encoding="utf-8")
    rows = list(csv.DictReader(io.StringIO(text)))
    if not rows:
        raise ProfileError("empty table", file=filename)
    cols = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    if not np.allclose(cols["distance_m"], GTEC_STEP_M * np.arange(len(rows)), atol=1e-9):
        raise ProfileError("distance_m is not 0.1·row", file=filename, field="distance_m")
    return cols


def _class_table(cols: dict[str, np.ndarray], prefix: str, divisor: float = 1.0) -> np.ndarray:
    """(3, n) table of columns ``<prefix>_<suffix>`` in LinkClass row order, divided by ``divisor``."""
    return np.stack([cols[f"{prefix}_{s}"] / divisor for s in CSV_SUFFIX])


def _floor_rss_sigma(rss_sigma_db: np.ndarray, grid_m: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """σ_RSS ← max(σ_RSS, RSS_SIGMA_FLOOR_DB); returns the table and one note per affected class."""
    notes = []
    for c, s in enumerate(CSV_SUFFIX):
        low = rss_sigma_db[c] < RSS_SIGMA_FLOOR_DB
        if np.any(low):
            d = grid_m[low]
            notes.append(
                f"rssStd_dB_{s}: {int(low.sum())} rows below {RSS_SIGMA_FLOOR_DB} dB "
                f"(min {rss_sigma_db[c].min():.3g} dB, between {d[0]:.1f} and {d[-1]:.1f} m) "
                f"floored to {RSS_SIGMA_FLOOR_DB} dB"
            )
    return np.maximum(rss_sigma_db, RSS_SIGMA_FLOOR_DB), notes


def gtec_2020_profile() -> ChannelProfile:
    """Built-in ``gtec-2020``: the 2020 plugin LUT (141 rows, 0–14 m) in SI units with the offset
    model L' = L + offset(L) (LOS, NLOS-soft; NLOS-hard offset 0), power cut −94.5 dBm, L ≤ 14 m."""
    cols = read_lut(LUT_2020)
    n = cols["distance_m"].shape[0]
    grid = GTEC_STEP_M * np.arange(n)
    offset = np.zeros((3, n))
    offset[LinkClass.LOS] = cols["rangingOffset_mm_LOS"] / 1000.0
    offset[LinkClass.NLOS_SOFT] = cols["rangingOffset_mm_NLOS_S"] / 1000.0
    # NLOS_H has no offset column: its excess comes from the reflected path length → offset 0.
    sigma = _class_table(cols, "rangingStd_mm", 1000.0)
    # QUIRK 1: rangingStd_mm_NLOS_H is negative (−12.192 mm, −2.799 mm) for d ≤ 3.2 m; the plugin
    # would hand a negative σ to std::normal_distribution (undefined behaviour). Clamp those rows
    # to the column's first positive value (a plateau extending the curve's start, like the other
    # columns' own start plateaus) rather than 0 (noise-free NLOS ranges) or |σ|.
    hard = sigma[LinkClass.NLOS_HARD]
    bad = hard <= 0
    first_pos = int(np.argmax(~bad))
    hard[bad] = hard[first_pos]
    rss_sigma, rss_notes = _floor_rss_sigma(_class_table(cols, "rssStd_dB"), grid)
    notes = [
        f"rangingStd_mm_NLOS_H: {int(bad.sum())} non-positive rows (d ≤ {grid[bad][-1]:.1f} m, "
        f"min {cols['rangingStd_mm_NLOS_H'].min()} mm) clamped to the first positive value "
        f"{hard[first_pos] * 1000:g} mm (row {first_pos}, {grid[first_pos]:.1f} m)",
        "NLOS_H has no offset column: offset 0 (its excess is the reflected path length)",
        # QUIRK 2: rows 0–~31 are a constant plateau and the offsets a +1 mm/row ramp there: the
        # networks extrapolated outside the measured span. Kept (the plugin used them); recorded.
        "rows 0–31 (d < 3.2 m) are extrapolation (constant plateau, offsets a +1 mm/row ramp); "
        "kept as the plugin used them; measured span ≈ 4–12 m (extras.valid_span_m)",
        "rangingOffset_mm_NLOS_S equals rangingOffset_mm_LOS from 8.6 m on (kept)",
        *rss_notes,
        "beyond the grid (L' > 14 m) all curves continue as a plateau at the 14 m row",
    ]
    return ChannelProfile(
        name="gtec-2020",
        grid_m=grid,
        offset_m=offset,
        range_sigma_m=sigma,
        rss_mean_dbm=_class_table(cols, "rssMean_dBm"),
        rss_sigma_db=rss_sigma,
        min_power_dbm=GTEC_MIN_POWER_DBM,
        max_range_m=GTEC_2020_MAX_RANGE_M,
        interpolation="nearest",
        source=_SOURCE_2020,
        notes=tuple(notes),
        extras={"valid_span_m": list(GTEC_2020_VALID_SPAN_M), "table": LUT_2020},
    )


def gtec_2019_profile() -> ChannelProfile:
    """Built-in ``gtec-2019``: the 2019 plugin LUT (151 rows, 0–15 m), no offset (0 for all
    classes), no power cut (min_power_dbm None), max range 15 m (the table's end)."""
    cols = read_lut(LUT_2019)
    n = cols["distance_m"].shape[0]
    grid = GTEC_STEP_M * np.arange(n)
    # QUIRK 3: rssStd_dB_NLOS_H falls to ~1e-4 dB around 10.4 m (and LOS to 0.009 dB at 1.4 m):
    # a degenerate, deterministic RSS. Floor σ_RSS at RSS_SIGMA_FLOOR_DB.
    rss_sigma, rss_notes = _floor_rss_sigma(_class_table(cols, "rssStd_dB"), grid)
    notes = [
        "2019 table has no offset columns: offset 0 for all classes",
        "2019 plugin had no power cut: min_power_dbm null",
        f"max_range_m = {GTEC_2019_MAX_RANGE_M} m (end of the 151-row table)",
        *rss_notes,
        "beyond the grid (L' > 15 m) all curves continue as a plateau at the 15 m row",
    ]
    return ChannelProfile(
        name="gtec-2019",
        grid_m=grid,
        offset_m=np.zeros((3, n)),
        range_sigma_m=_class_table(cols, "rangingStd_mm", 1000.0),
        rss_mean_dbm=_class_table(cols, "rssMean_dBm"),
        rss_sigma_db=rss_sigma,
        min_power_dbm=None,
        max_range_m=GTEC_2019_MAX_RANGE_M,
        interpolation="nearest",
        source=_SOURCE_2019,
        notes=tuple(notes),
        extras={"table": LUT_2019},
    )


# ---------------------------------------------------------------------------------------------
# Offset model shared by the sensor and the locator
# ---------------------------------------------------------------------------------------------


def apparent_distance(profile: ChannelProfile, link_class: Any, path_m: Any) -> np.ndarray:
    """L' = max(L + offset_c(L), 0) [m] for path length L [m] (element-wise, broadcasting).

    The clamp at 0 handles small L with a negative offset (e.g. gtec-2020 LOS at L < 0.09 m); the
    sensor then draws range ~ N(L', σ(L')) and looks the other curves up at L'.
    """
    L = np.asarray(path_m, dtype=float)
    return np.maximum(L + profile.lookup("offset_m", link_class, L), 0.0)


def _segments(profile: ChannelProfile, c: int, top_m: float) -> tuple[np.ndarray, ...]:
    """Pieces [a_k, b_k] of the unclamped g(L) = L + offset_c(L), linear on each: (a, b, g(a), g(b))."""
    h, n = profile.step_m, profile.n_rows
    off = profile.offset_m[c]
    if profile.interpolation == "nearest":  # row i on [(i − ½)h, (i + ½)h), slope 1
        a = np.maximum((np.arange(n) - 0.5) * h, 0.0)
        b = np.append((np.arange(n - 1) + 0.5) * h, top_m)
        return a, b, a + off, b + off
    a = profile.grid_m  # pieces between nodes k, k + 1, plus a slope-1 tail beyond the last node
    b = np.append(a[1:], top_m)
    return a, b, a + off, np.append(a[1:] + off[1:], top_m + off[-1])


def _invert_one_class(profile: ChannelProfile, c: int, r: np.ndarray, mode: str) -> np.ndarray:
    """Inverse of g for one class over a flat array r (see :func:`invert_offset`).

    Only pieces that can contain a solution are searched: g on piece k lies in
    [a_k + min offset, b_k + max offset] (offsets widened to include 0, which also covers the
    clamp at 0), so for r the candidates are the contiguous pieces with b_k ≥ r − max offset and
    a_k ≤ r − min offset (a, b ascending) — about 2·max|offset|/h + 2 pieces instead of all of
    them. Rows with no exact solution fall back to the nearest piece end over all pieces."""
    top = max(float(np.max(r, initial=0.0)), profile.grid_m[-1]) + np.abs(profile.offset_m[c]).max() + 1.0
    a, b, ga, gb = _segments(profile, c, top)
    dg = gb - ga
    # flat-prior weight of a solution on piece k: 1/|g'| = (b − a)/|Δg| (1 for "nearest" rows)
    w_piece = np.where(dg != 0, (b - a) / np.where(dg != 0, np.abs(dg), 1.0), 1e6)
    ends, g_ends = np.concatenate([a, b]), np.maximum(np.concatenate([ga, gb]), 0.0)
    off = profile.offset_m[c]
    off_lo, off_hi = min(float(np.min(off)), 0.0), max(float(np.max(off)), 0.0)
    n_piece = a.shape[0]
    out = np.empty_like(r)
    for s in range(0, r.shape[0], 4096):  # chunks bound the (m × window) candidate matrix
        rr1 = np.maximum(r[s : s + 4096], 0.0)
        first = np.searchsorted(b, rr1 - off_hi, side="left")
        last = np.searchsorted(a, rr1 - off_lo, side="right") - 1
        width = max(int(np.max(last - first, initial=0)) + 1, 1)
        k = first[:, None] + np.arange(width)
        inside = k <= last[:, None]
        k = np.minimum(k, n_piece - 1)
        ak, bk, gak, dgk = a[k], b[k], ga[k], dg[k]
        rr = rr1[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dgk != 0, (rr - gak) / dgk, np.where(rr == gak, 0.0, np.nan))
        hit = (t >= 0) & (t <= 1) & inside
        cand = np.where(hit, ak + np.clip(np.nan_to_num(t), 0, 1) * (bk - ak), np.nan)
        # r = 0 (a clamped range): every L with g(L) ≤ 0 maps to 0; candidates are where g ≤ 0.
        zero = (rr <= 0) & (gak <= 0) & inside
        cand = np.where(zero, ak, cand)
        rows = np.arange(rr.shape[0])
        cost = np.where(np.isnan(cand), np.inf, np.abs(cand - rr))
        L = cand[rows, np.argmin(cost, axis=1)]
        if mode == "mean":
            w = np.where(hit & ~zero, w_piece[k], 0.0)
            wsum = w.sum(axis=1)
            mean = (w * np.nan_to_num(cand)).sum(axis=1) / np.where(wsum > 0, wsum, 1.0)
            L = np.where((wsum > 0) & (rr1 > 0), mean, L)
        found = np.isfinite(cost.min(axis=1))
        if not np.all(found):  # no exact solution (r below min g): the piece end whose g is nearest
            miss = ~found
            L[miss] = ends[np.argmin(np.abs(g_ends[None, :] - rr1[miss, None]), axis=1)]
        out[s : s + 4096] = L
    return out


INVERT_MODES = ("mean", "closest")


def invert_offset(profile: ChannelProfile, link_class: Any, range_m: Any, mode: str = "mean") -> np.ndarray:
    """Path length L [m] with g(L) = max(L + offset_c(L), 0) = r for a range r [m] (bias correction).

    g is piecewise linear (slope 1 on each row for "nearest"), but not monotone: the tabulated
    offsets jump by up to ~0.2 m between rows, so many r have 2–4 solutions L_k. ``mode``:

    - ``"mean"`` (default): Σ w_k L_k / Σ w_k with w_k = 1/|g'(L_k)|, the posterior mean of L for
      a flat prior and a noise-free r (equal weights for "nearest"); exact where the solution is
      unique, and it halves the worst-case error against the true L (≈ 0.2 m vs 0.4 m on 4–12 m);
    - ``"closest"``: the exact solution closest to r (smallest correction |r − L|).

    r ≤ 0 (a clamped range) gives the smallest L with g(L) ≤ 0; if no solution exists (r below the
    smallest g, e.g. NLOS-soft r < 0.23 m) the piece end whose g is closest to r. Element-wise with
    broadcasting; NaN r or class OUT give NaN. Cost O(m · n) per class.
    """
    if mode not in INVERT_MODES:
        raise ValueError(f"mode must be one of {INVERT_MODES}, got {mode!r}")
    c, r = np.broadcast_arrays(np.asarray(link_class), np.asarray(range_m, dtype=float))
    shape = r.shape
    c, r = c.astype(np.int64).ravel(), r.ravel()
    out = np.full(r.shape, np.nan)
    for cls in (LinkClass.LOS, LinkClass.NLOS_SOFT, LinkClass.NLOS_HARD):
        m = (c == cls) & np.isfinite(r)
        if np.any(m):
            out[m] = _invert_one_class(profile, int(cls), r[m], mode)
    return out.reshape(shape)


# ---------------------------------------------------------------------------------------------
# rostoa range-bias tables
# ---------------------------------------------------------------------------------------------

ROSTOA_POWER_MIN_DBM = -105.0  #: row 0 RX power [dBm]
ROSTOA_POWER_STEP_DB = 0.5  #: row step [dB]
ROSTOA_RANGE_STEP_M = 0.5  #: column step [m] (500 mm)


@dataclass(frozen=True)
class RostoaBiasTables:
    """The rostoa DWFixer tables, each (57, 80) [m]: row = RX-power bin, column = range bin.

    ``bias_*`` is subtracted from the measured range; ``*_error`` is its error estimate.
    """

    bias_los: np.ndarray
    error_los: np.ndarray
    bias_nlos_fp: np.ndarray
    error_nlos_fp: np.ndarray


def _read_matrix(name: str) -> np.ndarray:
    text = data_file("rostoa_bias_tables", name).read_text(encoding="utf-8")
    a = np.array([[float(x) for x in row] for row in csv.reader(io.StringIO(text)) if row])
    if a.shape != (57, 80):
        raise ProfileError(f"shape {a.shape}, expected (57, 80)", file=name)
    a.setflags(write=False)
    return a


def load_rostoa_bias_tables() -> RostoaBiasTables:
    """Read the four shipped rostoa CSVs (no header, 57 × 80, metres)."""
    return RostoaBiasTables(
        bias_los=_read_matrix("tableBiasLOS.csv"),
        error_los=_read_matrix("tableBiasLOSError.csv"),
        bias_nlos_fp=_read_matrix("tableBiasNLOSFP.csv"),
        error_nlos_fp=_read_matrix("tableBiasNLOSFPError.csv"),
    )


def rostoa_bias(table: np.ndarray, rx_dbm: Any, range_m: Any) -> np.ndarray:
    """table[row, col] with row = ⌊(rx_dbm + 105)/0.5⌋ and col = ⌊range_mm/500⌋, each clamped to the
    table (README convention; element-wise, broadcasting). NaN inputs clamp to index 0."""
    rx, rng = np.broadcast_arrays(np.asarray(rx_dbm, dtype=float), np.asarray(range_m, dtype=float))
    row = np.floor(np.nan_to_num((rx - ROSTOA_POWER_MIN_DBM) / ROSTOA_POWER_STEP_DB, nan=0.0))
    col = np.floor(np.nan_to_num(rng / ROSTOA_RANGE_STEP_M, nan=0.0))
    row = np.clip(row, 0, table.shape[0] - 1).astype(np.int64)
    col = np.clip(col, 0, table.shape[1] - 1).astype(np.int64)
    return table[row, col]
