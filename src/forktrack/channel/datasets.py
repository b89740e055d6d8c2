"""Real UWB measurement data sets → one measurement table (for `forktrack channel fit/validate`).

A :class:`MeasurementTable` has one row per two-way ranging, columns (SI units, NaN = not given):

==================  =====  ===========================================================
``true_dist_m``     m      true tag–anchor distance (3-D where heights are known)
``range_m``         m      range reported by the device
``rss_dbm``         dBm    received (RX) power estimate
``fp_dbm``          dBm    first-path power estimate
``link_class``      —      :class:`~forktrack.streams.LinkClass` code 0..2
``group``           —      static set-up the row belongs to (``"<source>:<id>"``); CV folds
                           and held-out splits are drawn by group, never by row
``source``          —      data-set name
==================  =====  ===========================================================

Readers and their conventions (docs/channel-learning.md has the details):

* **kolakowski-2018-apartment** (``ranging_records.csv``; EVK1000, channel 2, PRF 64 MHz).
  ``true_dist_m`` = ``true_dist_2d_m`` (the data set gives no heights, so the true 3-D distance is
  somewhat larger: part of its ≈ +0.22 m LOS offset is geometry). ``range_m`` = ``dist_m``
  (DecaRanging "Dist" = DistRaw − bias_m, i.e. *after* Decawave's RSL range-bias correction; pass
  ``range_column="dist_raw_m"`` for the uncorrected range). ``rss_dbm`` = ``rsl_dbm``,
  ``fp_dbm`` = ``fsl_dbm``. Labels LOS / NLOS / NDP NLOS → los / nlos_soft / nlos_hard.
  Group = ``file_id`` (one anchor–tag placement per file).
* **hanyang-outdoor-static** (``Static_measurements/{LOS,NLOS}/height_<h>cm/<d>m.csv``;
  DWM1001, channel 5). ``true_dist_m`` = √(d² + ((h − 100)/100)²) (tag at 1.00 m, anchor at h cm,
  horizontal distance d m from the file name). ``range_m`` = ``Distance`` as reported,
  ``rss_dbm`` = ``RSSI(dBm)``, ``fp_dbm`` = ``RSSI_fp(dBm)``. Folder LOS → los, NLOS → nlos_soft
  (the direct path is attenuated but present: median range +0.04 m over LOS). Group = the file.
  Skipped, and counted in the provenance: the per-file summary rows (a label and a value, no
  Distance), blank rows and NUL-padded lines; a non-finite RSS (one ``-inf``) becomes NaN.
* **table CSV** (:func:`write_table` output; columns ``source,group,class,true_dist_m,range_m,
  rss_dbm,fp_dbm``) for other devices.

Bad files raise :class:`~forktrack.errors.DataError` naming the file, the row/column and the reason.
"""

from __future__ import annotations

import csv
import hashlib
import math
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..streams import LINK_CLASS_NAMES, LinkClass

KOLAKOWSKI = "kolakowski-2018-apartment"
HANYANG = "hanyang-outdoor-static"
TABLE_COLUMNS = ("source", "group", "class", "true_dist_m", "range_m", "rss_dbm", "fp_dbm")
KOLAKOWSKI_LABELS = {"LOS": LinkClass.LOS, "NLOS": LinkClass.NLOS_SOFT, "NDP NLOS": LinkClass.NLOS_HARD}
HANYANG_LABELS = {"LOS": LinkClass.LOS, "NLOS": LinkClass.NLOS_SOFT}
_KOLAKOWSKI_NEED = ("file_id", "label", "true_dist_2d_m", "dist_m", "dist_raw_m", "rsl_dbm", "fsl_dbm")
_HANYANG_NEED = ("Distance", "RSSI(dBm)", "RSSI_fp(dBm)")
_HEIGHT_RE = re.compile(r"^height_(\d+(?:\.\d+)?)cm$")
_DIST_RE = re.compile(r"^(\d+(?:\.\d+)?)m\.csv$")
_FLOATS = ("true_dist_m", "range_m", "rss_dbm", "fp_dbm")


