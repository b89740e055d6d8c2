"""Per-anchor range calibration: the model, its files, and applying it to a range stream.

Model (per anchor a, ranges in metres):

    range = scale_a · d + offset_a + ε        ⇔        range_true = (range − offset_a) / scale_a

with d the true tag–anchor distance. ``offset_a`` [m] is mostly the antenna delay of the pair,
``scale_a`` (dimensionless, ≈ 1) a clock-rate / propagation-speed error. Applying the calibration
replaces every range to anchor a by ``(range − offset_a) / scale_a``; ranges to anchors the file
does not list pass unchanged (and are counted).

Files (docs/logs.md):

* CSV ``anchor_id,offset_m,scale`` (header required; further columns such as ``sigma_m``, ``rows``
  are read when present and otherwise ignored);
* YAML ``{format: forktrack-range-calibration, version: 1, anchors: {<id>: {offset_m, scale,
  sigma_m, rows}}}`` as ``forktrack calibrate`` writes it.

A broken entry (not a number, scale ≤ 0 or not finite, an id twice) raises a one-line
:class:`~forktrack.errors.DataError` naming the file, the line and the field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..anchor_ids import canonical_id, natural_sorted
from ..errors import DataError
from ..io.atomic import atomic_write_text
from ..streams import Anchors, RangeStream

FORMAT = "forktrack-range-calibration"
VERSION = 1
MODEL_TEXT = "range_true = (range - offset_m) / scale"
SCALE_LIMITS = (0.5, 2.0)  #: a scale outside is a broken file, not a device


@dataclass(frozen=True)
class AnchorCalibration:
    offset_m: float
    scale: float = 1.0
    sigma_m: float | None = None  #: robust σ of the fit's residuals [m] (from `calibrate`)
    rows: int | None = None  #: ranges the fit used


@dataclass(frozen=True)
class RangeCalibration:
    """Calibration per anchor id; ``source`` is the file it came from (for messages)."""

    anchors: dict[str, AnchorCalibration]
    source: str | None = None
    fit: dict = field(default_factory=dict)  #: how it was estimated (written by `calibrate`)

    def check_anchors(self, anchors: Anchors) -> None:
        """Every calibrated id must be an anchor of the log (a typo would otherwise do nothing)."""
        known = set(anchors.anchor_id.tolist())
        unknown = [a for a in natural_sorted(self.anchors) if a not in known]
        if unknown:
            reason = f"calibration for unknown anchor(s) {', '.join(unknown)} (anchors: "
            reason += ", ".join(natural_sorted(known)) + ")"
            raise DataError(reason, file=self.source, field="anchor_id")

    def apply(self, ranges: RangeStream) -> tuple[RangeStream, dict[str, int]]:
        """The ranges corrected as ``(range − offset) / scale``, and rows corrected per anchor."""
        r = ranges.range_m.copy()
        counts = {}
        for aid, c in self.anchors.items():
            sel = ranges.anchor_id == aid
            r[sel] = (r[sel] - c.offset_m) / c.scale
            counts[aid] = int(np.count_nonzero(sel))
        counts["uncalibrated"] = int(np.count_nonzero(~np.isin(ranges.anchor_id, list(self.anchors))))
        return dataclasses.replace(ranges, range_m=r), counts

    def as_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "model": MODEL_TEXT,
            **({"fit": self.fit} if self.fit else {}),
            "anchors": {
                a: {k: v for k, v in vars(self.anchors[a]).items() if v is not None}
                for a in natural_sorted(self.anchors)
            },
        }


def write_calibration(cal: RangeCalibration, path: str | Path) -> None:
    """Write YAML (``.yaml``/``.yml``) or CSV (anything else) atomically."""
    path = Path(path)
    if path.suffix in (".yaml", ".yml"):
        atomic_write_text(path, yaml.safe_dump(cal.as_dict(), sort_keys=False))
        return
    lines = ["anchor_id,offset_m,scale,sigma_m,rows"]
    for a in natural_sorted(cal.anchors):
        c = cal.anchors[a]
        sigma = "" if c.sigma_m is None else f"{c.sigma_m:.6f}"
        lines.append(f"{a},{c.offset_m:.6f},{c.scale:.8f},{sigma},{'' if c.rows is None else c.rows}")
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_calibration(path: str | Path) -> RangeCalibration:
    """Read a calibration file: YAML by extension ``.yaml``/``.yml``, CSV otherwise."""
    path = Path(path)
    if path.suffix in (".yaml", ".yml"):
        return _read_yaml(path)
    from ..io.log_readers import read_calibration_csv

    rows = read_calibration_csv(path)
    return RangeCalibration(_entries(path, rows), source=str(path))


def _number(path: Path, where: str, value: object, name: str, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DataError(f"not a number: {value!r}", file=path, field=f"{where}, {name}")
    if not math.isfinite(value):
        raise DataError(f"must be finite, got {value!r}", file=path, field=f"{where}, {name}")
    return float(value)


def _entries(path: Path, rows: list[tuple[str, str, dict]]) -> dict[str, AnchorCalibration]:
    """(where, anchor id, fields) rows → checked entries."""
    out: dict[str, AnchorCalibration] = {}
    first: dict[str, str] = {}
    for where, aid, f in rows:
        if aid in out:
            raise DataError(
                f"anchor id {aid} twice (first at {first[aid]})", file=path, field=f"{where}, anchor_id"
            )
        offset = _number(path, where, f.get("offset_m"), "offset_m")
        scale = _number(path, where, f.get("scale", 1.0), "scale")
        lo, hi = SCALE_LIMITS
        if not lo <= scale <= hi:
            raise DataError(f"scale {scale} outside {lo} … {hi}", file=path, field=f"{where}, scale")
        sigma = _number(path, where, f.get("sigma_m"), "sigma_m", optional=True)
        n = f.get("rows")
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 0):
            raise DataError(f"not a row count: {n!r}", file=path, field=f"{where}, rows")
        out[aid] = AnchorCalibration(offset, scale, sigma, n)
        first[aid] = where
    if not out:
        raise DataError("no anchors in the calibration", file=path)
    return out


def _read_yaml(path: Path) -> RangeCalibration:
    from ..scenario import read_yaml

    doc = read_yaml(path, DataError)
    try:
        node = yaml.compose(path.read_text(encoding="utf-8"))
    except yaml.YAMLError:
        node = None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise DataError(f"expected format {FORMAT!r}, found {found!r}", file=path, field="format")
    if doc.get("version") != VERSION:
        raise DataError(
            f"unsupported version {doc.get('version')!r} (reads {VERSION})", file=path, field="version"
        )
    anchors = doc.get("anchors")
    if not isinstance(anchors, dict):
        raise DataError("expected a mapping of anchor id → {offset_m, scale}", file=path, field="anchors")
    lines = _key_lines(node, "anchors")
    rows = []
    for key, f in anchors.items():
        where = f"line {lines.get(str(key), '?')}, anchors.{key}"
        try:
            aid = canonical_id(key)
        except ValueError as e:
            raise DataError(str(e), file=path, field=where) from None
        if not isinstance(f, dict):
            raise DataError("expected {offset_m, scale}", file=path, field=where)
        extra = set(f) - {"offset_m", "scale", "sigma_m", "rows"}
        if extra:
            raise DataError(f"unknown key(s) {', '.join(sorted(map(str, extra)))}", file=path, field=where)
        rows.append((where, aid, f))
    fit = doc.get("fit") if isinstance(doc.get("fit"), dict) else {}
    return RangeCalibration(_entries(path, rows), source=str(path), fit=fit)


def _key_lines(node, section: str) -> dict[str, int]:
    """1-based line of each key of mapping ``section`` in a composed YAML document."""
    if not isinstance(node, yaml.MappingNode):
        return {}
    for k, v in node.value:
        if getattr(k, "value", None) == section and isinstance(v, yaml.MappingNode):
            return {str(kk.value): kk.start_mark.line + 1 for kk, _ in v.value}
    return {}
