"""Columnar CSV table parsing for the log readers (io/log_readers.py).

A table file has a header row; columns may come in any order. Each wanted column is described by a
:class:`_Col` (required or defaulted, float or integer, or link-class labels). Parsing is chunked:
numpy's parser on plain numeric chunks, ``csv.reader`` otherwise, with a per-cell pass only to
locate the first bad cell for a one-line :class:`~forktrack.errors.DataError`.
"""

from __future__ import annotations

import contextlib
import csv
import gc
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import compress, repeat
from pathlib import Path

import numpy as np

from ..anchor_ids import canonical_id, canonical_ids
from ..errors import DataError
from ..streams import LINK_CLASS_NAMES
from .log_report import LogReport

CHUNK_ROWS = 1 << 16
UNKNOWN_LINK_CLASS = -1  #: link_class of a range whose class is not known (no truth)
_LABEL_CODES = {**{n: i for i, n in enumerate(LINK_CLASS_NAMES)}, "": UNKNOWN_LINK_CLASS}


@dataclass(frozen=True)
class _Col:
    kind: str = "f"  #: "f" float, "i" integer, "label" link-class label, "id" anchor id (string)
    required: bool = True
    default: float | None = None  #: value of an empty cell / absent column; None: empty is an error


_REQ = _Col()
_NAN = _Col(required=False, default=np.nan)
_ZERO = _Col(required=False, default=0.0)
_INT = _Col("i")
_ID = _Col("id")


def _spec(required: str, nan: str = "", zero: str = "", **other: _Col) -> dict[str, _Col]:
    """Column specs from space-separated names: required floats, optional NaN / 0 defaults."""
    spec = dict.fromkeys(required.split(), _REQ) | dict.fromkeys(nan.split(), _NAN)
    return spec | dict.fromkeys(zero.split(), _ZERO) | other


@dataclass(frozen=True)
class _Table:
    path: Path
    cols: dict[str, np.ndarray]  #: every spec'd column; absent optional ones filled with the default
    line: np.ndarray  #: 1-based file line of each row
    present: frozenset[str]  #: spec'd columns found in the header

    @property
    def n(self) -> int:
        return int(self.line.shape[0])


def _read_lines(path: Path) -> list[str]:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise DataError(f"cannot read file: {e.strerror or e}", file=path) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        reason = f"not UTF-8 text (byte 0x{data[e.start]:02x}); save the file as UTF-8"
        raise DataError(reason, file=path, field=f"line {line}") from None
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    return text.split("\n")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _header(path: Path, line_no: int, text: str, spec: dict[str, _Col]) -> tuple[dict[str, int], int]:
    names = [c.strip() for c in next(csv.reader([text]))]
    where = f"line {line_no}"
    if all(_is_number(c) for c in names):
        example = ",".join(k for k, c in spec.items() if c.required)
        raise DataError(f"no header row (the first line holds numbers); add one, e.g. {example}", file=path)
    for i, name in enumerate(names):
        if name and name in names[:i]:
            raise DataError(f"column {name!r} appears twice in the header", file=path, field=where)
    for key, col in spec.items():
        if col.required and key not in names:
            found = ", ".join(n or "(unnamed)" for n in names)
            raise DataError(
                f"missing required column (header has: {found})", file=path, field=f"column {key}"
            )
    return {k: names.index(k) for k in spec if k in names}, len(names)


def _bad_cell(path: Path, line: int, name: str, reason: str) -> DataError:
    return DataError(reason, file=path, field=f"line {line}, column {name}")


def _floats(path: Path, cells: tuple, name: str, lines: tuple, default: float | None) -> np.ndarray:
    try:
        return np.array(cells, dtype=float)
    except ValueError:
        pass
    out = np.empty(len(cells))
    for i, c in enumerate(cells):
        try:
            out[i] = float(c)
        except ValueError:
            if default is None or c.strip():
                raise _bad_cell(
                    path, lines[i], name, f"not a number: {c!r}" if c.strip() else "empty cell"
                ) from None
            out[i] = default
    return out


def _label_codes(cells) -> np.ndarray:
    """Link-class codes of label cells (−1 for empty), −2 where the label is unknown."""
    codes = np.fromiter(map(_LABEL_CODES.get, cells, repeat(-2)), np.int64, len(cells))
    for i in np.flatnonzero(codes == -2):  # retry with surrounding spaces removed
        codes[i] = _LABEL_CODES.get(str(cells[i]).strip(), -2)
    return codes


def _is_integral(values: np.ndarray) -> np.ndarray:
    return (np.abs(values) <= 2.0**53) & (values == np.round(values))


def _id_cells(path: Path, cells, name: str, lines) -> np.ndarray:
    """Canonical anchor ids of a column of cells (forktrack.anchor_ids); an empty cell is an error."""
    try:
        return canonical_ids(np.asarray(cells, dtype=str))
    except ValueError:
        for i, c in enumerate(cells):
            try:
                canonical_id(c)
            except ValueError as e:
                raise _bad_cell(
                    path, lines[i], name, f"{e} ({c!r})" if str(c).strip() else "empty cell"
                ) from None
        raise


