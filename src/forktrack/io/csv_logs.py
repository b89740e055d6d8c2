"""CSV forms of the measurement streams (design §5) and their writer.

Files written by ``forktrack simulate``: ``truth.csv``, ``ranges.csv``
(``t_s,anchor_id,range_m,rss_dbm,seq,link_class`` with the class as its label ``los`` …),
``imu.csv``, ``flow.csv``, ``anchors.csv`` (``anchor_id,x_m,y_m,z_m``). Column names are the
stream field names, so every file documents its units in its header.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..streams import LINK_CLASS_NAMES, Anchors, Stream
from .atomic import atomic_write_text

DEFAULT_FORMAT = "%.10g"


def csv_cell(text: str) -> str:
    """A text cell, quoted (RFC 4180) when it holds a comma, a quote or surrounding space."""
    if any(c in text for c in ',"\n') or text != text.strip():
        return '"' + text.replace('"', '""') + '"'
    return text


def _column_text(name: str, values: np.ndarray, fmt: str) -> np.ndarray:
    if name == "link_class":  # labels; −1 (class unknown, e.g. a real device's log) → empty cell
        codes = values.astype(np.int64)
        if np.any((codes < -1) | (codes >= len(LINK_CLASS_NAMES))):
            raise ValueError(f"link_class codes must be -1 … {len(LINK_CLASS_NAMES) - 1}")
        return np.asarray((*LINK_CLASS_NAMES, ""), dtype=object)[codes]
    if values.dtype.kind == "U":  # anchor ids
        unique, inverse = np.unique(values, return_inverse=True)
        return np.asarray([csv_cell(v) for v in unique.tolist()], dtype=object)[inverse]
    if np.issubdtype(values.dtype, np.integer):
        return np.char.mod("%d", values)
    return np.char.mod(fmt, values)


def stream_to_csv_text(stream: Stream) -> str:
    """CSV text (header + one row per measurement) of a columnar stream."""
    names = stream.column_names()
    cols = [
        _column_text(n, getattr(stream, n), stream.FORMATS.get(n, DEFAULT_FORMAT)).astype(str) for n in names
    ]
    lines = [",".join(names)]
    if len(stream):
        rows = cols[0].astype(object)
        for c in cols[1:]:
            rows = rows + "," + c.astype(object)
        lines.extend(rows.tolist())
    return "\n".join(lines) + "\n"


def write_stream_csv(stream: Stream, path: str | Path) -> None:
    """Write a stream as CSV atomically (temp file + rename)."""
    atomic_write_text(path, stream_to_csv_text(stream))


def write_anchors_csv(anchors: Anchors, path: str | Path) -> None:
    lines = ["anchor_id,x_m,y_m,z_m"]
    for i, x, y, z in zip(anchors.anchor_id, anchors.x_m, anchors.y_m, anchors.z_m, strict=True):
        lines.append(f"{csv_cell(str(i))},{x:.10g},{y:.10g},{z:.10g}")
    atomic_write_text(path, "\n".join(lines) + "\n")