@dataclass(frozen=True, eq=False)
class MeasurementTable:
    """Columnar measurement table (module docstring for columns and units); ``provenance`` lists
    one mapping per data set read (reader, path, rows, files, sha256, skipped rows)."""

    true_dist_m: np.ndarray
    range_m: np.ndarray
    rss_dbm: np.ndarray
    fp_dbm: np.ndarray
    link_class: np.ndarray
    group: np.ndarray
    source: np.ndarray
    provenance: tuple[dict[str, Any], ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        n = len(self.true_dist_m)
        for k in (*_FLOATS, "link_class", "group", "source"):
            a = np.asarray(getattr(self, k), dtype=np.int8 if k == "link_class" else None)
            if k in _FLOATS:
                a = a.astype(float)
            if a.shape != (n,):
                raise ValueError(f"MeasurementTable.{k} has shape {a.shape}, expected ({n},)")
            object.__setattr__(self, k, a)

    def __len__(self) -> int:
        return int(self.true_dist_m.shape[0])

    @property
    def error_m(self) -> np.ndarray:
        """Range error r − d [m]."""
        return self.range_m - self.true_dist_m

    def select(self, mask: np.ndarray) -> MeasurementTable:
        """Rows picked by a boolean mask or index array (same provenance)."""
        cols = {k: getattr(self, k)[mask] for k in (*_FLOATS, "link_class", "group", "source")}
        return MeasurementTable(**cols, provenance=self.provenance)

    def of_class(self, link_class: int) -> MeasurementTable:
        return self.select(self.link_class == int(link_class))

    def class_counts(self) -> dict[str, int]:
        """Rows per class name (los, nlos_soft, nlos_hard)."""
        return {LINK_CLASS_NAMES[c]: int(np.sum(self.link_class == c)) for c in range(3)}


def concat(tables: Sequence[MeasurementTable]) -> MeasurementTable:
    """Rows of all tables, in order; provenance concatenated."""
    if not tables:
        raise DataError("no measurement data given")
    cols = {
        k: np.concatenate([getattr(t, k) for t in tables])
        for k in (*_FLOATS, "link_class", "group", "source")
    }
    return MeasurementTable(**cols, provenance=tuple(p for t in tables for p in t.provenance))


def _num(text: str, file: Path, row: int, col: str, allow_empty: bool = False) -> float:
    if allow_empty and text.strip() == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        raise DataError(f"row {row}: not a number: {text!r}", file=file, field=col) from None


def _sha256(paths: Iterable[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.read_bytes())
    return h.hexdigest()


def _open_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise DataError(f"cannot read: {e.strerror or e}", file=path) from None
    if not rows:
        raise DataError("empty file (no header)", file=path)
    return [h.strip() for h in rows[0]], rows[1:]


def _require(header: list[str], need: Sequence[str], path: Path) -> dict[str, int]:
    missing = [c for c in need if c not in header]
    if missing:
        raise DataError(f"missing column(s) {', '.join(missing)}", file=path, field="header")
    return {c: header.index(c) for c in header}


def read_kolakowski(path: str | os.PathLike, *, range_column: str = "dist_m") -> MeasurementTable:
    """Read ``ranging_records.csv`` of kolakowski-2018-apartment (a folder holding it, or the file).
    ``range_column``: ``dist_m`` (bias-corrected, default) or ``dist_raw_m``."""
    p = Path(path)
    f = p / "ranging_records.csv" if p.is_dir() else p
    if range_column not in ("dist_m", "dist_raw_m"):
        raise DataError(f"range_column must be dist_m or dist_raw_m, got {range_column!r}")
    header, rows = _open_csv(f)
    ix = _require(header, _KOLAKOWSKI_NEED, f)
    out: dict[str, list] = {k: [] for k in (*_FLOATS, "link_class", "group")}
    for r, row in enumerate(rows, start=2):
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise DataError(f"row {r}: {len(row)} fields, header has {len(header)}", file=f)
        label = row[ix["label"]].strip()
        if label not in KOLAKOWSKI_LABELS:
            raise DataError(
                f"row {r}: unknown label {label!r} (expected {', '.join(KOLAKOWSKI_LABELS)})",
                file=f,
                field="label",
            )
        out["link_class"].append(int(KOLAKOWSKI_LABELS[label]))
        out["group"].append(f"{KOLAKOWSKI}:{row[ix['file_id']].strip()}")
        out["true_dist_m"].append(_num(row[ix["true_dist_2d_m"]], f, r, "true_dist_2d_m"))
        out["range_m"].append(_num(row[ix[range_column]], f, r, range_column))
        out["rss_dbm"].append(_num(row[ix["rsl_dbm"]], f, r, "rsl_dbm", allow_empty=True))
        out["fp_dbm"].append(_num(row[ix["fsl_dbm"]], f, r, "fsl_dbm", allow_empty=True))
    n = len(out["group"])
    if n == 0:
        raise DataError("no data rows", file=f)
    prov = {"source": KOLAKOWSKI, "reader": "kolakowski", "path": str(path), "range_column": range_column,
            "rows": n, "files": 1, "sha256": _sha256([f]), "skipped_rows": 0}  # fmt: skip
    return _finish(out, KOLAKOWSKI, prov, f)


def _finish(out: dict[str, list], source: str, prov: dict[str, Any], f: Path) -> MeasurementTable:
    cols = {k: np.asarray(v) for k, v in out.items()}
    t = MeasurementTable(**cols, source=np.full(len(out["group"]), source), provenance=(prov,))
    bad = ~np.isfinite(t.true_dist_m) | (t.true_dist_m <= 0) | ~np.isfinite(t.range_m)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"row {i + 2}: true distance must be > 0 and range finite", file=f)
    return t


def _hanyang_files(root: Path) -> list[tuple[Path, str, float, float]]:
    """(file, class folder, anchor height [cm], horizontal distance [m]) of every static file."""
    base = root / "Static_measurements" if (root / "Static_measurements").is_dir() else root
    found = []
    for folder in sorted(HANYANG_LABELS):
        d = base / folder
        if not d.is_dir():
            continue
        for hdir in sorted(d.iterdir()):
            m = _HEIGHT_RE.match(hdir.name)
            if not hdir.is_dir() or not m:
                continue
            for fp in sorted(hdir.iterdir()):
                md = _DIST_RE.match(fp.name)
                if md:
                    found.append((fp, folder, float(m.group(1)), float(md.group(1))))
    if not found:
        raise DataError("no LOS/NLOS/height_<h>cm/<d>m.csv files found", file=root)
    return found


def read_hanyang(path: str | os.PathLike) -> MeasurementTable:
    """Read hanyang-outdoor-static (its folder or its ``Static_measurements`` folder)."""
    root = Path(path)
    files = _hanyang_files(root)
    out: dict[str, list] = {k: [] for k in (*_FLOATS, "link_class", "group")}
    skipped = nonfinite_rss = 0
    for fp, folder, h_cm, d_h in files:
        header, rows = _open_csv(fp)
        ix = _require(header, _HANYANG_NEED, fp)
        true_d = math.hypot(d_h, (h_cm - 100.0) / 100.0)
        rel = fp.relative_to(fp.parents[2]).with_suffix("").as_posix()
        for r, row in enumerate(rows, start=2):
            first = row[0].strip("\x00 ") if row else ""
            if not first or (len(row) <= 2 and not _is_float(first)) or row[ix["Distance"]].strip() == "":
                skipped += 1  # blank / NUL padding / summary rows ("Distance Mean,10.08")
                continue
            if len(row) != len(header):
                raise DataError(f"row {r}: {len(row)} fields, header has {len(header)}", file=fp)
            rss = _num(row[ix["RSSI(dBm)"]], fp, r, "RSSI(dBm)", allow_empty=True)
            if not math.isfinite(rss):
                nonfinite_rss += 1
                rss = math.nan
            out["true_dist_m"].append(true_d)
            out["range_m"].append(_num(row[ix["Distance"]], fp, r, "Distance"))
            out["rss_dbm"].append(rss)
            out["fp_dbm"].append(_num(row[ix["RSSI_fp(dBm)"]], fp, r, "RSSI_fp(dBm)", allow_empty=True))
            out["link_class"].append(int(HANYANG_LABELS[folder]))
            out["group"].append(f"{HANYANG}:{rel}")
    prov = {"source": HANYANG, "reader": "hanyang", "path": str(path), "rows": len(out["group"]),
            "files": len(files), "sha256": _sha256(f[0] for f in files), "skipped_rows": skipped,
            "nonfinite_rss": nonfinite_rss}  # fmt: skip
    return _finish(out, HANYANG, prov, root)


def _is_float(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def write_table(table: MeasurementTable, path: str | os.PathLike) -> None:
    """Write the table as CSV (columns :data:`TABLE_COLUMNS`, floats with repr precision)."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(TABLE_COLUMNS)
        for i in range(len(table)):
            w.writerow([table.source[i], table.group[i], LINK_CLASS_NAMES[table.link_class[i]],
                        *(repr(float(getattr(table, k)[i])) for k in _FLOATS)])  # fmt: skip


def read_table(path: str | os.PathLike) -> MeasurementTable:
    """Read a table CSV (:func:`write_table` format; ``source``, ``group``, ``fp_dbm`` optional)."""
    f = Path(path)
    header, rows = _open_csv(f)
    ix = _require(header, ("class", "true_dist_m", "range_m", "rss_dbm"), f)
    out: dict[str, list] = {k: [] for k in (*_FLOATS, "link_class", "group", "source")}
    for r, row in enumerate(rows, start=2):
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise DataError(f"row {r}: {len(row)} fields, header has {len(header)}", file=f)
        label = row[ix["class"]].strip()
        if label not in LINK_CLASS_NAMES[:3]:
            why = "empty class" if not label else f"unknown class {label!r}"
            raise DataError(f"row {r}: {why} (expected los, nlos_soft, nlos_hard)", file=f, field="class")
        out["link_class"].append(LINK_CLASS_NAMES.index(label))
        src = row[ix["source"]].strip() if "source" in ix else f.stem
        out["source"].append(src or f.stem)
        out["group"].append(row[ix["group"]].strip() if "group" in ix else f"{src}:{r}")
        for k in _FLOATS:
            out[k].append(_num(row[ix[k]], f, r, k, allow_empty=k != "true_dist_m" and k != "range_m")
                          if k in ix else math.nan)  # fmt: skip
    if not out["group"]:
        raise DataError("no data rows", file=f)
    prov = {"source": f.stem, "reader": "table", "path": str(path), "rows": len(out["group"]), "files": 1,
            "sha256": _sha256([f]), "skipped_rows": 0}  # fmt: skip
    src = out.pop("source")
    t = _finish(out, "", prov, f)
    return MeasurementTable(**{k: getattr(t, k) for k in (*_FLOATS, "link_class", "group")},
                            source=np.asarray(src), provenance=(prov,))  # fmt: skip


def read_measurements(path: str | os.PathLike, *, range_column: str = "dist_m") -> MeasurementTable:
    """Read one data set, recognised by its layout: a folder with ``ranging_records.csv`` (or that
    file) → Kolakowski; a folder with ``Static_measurements`` or ``LOS``/``NLOS`` → Hanyang; any
    other CSV → table CSV. ``range_column`` is the Kolakowski range column (dist_m | dist_raw_m)."""
    p = Path(path)
    if not p.exists():
        raise DataError("no such file or folder", file=p)
    if (p.is_dir() and (p / "ranging_records.csv").is_file()) or p.name == "ranging_records.csv":
        return read_kolakowski(p, range_column=range_column)
    if p.is_dir() and ((p / "Static_measurements").is_dir() or (p / "LOS").is_dir() or (p / "NLOS").is_dir()):
        return read_hanyang(p)
    if p.is_file():
        return read_table(p)
    raise DataError("not a known data set layout (docs/channel-learning.md)", file=p)


def read_all(paths: Sequence[str | os.PathLike], *, range_column: str = "dist_m") -> MeasurementTable:
    """:func:`read_measurements` of every path, concatenated."""
    return concat([read_measurements(p, range_column=range_column) for p in paths])
