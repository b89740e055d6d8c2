"""Read a run directory (as ``forktrack simulate`` writes it) back into the locator's inputs.

A run directory holds ``meta.json`` (``format: "forktrack-run"``, ``version: 1``), ``anchors.csv``
and ``ranges.csv`` (both required), and optionally ``imu.csv``, ``flow.csv`` and ``truth.csv``;
a missing optional file gives ``None``. Every CSV goes through the robust readers of
:mod:`forktrack.io.log_readers`, and their reports are merged into one :class:`LogReport`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..errors import DataError
from ..streams import Anchors, FlowStream, ImuStream, RangeStream, Truth
from .log_readers import (
    LogReport,
    read_anchors_csv,
    read_flow_csv,
    read_imu_csv,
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


def read_run_dir(directory: str | Path) -> RunInputs:
    """Read a run directory: meta.json checked, anchors and ranges required, the rest optional."""
    d = Path(directory)
    if not d.is_dir():
        raise DataError("not a directory" if d.exists() else "no such directory", file=d)
    meta = read_meta(d / "meta.json")
    report = LogReport()
    anchors = read_anchors_csv(d / "anchors.csv", report=report)
    ranges, r = read_ranges_csv(d / "ranges.csv", {int(i) for i in anchors.anchor_id})
    report.merge(r)
    imu = flow = truth = None
    if (d / "imu.csv").exists():
        imu, r = read_imu_csv(d / "imu.csv")
        report.merge(r)
    if (d / "flow.csv").exists():
        flow, r = read_flow_csv(d / "flow.csv")
        report.merge(r)
    if (d / "truth.csv").exists():
        truth = read_truth_csv(d / "truth.csv", report=report)
    kept = {"ranges": len(ranges)} | ({"imu": len(imu)} if imu is not None else {})
    _check_counts(meta, kept | ({"flow": len(flow)} if flow is not None else {}), report)
    return RunInputs(anchors, ranges, imu, flow, truth, meta, report)
