"""The locator's inputs as the compiled loop takes them: the ranges' anchor rows, the cleaned and
batched ranges, and the measurement table with the merged events
(:func:`~forktrack.estimation.locator.run_locator`'s steps 1–2, its module docstring).

- :func:`anchor_rows`: each range row's row of the anchors array (−1 where the id is unknown:
  skipped and counted, or an error with ``unknown_anchor: error``). Ids are canonical strings;
  one- and two-character ids map through their code points and small integer ids through a dense
  table, so a log of millions of rows is not compared string by string;
- :func:`prepare_ranges`: valid ranges (finite, > 0, known anchor) grouped into batches (rows
  sharing ``seq``), with their variance σ² [m²] and anchor position (x, y, z) [m] per row;
- :func:`event_tables`: one :class:`~forktrack.estimation.step.MeasTable` (ranges first, then
  every other sensor's rows) and the :class:`~forktrack.estimation.step.Events` after the
  initialising batch, in time order (lower model codes first on equal stamps).
"""

from __future__ import annotations

import numpy as np

from forktrack.anchor_ids import as_id_array
from forktrack.errors import DataError
from forktrack.estimation.config import LocatorConfig
from forktrack.estimation.models import ObsKind, Rows, check_sorted, registry
from forktrack.estimation.robust import RangeStatus
from forktrack.estimation.step import Events, MeasTable
from forktrack.streams import Anchors, RangeStream, batch_bounds, merge_batches


def event_tables(uwb, b0, t0, rows: dict[str, Rows], counts, evidence, kept, strategy):
    """The measurement table (ranges first) and the merged events after the initial batch."""
    batch_t, bounds, _, rng, var, _, aux = uwb
    parts = [(int(ObsKind.RANGE), batch_t[b0 + 1 :], bounds[b0 + 1 : -1], np.diff(bounds)[b0 + 1 :])]
    ys, vs, auxs = [rng], [var], [aux]
    offset = rng.shape[0]
    for name, r in rows.items():
        s = registry.sensor(name)
        keep = np.flatnonzero(r.t_s > t0 if s.yaw_component is not None else r.t_s >= t0)
        counts[f"{name}_before_init"] = int(len(r) - keep.shape[0])
        parts.append(
            (registry.model_code(s.model), r.t_s[keep], r.bounds[keep] + offset, np.diff(r.bounds)[keep])
        )
        ys.append(r.y)
        vs.append(r.var)
        auxs.append(r.aux)
        offset += r.y.shape[0]
    for name in ("imu", "flow"):
        counts.setdefault(f"{name}_before_init", 0)
    codes, idx = merge_batches({c: t for c, t, _, _ in parts})
    if len(parts) == 1:  # ranges alone: the events are the batches, the table the ranges' arrays
        _, t, s0, n = parts[0]
        ev = Events(codes, np.ascontiguousarray(t, float), np.ascontiguousarray(s0, np.int64),
                    np.ascontiguousarray(n, np.int64))  # fmt: skip
        return meas_table([rng], [var], aux, offset, rng, evidence, kept, strategy), ev, rng.shape[0]
    t_ev, start, count = (
        np.zeros(codes.shape[0]),
        np.zeros(codes.shape[0], np.int64),
        np.zeros(codes.shape[0], np.int64),
    )
    for c, t, s0, n in parts:
        sel = codes == c
        t_ev[sel], start[sel], count[sel] = t[idx[sel]], s0[idx[sel]], n[idx[sel]]
    width = max(a.shape[1] for a in auxs)
    aux_all = np.zeros((offset, width))
    pos = 0
    for a in auxs:
        aux_all[pos : pos + a.shape[0], : a.shape[1]] = a
        pos += a.shape[0]
    tab = meas_table(ys, vs, aux_all, offset, rng, evidence, kept, strategy)
    return tab, Events(codes, t_ev, start, count), rng.shape[0]


def meas_table(ys, vs, aux_all, offset, rng, evidence, kept, strategy) -> MeasTable:
    """The measurement table of :func:`event_tables` (ranges first, then the other sensors' rows)."""
    p_soft, p_hard = np.zeros(offset), np.zeros(offset)
    if strategy is not None and strategy.classifier and evidence is not None:
        p_soft[: rng.shape[0]] = np.asarray(evidence.p_soft, float)[kept]
        p_hard[: rng.shape[0]] = np.asarray(evidence.p_hard, float)[kept]
    return MeasTable(
        ys[0] if len(ys) == 1 else np.concatenate(ys),
        vs[0] if len(vs) == 1 else np.concatenate(vs),
        aux_all,
        p_soft,
        p_hard,
        np.full(offset, int(RangeStatus.USED), np.int64),
        np.ones(offset),
    )


#: integer anchor ids (or one- and two-character ids' code points) spanning fewer values than this
#: are mapped through a dense table (one pass over the log's rows) instead of a sort of the rows
DENSE_ID_SPAN = 4096


