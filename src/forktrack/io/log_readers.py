"""Robust readers for the locator's CSV inputs: ranges, anchors, IMU, flow and truth (docs/logs.md).

Every file needs a header row; columns may come in any order, unknown columns are ignored (and
named in the report), blank lines and lines starting with ``#`` are skipped. Broken files (not
readable, not UTF-8, empty, a required column missing, a cell that is not a number) raise a
one-line :class:`~forktrack.errors.DataError` naming the file, the line and the column. Bad
*measurements* (NaN, non-positive ranges, duplicates, unknown anchors) are dropped and counted in
a :class:`LogReport`. Returned streams are always in non-decreasing time order.

Parsing is columnar: ``csv.reader`` in chunks of :data:`CHUNK_ROWS` lines, one vectorised float
conversion per column, and a per-cell fallback only to locate the first bad cell for the message.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..anchor_ids import as_id_array, natural_order
from ..errors import DataError
from ..streams import Anchors, FlowStream, ImuStream, OdomStream, RangeStream, Truth
from .csv_table import _ID, _INT, CHUNK_ROWS, UNKNOWN_LINK_CLASS, _bad_cell, _Col, _read_table, _spec, _Table
from .log_report import LogReport

__all__ = ["CHUNK_ROWS", "UNKNOWN_LINK_CLASS", "LogReport"]


def _drop(report: LogReport, kind: str, keep: np.ndarray, bad: np.ndarray, reason: str) -> None:
    """Clear ``keep`` (in place) where ``bad``, counting the rows still kept until now."""
    hit = bad & keep
    report.skip(kind, reason, np.count_nonzero(hit))
    keep &= ~hit


def _duplicates(key: list[np.ndarray], value: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Rows repeating an earlier row's key, as masks (exact, conflicting): exact when all ``value``
    columns equal those of the key's first row (NaN equals NaN)."""
    n = key[0].shape[0]
    exact, conflict = np.zeros(n, bool), np.zeros(n, bool)
    if n < 2:
        return exact, conflict
    order = np.lexsort((np.arange(n), *reversed(key)))
    same = np.ones(n - 1, bool)
    for k in key:
        ks = k[order]
        same &= ks[1:] == ks[:-1]
    dup = np.concatenate([[False], same])
    first = np.maximum.accumulate(np.where(dup, 0, np.arange(n)))
    equal = np.ones(n, bool)
    for v in value:
        vs = v[order]
        equal &= (vs == vs[first]) | (np.isnan(vs) & np.isnan(vs[first]))
    exact[order] = dup & equal
    conflict[order] = dup & ~equal
    return exact, conflict


#: a stamp this far [s] before an earlier row's is a clock jump (a reset, a time-zone change): refused
CLOCK_JUMP_S = 60.0


def _check_clock(tab: _Table, idx: np.ndarray, t: np.ndarray) -> None:
    if t.size < 2:
        return
    back = np.maximum.accumulate(t)[:-1] - t[1:]
    k = int(np.argmax(back))
    if back[k] > CLOCK_JUMP_S:
        reason = (
            f"t_s goes back by {back[k]:.1f} s (to {t[k + 1]:.3f} s after {t[: k + 1].max():.3f} s): "
            f"a clock jump; split the log at this line or fix its stamps"
        )
        raise _bad_cell(tab.path, int(tab.line[idx[k + 1]]), "t_s", reason)


def _tidy(tab: _Table, report: LogReport, kind: str, keep: np.ndarray, *, seq=None, key_of=None, values=None):
    """Kept rows sorted stably by time (then ``seq``), duplicates dropped; returns row indices.
    A backward jump of more than :data:`CLOCK_JUMP_S` is refused (DataError naming the line)."""
    idx = np.flatnonzero(keep)
    t = tab.cols["t_s"][idx]
    _check_clock(tab, idx, t)
    behind = int(np.count_nonzero(t[1:] < np.maximum.accumulate(t)[:-1])) if t.size else 0
    order = np.lexsort((seq[idx], t)) if seq is not None else np.argsort(t, kind="stable")
    idx = idx[order]
    key = key_of(idx) if key_of is not None else [tab.cols["t_s"][idx]]
    exact, conflict = _duplicates(key, [tab.cols[c][idx] for c in (values or tab.cols)])
    report.skip(kind, "exact duplicate", np.count_nonzero(exact))
    report.skip(kind, "conflicting duplicate", np.count_nonzero(conflict))
    idx = idx[~(exact | conflict)]
    t = tab.cols["t_s"][idx]
    report.out_of_order[kind] = report.out_of_order.get(kind, 0) + behind
    if behind:
        report.notes.append(f"{tab.path.name}: {behind} rows out of time order; sorted by time")
    _gap(report, kind, tab.path.name, np.unique(t))
    report.rows_kept[kind] = report.rows_kept.get(kind, 0) + int(idx.size)
    return idx


