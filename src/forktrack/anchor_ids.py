"""Anchor ids: strings everywhere, integers kept working, natural order, and the int16 ROS mapping.

A real UWB system names its anchors as it likes: device numbers (``3``, ``12``), labels (``A3``),
hex short addresses (``0x1a2b``), compound names (``tag0-anc4``). Inside forktrack an anchor id is
a ``str``; id columns are numpy unicode arrays (``dtype('<U…')``), so lookups stay vectorised
(``np.searchsorted`` / ``np.isin`` on strings).

Canonical form (:func:`canonical_id`): surrounding white space removed; an integer written in
decimal (``3``, ``+3``, ``3.0``, ``003``) becomes its plain decimal form (``3``), so a log that
writes ``3.0`` and an anchors file that writes ``3`` name the same anchor, as integer ids always
did. Anything else is kept verbatim and case-sensitive (``A3`` ≠ ``a3``). An empty id is invalid.

Natural order (:func:`natural_key`): ids split into runs of digits and of other characters; digit
runs compare as numbers, text runs as text (case-folded, then verbatim), and a digit run sorts
before a text run. So ``2 < 10 < A3 < A10 < b1``: integer ids keep sorting numerically.

ROS (gtec_msgs/Ranging.anchorId is int16), :func:`ros_anchor_numbers`: if every id is a decimal
integer in −32768 … 32767, the number is the id itself (bags of integer systems look as before);
otherwise anchors are numbered 0 … M−1 in natural order of their ids, and the string ids travel
in the MarkerArray (``marker.text`` of each anchor's marker, ``marker.id`` = the number), so a
round trip restores them.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

_DECIMAL = re.compile(r"[+-]?\d+(\.0*)?")
_RUNS = re.compile(r"\d+|\D+")
INT16_MIN, INT16_MAX = -(2**15), 2**15 - 1


def canonical_id(value: object) -> str:
    """The canonical string form of one anchor id (module docstring); ``ValueError`` when empty."""
    if isinstance(value, bool):
        raise ValueError(f"not an anchor id: {value!r}")
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        if not float(value).is_integer():
            raise ValueError(f"a numeric anchor id must be an integer, got {value!r}")
        return str(int(value))
    text = str(value).strip()
    if not text:
        raise ValueError("empty anchor id")
    if _DECIMAL.fullmatch(text):
        return str(int(text.split(".")[0]))
    return text


def as_id_array(values: Iterable | np.ndarray) -> np.ndarray:
    """A 1-D unicode array of canonical ids; a unicode array passes through unchanged."""
    a = np.asarray(values)
    if a.dtype.kind == "U" and a.ndim == 1:
        return a
    if a.dtype.kind in "iu":
        return np.char.mod("%d", a.ravel()).astype(str) if a.size else np.zeros(0, dtype="<U1")
    return canonical_ids(np.ravel(a))


def canonical_ids(values: np.ndarray) -> np.ndarray:
    """Canonical ids of a 1-D array of cells (str, int, float or objects), always re-canonicalised;
    each distinct cell is converted once (a log has millions of rows but a handful of ids)."""
    values = np.asarray(values)
    if values.size == 0:
        return np.zeros(0, dtype="<U1")
    if values.dtype.kind not in "US":  # objects (ints, floats, strings from YAML): one by one
        return np.array([canonical_id(v) for v in values.tolist()], dtype=str)
    unique, inverse = np.unique(values.astype(str), return_inverse=True)
    return np.array([canonical_id(v) for v in unique.tolist()], dtype=str)[inverse.ravel()]


def natural_key(anchor_id: str) -> tuple:
    """Sort key of an id: digit runs numerically, text runs case-folded (see module docstring)."""
    parts = []
    for run in _RUNS.findall(str(anchor_id)):
        parts.append((0, int(run), "", "") if run.isdigit() else (1, 0, run.casefold(), run))
    return tuple(parts)


def natural_order(ids: Iterable[str] | np.ndarray) -> np.ndarray:
    """Indices that put ``ids`` in natural order (stable)."""
    ids = list(np.asarray(ids).tolist())
    return np.array(sorted(range(len(ids)), key=lambda i: natural_key(ids[i])), dtype=np.int64)


def natural_sorted(ids: Iterable[str]) -> list[str]:
    """The ids as strings in natural order."""
    return sorted((str(i) for i in ids), key=natural_key)


def is_int16_id(anchor_id: str) -> bool:
    return bool(_DECIMAL.fullmatch(anchor_id)) and INT16_MIN <= int(float(anchor_id)) <= INT16_MAX


def ros_anchor_numbers(ids: Iterable[str] | np.ndarray) -> tuple[np.ndarray, bool]:
    """int16 numbers for ``ids`` (same order) and whether they are the ids themselves.

    Every id a decimal int16 → (the ids as ints, True); otherwise (0 … M−1 by natural order of the
    unique ids, False), and the caller must carry the string ids alongside (MarkerArray text)."""
    ids = as_id_array(list(np.asarray(ids).tolist()))
    if all(is_int16_id(i) for i in ids.tolist()):
        return ids.astype(np.int64).astype(np.int16), True
    unique = natural_sorted(set(ids.tolist()))
    if len(unique) > INT16_MAX + 1:
        raise ValueError(f"{len(unique)} anchors do not fit int16 numbers")
    number = {a: k for k, a in enumerate(unique)}
    return np.array([number[i] for i in ids.tolist()], dtype=np.int16), False
