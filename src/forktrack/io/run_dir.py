"""Read a run directory (as ``forktrack simulate`` writes it) back into the locator's inputs.

A run directory holds ``meta.json`` (``format: "forktrack-run"``, ``version: 1``), ``anchors.csv``
and ``ranges.csv`` (both required), and optionally ``imu.csv``, ``flow.csv``, ``odom.csv`` and
``truth.csv``;
a missing optional file gives ``None``. Every CSV goes through the robust readers of
:mod:`forktrack.io.log_readers`, and their reports are merged into one :class:`LogReport`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import DataError
from ..streams import Anchors, FlowStream, ImuStream, OdomStream, RangeStream, Truth
from .log_readers import (
    LogReport,
    read_anchors_csv,
    read_flow_csv,
    read_imu_csv,
    read_odom_csv,
    read_ranges_csv,
    read_truth_csv,
)

#: the ``format`` / ``version`` a run directory's meta.json must carry (written by commands/simulate.py)
RUN_FORMAT = "forktrack-run"
RUN_FORMAT_VERSION = 1


@dataclass(frozen=True)
class RunInputs:
    """What the locator (and the metrics) read from one run directory."""

    anchors: Anchors
    ranges: RangeStream
    imu: ImuStream | None
    flow: FlowStream | None
    truth: Truth | None
    meta: dict
    report: LogReport
    odom: OdomStream | None = None  #: wheel odometry / truck speed (odom.csv, --odom)


def read_meta(path: str | Path) -> dict:
    """Read and check a run's ``meta.json``: a JSON object with the run format and version 1."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("not a forktrack run directory (no meta.json)", file=path.parent) from None
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read file: {getattr(e, 'strerror', None) or e}", file=path) from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise DataError(
            f"not valid JSON: {e.msg}", file=path, field=f"line {e.lineno}, column {e.colno}"
        ) from None
    if not isinstance(meta, dict):
        raise DataError(f"expected a JSON object, found {type(meta).__name__}", file=path)
    if meta.get("format") != RUN_FORMAT:
        raise DataError(f"expected {RUN_FORMAT!r}, found {meta.get('format')!r}", file=path, field="format")
    version = meta.get("version")
    if type(version) is not int or version != RUN_FORMAT_VERSION:
        reason = f"unsupported version {version!r} (this forktrack reads version {RUN_FORMAT_VERSION})"
        raise DataError(reason, file=path, field="version")
    return meta


def _check_counts(meta: dict, kept: dict[str, int], report: LogReport) -> None:
    """Note streams whose usable row count differs from what meta.json says was written."""
    counts = meta.get("counts")
    if not isinstance(counts, dict):
        return
    for kind, n in kept.items():
        want = counts.get(kind)
        if isinstance(want, int) and want != n:
            report.notes.append(f"meta.json: counts.{kind} is {want}, {kind}.csv gave {n} usable rows")


def read_streams(
    anchors_path: Path,
    ranges_path: Path,
    imu_path: Path | None = None,
    flow_path: Path | None = None,
    truth_path: Path | None = None,
    meta: dict | None = None,
    odom_path: Path | None = None,
) -> RunInputs:
    """Read the locator's inputs from CSV files (anchors and ranges required, the rest optional);
    ranges to anchors missing from the anchors file are skipped and counted."""
    report = LogReport()
    anchors = read_anchors_csv(anchors_path, report=report)
    ranges, r = read_ranges_csv(ranges_path, set(anchors.anchor_id.tolist()), drop_stale=True)
    report.merge(r)
    imu = flow = truth = None
    if imu_path is not None:
        imu, r = read_imu_csv(imu_path)
        report.merge(r)
    if flow_path is not None:
        flow, r = read_flow_csv(flow_path)
        report.merge(r)
    if truth_path is not None:
        truth = read_truth_csv(truth_path, report=report)
    odom = None
    if odom_path is not None:
        odom, r = read_odom_csv(odom_path)
        report.merge(r)
    return RunInputs(anchors, ranges, imu, flow, truth, meta or {}, report, odom)


def read_run_dir(directory: str | Path) -> RunInputs:
    """Read a run directory: meta.json checked, anchors and ranges required, the rest optional."""
    d = Path(directory)
    if not d.is_dir():
        raise DataError("not a directory" if d.exists() else "no such directory", file=d)
    meta = read_meta(d / "meta.json")
    optional = {
        name: (d / f"{name}.csv" if (d / f"{name}.csv").exists() else None)
        for name in ("imu", "flow", "truth", "odom")
    }
    inputs = read_streams(
        d / "anchors.csv", d / "ranges.csv", optional["imu"], optional["flow"], optional["truth"], meta,
        optional["odom"],
    )  # fmt: skip
    kept = {"ranges": len(inputs.ranges)}
    streams = (("imu", inputs.imu), ("flow", inputs.flow), ("odom", inputs.odom))
    kept |= {name: len(s) for name, s in streams if s is not None}
    _check_counts(meta, kept, inputs.report)
    return inputs