def _gap(report: LogReport, kind: str, name: str, stamps: np.ndarray) -> None:
    """Record the largest gap between distinct stamps; a note when it exceeds 3× the median."""
    if stamps.size < 2:
        return
    gaps = np.diff(stamps)
    g = int(np.argmax(gaps))
    report.largest_gap_s[kind] = max(float(gaps[g]), report.largest_gap_s.get(kind, 0.0))
    if gaps[g] > 3 * np.median(gaps):
        report.notes.append(f"{name}: largest gap {gaps[g]:.3f} s (after t = {stamps[g]:.3f} s)")


def _drop_nonfinite(report, kind, tab: _Table, keep, names) -> None:
    _drop(report, kind, keep, ~np.isfinite(tab.cols["t_s"]), "t_s not finite")
    bad = np.zeros(tab.n, bool)
    for name in names:
        bad |= ~np.isfinite(tab.cols[name])
    _drop(report, kind, keep, bad, "non-finite value")


RANGE_SPEC = _spec(
    "t_s range_m", nan="rss_dbm", anchor_id=_ID, seq=_Col("i", required=False),
    link_class=_Col("label", required=False, default=UNKNOWN_LINK_CLASS),
)  # fmt: skip


def _batch_ids(t: np.ndarray, seq: np.ndarray | None) -> np.ndarray:
    """Batch index of each (time-sorted) row: runs of equal ``seq``, or of equal ``t`` without it."""
    key = seq if seq is not None else t
    return np.concatenate([[0], np.cumsum(key[1:] != key[:-1])]) if key.size else np.zeros(0, np.int64)


def _drop_unknown_anchors(report: LogReport, tab: _Table, keep: np.ndarray, anchor_ids) -> None:
    aid = tab.cols["anchor_id"]
    unknown = keep & ~np.isin(aid, as_id_array(list(anchor_ids)))
    if not unknown.any():
        return
    ids, counts = np.unique(aid[unknown], return_counts=True)
    order = natural_order(ids)
    for i, c in zip(ids[order].tolist(), counts[order].tolist(), strict=True):
        report.skip("ranges", f"unknown anchor id {i}", c)
    n = int(counts.sum())
    names = ", ".join(ids[order].tolist())
    report.notes.append(f"{tab.path.name}: {n} ranges skipped for unknown anchor ids [{names}]")
    keep &= ~unknown


def _stale_repeats(anchor_id: np.ndarray, range_m: np.ndarray) -> np.ndarray:
    """Rows (time-sorted) whose range equals the same anchor's previous range bit for bit: a device
    re-reporting its last value (a stuck anchor, a stale buffer) rather than a new measurement —
    with millimetre-or-finer resolution and centimetre noise, a true repeat is rare."""
    order = np.argsort(anchor_id, kind="stable")
    a, r = anchor_id[order], range_m[order]
    repeat = np.concatenate([[False], (a[1:] == a[:-1]) & (r[1:] == r[:-1])])
    out = np.zeros(anchor_id.shape[0], bool)
    out[order] = repeat
    return out