def _convert(path: Path, cells: tuple, name: str, col: _Col, lines: tuple) -> np.ndarray:
    if col.kind == "id":
        return _id_cells(path, cells, name, lines)
    if col.kind == "label":
        codes = _label_codes(cells)
        bad = np.flatnonzero(codes == -2)
        if bad.size:
            i = int(bad[0])
            reason = f"unknown link class {cells[i]!r} (expected {', '.join(LINK_CLASS_NAMES)} or empty)"
            raise _bad_cell(path, lines[i], name, reason)
        return codes
    values = _floats(path, cells, name, lines, col.default)
    if col.kind == "i":
        bad = np.flatnonzero(~_is_integral(values))
        if bad.size:
            i = int(bad[0])
            raise _bad_cell(path, lines[i], name, f"not an integer: {cells[i]!r}")
        return values.astype(np.int64)
    return values


def _fast_chunk(texts: list[str], index: dict[str, int], width: int, spec: dict[str, _Col]) -> dict | None:
    """Columns of a chunk of plain, complete cells by numpy's C parser; None: parse it the careful way
    (ragged rows, quoted commas, empty or bad cells all end there, for the exact message)."""
    if any(t.count(",") != width - 1 for t in texts):
        return None
    numeric = [k for k in index if spec[k].kind not in ("label", "id")]
    opts = {"delimiter": ",", "comments": None, "quotechar": '"'}
    try:
        a = np.loadtxt(texts, ndmin=2, usecols=[index[k] for k in numeric], **opts)
        labels = {
            k: np.loadtxt(texts, dtype=str, ndmin=1, usecols=j, **opts)
            for k, j in index.items()
            if k not in numeric
        }
    except ValueError:
        return None
    out = {k: a[:, i] for i, k in enumerate(numeric)}
    for k in numeric:
        if spec[k].kind == "i":
            if not _is_integral(out[k]).all():
                return None
            out[k] = out[k].astype(np.int64)
    for k, cells in labels.items():
        if spec[k].kind == "id":
            try:
                out[k] = canonical_ids(cells)
            except ValueError:
                return None
            continue
        out[k] = _label_codes(cells)
        if (out[k] == -2).any():
            return None
    return out


def _parse_chunk(path: Path, nums: np.ndarray, texts: list[str], index: dict, width: int, spec: dict) -> dict:
    fast = _fast_chunk(texts, index, width, spec)
    if fast is not None:
        return fast
    try:
        rows = list(csv.reader(texts, skipinitialspace=True, strict=True))
    except csv.Error:
        rows = []
    if len(rows) != len(texts):  # a quote left open swallows the next lines
        raise _csv_error(path, nums, texts)
    lens = np.fromiter(map(len, rows), np.int64, len(rows))
    bad = np.flatnonzero(lens != width)
    if bad.size:
        i = int(bad[0])
        raise DataError(f"{lens[i]} cells, the header has {width}", file=path, field=f"line {nums[i]}")
    cells = list(zip(*rows, strict=True))
    return {k: _convert(path, cells[j], k, spec[k], nums) for k, j in index.items()}


def _csv_error(path: Path, nums: np.ndarray, texts: list[str]) -> DataError:
    """The error for the first line the csv module cannot parse on its own."""
    for n, t in zip(nums, texts, strict=True):
        try:
            list(csv.reader([t], strict=True))
        except csv.Error as e:
            return DataError(f"malformed CSV: {e}", file=path, field=f"line {n}")
    return DataError("malformed CSV", file=path, field=f"near line {nums[0]}")


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause the cyclic GC: millions of small strings would otherwise trigger it again and again
    (a 3× slowdown); nothing allocated here forms reference cycles."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _data_lines(path: Path) -> tuple[np.ndarray, list[str]]:
    """1-based line numbers and texts of the lines that are neither blank nor ``#`` comments."""
    lines = _read_lines(path)
    is_data = [bool(t) and (t[0] not in "# \t" or t.lstrip()[:1] not in "#") for t in lines]
    return np.flatnonzero(is_data) + 1, list(compress(lines, is_data))


def _read_table(path: str | Path, spec: dict[str, _Col], report: LogReport, kind: str) -> _Table:
    path = Path(path)
    with _gc_paused():
        nums, texts = _data_lines(path)
        if not texts:
            raise DataError("empty file (no header row)", file=path)
        index, width = _header(path, int(nums[0]), texts[0], spec)
        if len(index) < width:
            names = [c.strip() or "(unnamed)" for c in next(csv.reader([texts[0]]))]
            extra = [n for j, n in enumerate(names) if j not in index.values()]
            report.notes.append(f"{path.name}: ignored columns {', '.join(extra)}")
        starts = range(1, len(texts), CHUNK_ROWS)
        chunks = [_parse_chunk(path, nums[s : s + CHUNK_ROWS], texts[s : s + CHUNK_ROWS], index, width, spec)
                  for s in starts]  # fmt: skip
    cols = {}
    for key, col in spec.items():
        dtype = float if col.kind == "f" else str if col.kind == "id" else np.int64
        if key in index:
            cols[key] = np.concatenate([c[key] for c in chunks]) if chunks else np.zeros(0, dtype)
        else:
            cols[key] = np.full(len(texts) - 1, -1 if col.default is None else col.default, dtype)
    report.rows_read[kind] = report.rows_read.get(kind, 0) + len(texts) - 1
    return _Table(path, cols, nums[1:], frozenset(index))