def anchor_rows(anchors: Anchors, ranges: RangeStream, cfg: LocatorConfig, counts) -> np.ndarray:
    """Row of the anchors array for each range row (−1 where the id is unknown and skipped).
    The range ids are canonicalised once per distinct value (a log has millions of rows but a
    handful of ids), then mapped back."""
    raw = np.asarray(ranges.anchor_id)
    keys = None
    if raw.dtype.kind == "U" and 0 < raw.dtype.itemsize <= 8:
        # ids of one or two characters (the simulator's "1" … "99"): their code points as one
        # integer per row, mapped as integer ids are, without comparing strings
        keys = raw.view(np.uint32 if raw.dtype.itemsize == 4 else np.uint64)
    elif raw.dtype.kind in "iu":
        keys = raw
    if keys is None or not raw.size:
        return _anchor_rows_of(anchors, as_id_array(raw), cfg, counts, None)
    codes, inverse = _distinct_keys(keys)
    distinct = codes.view(raw.dtype) if raw.dtype.kind == "U" else codes
    rows = _anchor_rows_of(anchors, as_id_array(distinct), cfg, counts, inverse)
    return rows[inverse]


def _distinct_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct values of integer ``keys`` (sorted, in their dtype) and each row's index into
    them: through a dense table when they span fewer than :data:`DENSE_ID_SPAN` values (one pass
    over the rows), else by ``np.unique``."""
    lo, hi = int(keys.min()), int(keys.max())
    if hi - lo >= DENSE_ID_SPAN:
        return np.unique(keys, return_inverse=True)
    offset = (keys - lo).astype(np.intp, copy=False)
    present = np.zeros(hi - lo + 1, bool)
    present[offset] = True
    codes = np.flatnonzero(present)
    lut = np.zeros(hi - lo + 1, np.intp)
    lut[codes] = np.arange(codes.shape[0])
    return (codes + lo).astype(keys.dtype), lut[offset]


def _anchor_rows_of(anchors: Anchors, rid: np.ndarray, cfg: LocatorConfig, counts, inverse) -> np.ndarray:
    """:func:`anchor_rows` of the ids ``rid`` (canonical); with ``inverse`` they are the distinct
    ids and ``inverse`` maps the log's rows to them (for the unknown-id count)."""
    ids = as_id_array(anchors.anchor_id)
    if np.unique(ids).shape[0] != ids.shape[0]:
        raise DataError("duplicate anchor ids", field="anchor_id")
    order = np.argsort(ids, kind="stable")
    pos = np.clip(np.searchsorted(ids[order], rid), 0, max(ids.shape[0] - 1, 0))
    known = (ids[order][pos] == rid) if ids.shape[0] else np.zeros(rid.shape[0], bool)
    per_row = known if inverse is None else known[inverse]
    counts["ranges_unknown_anchor"] = int(np.count_nonzero(~per_row))
    if cfg.unknown_anchor == "error" and not np.all(known):
        first = np.flatnonzero(~per_row)[0]  # the first such row of the log
        bad = str(rid[first if inverse is None else inverse[first]])
        raise DataError(f"range refers to unknown anchor id {bad}", field="anchor_id")
    return np.where(known, order[pos] if ids.shape[0] else -1, -1).astype(np.int64)


def prepare_ranges(anchors, ranges, range_sigma_m, cfg, counts):
    """Valid ranges grouped by cycle: (batch_t, bounds, anchor_rows, range_m, variance, row_t,
    anchor xyz per row), and the kept input rows."""
    check_sorted(ranges.t_s, "range")
    rows = anchor_rows(anchors, ranges, cfg, counts)
    r = np.asarray(ranges.range_m, dtype=float)
    sigma = np.broadcast_to(
        np.asarray(cfg.range_sigma_m if range_sigma_m is None else range_sigma_m, float), r.shape
    )
    good = np.isfinite(r) & (r > 0)
    counts["ranges_total"] = int(r.shape[0])
    counts["ranges_invalid"] = int(np.count_nonzero(~good))
    keep = good & (rows >= 0)
    if not (np.all(sigma > 0) or np.all(sigma[keep] > 0)):
        raise DataError("range sigma must be > 0 for every used range", field="range_sigma_m")
    cycle_bounds = batch_bounds(ranges.t_s, ranges.seq)
    counts["uwb_cycles"] = int(cycle_bounds.shape[0] - 1)
    t_s = np.asarray(ranges.t_s, dtype=float)
    if keep.all():  # a clean log: no row dropped, the cycles are the batches
        bounds, kept, arow, t_kept, r_kept, s_kept = cycle_bounds, np.arange(r.shape[0]), rows, t_s, r, sigma
    else:
        cycle_of_row = np.repeat(np.arange(cycle_bounds.shape[0] - 1), np.diff(cycle_bounds))
        bounds = batch_bounds(t_s[keep], cycle_of_row[keep])
        kept = np.flatnonzero(keep)
        arow, t_kept, r_kept, s_kept = rows[kept], t_s[kept], r[kept], sigma[kept]
    counts["uwb_cycles_empty"] = counts["uwb_cycles"] - int(bounds.shape[0] - 1)
    xyz = np.ascontiguousarray(anchors.positions(), float).reshape(-1, 3)
    return (
        np.ascontiguousarray(t_kept[bounds[1:] - 1]),
        bounds,
        np.ascontiguousarray(arow),
        np.ascontiguousarray(r_kept),
        np.ascontiguousarray(s_kept) ** 2,
        t_kept,
        np.take(xyz, arow, axis=0),  # a row gather: much faster than xyz[arow] on 2-D arrays
    ), kept