def read_ranges_csv(
    path: str | Path, anchor_ids=None, *, drop_stale: bool = False
) -> tuple[RangeStream, LogReport]:
    """Read a range log (docs/logs.md); with ``anchor_ids`` (a collection of ids, str or int),
    ranges to other anchors are skipped; with ``drop_stale``, a range that repeats the same anchor's
    previous range exactly is skipped and counted (stale)."""
    report = LogReport()
    tab = _read_table(path, RANGE_SPEC, report, "ranges")
    r = tab.cols["range_m"]
    keep = np.ones(tab.n, bool)
    _drop(report, "ranges", keep, ~np.isfinite(tab.cols["t_s"]), "t_s not finite")
    _drop(report, "ranges", keep, ~np.isfinite(r), "range_m not finite")
    _drop(report, "ranges", keep, r <= 0, "range_m <= 0")
    if anchor_ids is not None:
        _drop_unknown_anchors(report, tab, keep, anchor_ids)
    seq = tab.cols["seq"] if "seq" in tab.present else None

    def key_of(idx: np.ndarray) -> list[np.ndarray]:
        t = tab.cols["t_s"][idx]
        return [_batch_ids(t, None if seq is None else seq[idx]), tab.cols["anchor_id"][idx]]

    idx = _tidy(tab, report, "ranges", keep, seq=seq, key_of=key_of, values=("t_s", "range_m"))
    if drop_stale:
        stale = _stale_repeats(tab.cols["anchor_id"][idx], tab.cols["range_m"][idx])
        report.skip("ranges", "stale: repeats the anchor's previous range exactly", np.count_nonzero(stale))
        report.rows_kept["ranges"] -= int(np.count_nonzero(stale))
        idx = idx[~stale]
    if idx.size == 0:
        why = "".join(f"; {k.removeprefix('ranges: ')}: {n}" for k, n in report.skipped.items())
        raise DataError(f"no usable range rows ({tab.n} data rows{why})", file=tab.path)
    c = {k: v[idx] for k, v in tab.cols.items()}
    if seq is None:
        c["seq"] = _batch_ids(c["t_s"], None)
        n = int(c["seq"][-1]) + 1
        report.notes.append(f"{tab.path.name}: no seq column; seq numbered by the {n} distinct stamps")
    return RangeStream(**c), report


def read_anchors_csv(path: str | Path, *, report: LogReport | None = None) -> Anchors:
    """Read ``anchor_id,x_m,y_m,z_m``; every cell must be a finite number and ids unique."""
    report = report if report is not None else LogReport()
    tab = _read_table(path, _spec("x_m y_m z_m", anchor_id=_ID), report, "anchors")
    if tab.n == 0:
        raise DataError("no anchors (header only)", file=tab.path)
    for name in ("x_m", "y_m", "z_m"):
        bad = np.flatnonzero(~np.isfinite(tab.cols[name]))
        if bad.size:
            raise _bad_cell(tab.path, int(tab.line[bad[0]]), name, "anchor coordinates must be finite")
    aid = tab.cols["anchor_id"]
    _, first = np.unique(aid, return_index=True)
    if first.size < aid.size:
        i = int(np.setdiff1d(np.arange(aid.size), first)[0])
        j = int(np.flatnonzero(aid == aid[i])[0])
        first_line = int(tab.line[j])
        moved = any(tab.cols[c][i] != tab.cols[c][j] for c in ("x_m", "y_m", "z_m"))
        what = f"anchor id {aid[i]} appears with two positions" if moved else f"duplicate anchor id {aid[i]}"
        reason = f"{what} (first on line {first_line})"
        raise DataError(reason, file=tab.path, field=f"line {int(tab.line[i])}, column anchor_id")
    report.rows_kept["anchors"] = report.rows_kept.get("anchors", 0) + tab.n
    return Anchors(**tab.cols)


IMU_SPEC = _spec("t_s ax_mps2 ay_mps2 wz_radps", nan="az_mps2 wx_radps wy_radps yaw_rad")


def read_imu_csv(path: str | Path) -> tuple[ImuStream, LogReport]:
    """Read an IMU log; rows with a NaN/inf stamp or required value are skipped and counted."""
    report = LogReport()
    tab = _read_table(path, IMU_SPEC, report, "imu")
    keep = np.ones(tab.n, bool)
    _drop_nonfinite(report, "imu", tab, keep, ("ax_mps2", "ay_mps2", "wz_radps"))
    idx = _tidy(tab, report, "imu", keep)
    if idx.size == 0:
        report.notes.append(f"{tab.path.name}: no usable IMU rows")
    return ImuStream(**{k: v[idx] for k, v in tab.cols.items()}), report


FLOW_SPEC = _spec(
    "t_s integration_time_s integrated_x_rad integrated_y_rad integrated_zgyro_rad distance_m",
    zero="integrated_xgyro_rad integrated_ygyro_rad", quality=_INT,
)  # fmt: skip


def read_flow_csv(path: str | Path) -> tuple[FlowStream, LogReport]:
    """Read an optical-flow log; non-finite rows and rows with integration time or distance ≤ 0
    are skipped and counted."""
    report = LogReport()
    tab = _read_table(path, FLOW_SPEC, report, "flow")
    required = [k for k, c in FLOW_SPEC.items() if c.required and c.kind == "f" and k != "t_s"]
    keep = np.ones(tab.n, bool)
    _drop_nonfinite(report, "flow", tab, keep, required)
    _drop(report, "flow", keep, tab.cols["integration_time_s"] <= 0, "integration_time_s <= 0")
    _drop(report, "flow", keep, tab.cols["distance_m"] <= 0, "distance_m <= 0")
    idx = _tidy(tab, report, "flow", keep)
    if idx.size == 0:
        report.notes.append(f"{tab.path.name}: no usable flow rows")
    return FlowStream(**{k: v[idx] for k, v in tab.cols.items()}), report


TRUTH_SPEC = _spec("t_s x_m y_m", nan=" ".join(Truth.column_names()[3:]))


def read_truth_csv(path: str | Path, *, report: LogReport | None = None) -> Truth:
    """Read a trajectory ``t_s,x_m,y_m[,yaw_rad]`` (or a full simulate truth.csv); absent columns
    are NaN. Skips and notes go into ``report`` when one is given."""
    report = report if report is not None else LogReport()
    tab = _read_table(path, TRUTH_SPEC, report, "truth")
    keep = np.ones(tab.n, bool)
    _drop_nonfinite(report, "truth", tab, keep, ("x_m", "y_m"))
    idx = _tidy(tab, report, "truth", keep)
    return Truth(**{k: v[idx] for k, v in tab.cols.items()})


ODOM_SPEC = _spec("t_s", nan="speed_mps yaw_rate_radps")


def read_odom_csv(path: str | Path) -> tuple[OdomStream, LogReport]:
    """Read wheel odometry ``t_s,speed_mps,yaw_rate_radps`` (docs/logs.md). Either value column may
    be absent or have empty cells (NaN: that component is not used at that stamp), but at least one
    must be in the header; rows with neither value, or a non-finite stamp, are skipped and counted."""
    report = LogReport()
    tab = _read_table(path, ODOM_SPEC, report, "odom")
    if not {"speed_mps", "yaw_rate_radps"} & tab.present:
        raise DataError("needs a speed_mps or a yaw_rate_radps column", file=tab.path, field="header")
    keep = np.ones(tab.n, bool)
    _drop(report, "odom", keep, ~np.isfinite(tab.cols["t_s"]), "t_s not finite")
    for name in ("speed_mps", "yaw_rate_radps"):
        bad = np.flatnonzero(np.isinf(tab.cols[name]))
        if bad.size:
            raise _bad_cell(tab.path, int(tab.line[bad[0]]), name, "infinite value")
    both_nan = np.isnan(tab.cols["speed_mps"]) & np.isnan(tab.cols["yaw_rate_radps"])
    _drop(report, "odom", keep, both_nan, "no value")
    idx = _tidy(tab, report, "odom", keep)
    if idx.size == 0:
        raise DataError(f"no usable odometry rows ({tab.n} data rows)", file=tab.path)
    return OdomStream(**{k: v[idx] for k, v in tab.cols.items()}), report


CALIBRATION_SPEC = _spec(
    "offset_m", nan="sigma_m rows", anchor_id=_ID, scale=_Col(required=False, default=1.0)
)


def read_calibration_csv(path: str | Path) -> list[tuple[str, str, dict]]:
    """Rows of a calibration CSV ``anchor_id,offset_m[,scale][,sigma_m][,rows]`` as (``line N``,
    anchor id, fields); the values are checked by :mod:`forktrack.calibration.model`."""
    tab = _read_table(path, CALIBRATION_SPEC, LogReport(), "calibration")
    out = []
    for i in range(tab.n):
        f = {"offset_m": float(tab.cols["offset_m"][i]), "scale": float(tab.cols["scale"][i])}
        sigma, rows = float(tab.cols["sigma_m"][i]), float(tab.cols["rows"][i])
        f["sigma_m"] = None if np.isnan(sigma) else sigma
        f["rows"] = None if np.isnan(rows) else (int(rows) if rows.is_integer() else rows)
        out.append((f"line {int(tab.line[i])}", str(tab.cols["anchor_id"][i]), f))
    return out
