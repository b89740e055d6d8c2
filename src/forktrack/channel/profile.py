"""Channel profiles: per-class UWB range/RSS curves over a distance grid, and their file format.

A :class:`ChannelProfile` holds, for each propagation class c ∈ {LOS, NLOS_SOFT, NLOS_HARD}
(rows 0, 1, 2 = :class:`~forktrack.streams.LinkClass` codes) and each grid distance
d_i = i·Δ [m], the mean range offset [m], the range noise σ [m], the RSS mean [dBm] and the RSS σ
[dB]. The UWB sensor uses it as the GTEC plugin did (docs/channel.md):

    L' = max(L + offset_c(L), 0)          range ~ N(L', σ_c(L')²)
    RSS ~ N(μ_c(L'), σ_RSS,c(L')²)        no measurement if RSS < min_power_dbm or L > max_range_m

Profiles are stored as versioned YAML (``format: forktrack-channel-profile``, ``version: 1``) that
round-trips exactly (floats are written with ``repr``). The built-in profiles ``gtec-2020``
(default) and ``gtec-2019`` are built from the shipped GTEC tables (:mod:`.gtec_tables`) and
looked up with :func:`forktrack.channel.get_profile`. An optional ``link_offsets`` block
(:mod:`.link_offsets`) makes the model two-level: a persistent offset per link plus per-ranging
noise (used by the sensor when it is given the link field's values).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import ProfileError
from ..io.atomic import atomic_write_text
from ..streams import LINK_CLASS_NAMES, LinkClass
from .link_offsets import LinkOffsetModel, link_offsets_from_dict, link_offsets_to_dict

FORMAT_TAG = "forktrack-channel-profile"
FORMAT_VERSION = 1
CLASS_KEYS: tuple[str, ...] = LINK_CLASS_NAMES[:3]  # ("los", "nlos_soft", "nlos_hard")
CURVE_NAMES: tuple[str, ...] = ("offset_m", "range_sigma_m", "rss_mean_dbm", "rss_sigma_db")
SIGMA_CURVES: frozenset[str] = frozenset({"range_sigma_m", "rss_sigma_db"})
INTERPOLATIONS: tuple[str, ...] = ("nearest", "linear")
_GRID_TOL = 1e-9  # relative tolerance of the grid-uniformity check


class FrozenDict(Mapping):
    """Immutable, picklable mapping used for :attr:`ChannelProfile.extras` (lists become tuples)."""

    __slots__ = ("_d",)

    def __init__(self, data: Mapping[str, Any] = ()) -> None:
        self._d = dict(data)

    def __getitem__(self, key: str) -> Any:
        return self._d[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"FrozenDict({self._d!r})"

    def __reduce__(self):
        return (FrozenDict, (self._d,))


def _freeze(value: Any, path: str) -> Any:
    """Plain-data copy of ``value`` (mappings → FrozenDict, sequences/arrays → tuples)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, str | bool | int | float):
        return value
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ProfileError(f"keys must be strings, got {k!r}", field=path)
            out[k] = _freeze(v, f"{path}.{k}")
        return FrozenDict(out)
    if isinstance(value, list | tuple):
        return tuple(_freeze(v, f"{path}[{i}]") for i, v in enumerate(value))
    raise ProfileError(f"unsupported value type {type(value).__name__} (plain YAML data only)", field=path)


class _FlowList(list):
    """A list written in YAML flow style (``[a, b, c]``): used for numeric curves."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _FlowList, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True)
)


def _thaw(value: Any, flow: bool = False) -> Any:
    """Inverse of :func:`_freeze`: plain dicts and lists (with ``flow``, all-number lists become
    :class:`_FlowList` so that the YAML writer puts them on flow-style lines)."""
    if isinstance(value, Mapping):
        return {k: _thaw(v, flow) for k, v in value.items()}
    if isinstance(value, list | tuple):
        items = [_thaw(v, flow) for v in value]
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in items)
        return _FlowList(items) if flow and numeric and items else items
    return value


def _as_table(value: Any, name: str, n: int, nonneg: bool) -> np.ndarray:
    """Validated read-only float copy of a (3, n) curve table."""
    a = np.array(value, dtype=float)
    if a.shape != (3, n):
        raise ProfileError(f"shape {a.shape}, expected (3, {n}) (classes × grid)", field=name)
    if not np.all(np.isfinite(a)):
        raise ProfileError("contains non-finite values", field=name)
    if nonneg and np.any(a < 0):
        c, i = np.argwhere(a < 0)[0]
        raise ProfileError(f"σ must be ≥ 0, got {a[c, i]!r} at class {CLASS_KEYS[c]}, row {i}", field=name)
    a.setflags(write=False)
    return a


def _canonical_grid(value: Any) -> np.ndarray:
    """Validate a uniform grid d_i = i·Δ (d_0 = 0, Δ > 0, n ≥ 2); return it recomputed as i·Δ."""
    g = np.array(value, dtype=float)
    if g.ndim != 1 or g.shape[0] < 2:
        raise ProfileError(f"must be 1-D with at least 2 points, got shape {g.shape}", field="grid_m")
    if not np.all(np.isfinite(g)):
        raise ProfileError("contains non-finite values", field="grid_m")
    if g[0] != 0.0:
        raise ProfileError(f"must start at 0, starts at {g[0]!r}", field="grid_m")
    step = g[1] - g[0]
    if not step > 0:
        raise ProfileError(f"step must be > 0, got {step!r}", field="grid_m")
    canon = np.arange(g.shape[0]) * step
    if np.max(np.abs(g - canon)) > _GRID_TOL * max(1.0, float(g[-1])):
        raise ProfileError("must be uniform (d_i = i·step)", field="grid_m")
    canon.setflags(write=False)
    return canon


@dataclass(frozen=True, eq=False)
class ChannelProfile:
    """Per-class channel curves on a uniform distance grid (see module docstring for the model).

    Tables are (3, n): rows are LinkClass LOS, NLOS_SOFT, NLOS_HARD; columns the grid
    ``grid_m`` [m]. Units: ``offset_m`` / ``range_sigma_m`` [m], ``rss_mean_dbm`` [dBm],
    ``rss_sigma_db`` [dB], ``fp_power_offset_db`` (first-path power − RSS) [dB].
    Arrays are copied and made read-only; ``extras`` is frozen (mappings → FrozenDict,
    lists → tuples). ``interpolation`` is ``"nearest"`` (plugin: row = round(d/Δ), half away from
    zero, clamped to [0, n−1]) or ``"linear"`` (between rows, clamped the same way).
    """

    name: str
    grid_m: np.ndarray
    offset_m: np.ndarray
    range_sigma_m: np.ndarray
    rss_mean_dbm: np.ndarray
    rss_sigma_db: np.ndarray
    min_power_dbm: float | None
    max_range_m: float
    interpolation: str
    source: str
    notes: tuple[str, ...]
    fp_power_offset_db: np.ndarray | None = None
    extras: Mapping[str, Any] = field(default_factory=dict)
    link_offsets: LinkOffsetModel | None = None  #: two-level model (:mod:`.link_offsets`), optional

    def __post_init__(self) -> None:
        def put(k: str, v: Any) -> None:
            object.__setattr__(self, k, v)

        if not isinstance(self.name, str) or not self.name:
            raise ProfileError("must be a non-empty string", field="name")
        grid = _canonical_grid(self.grid_m)
        put("grid_m", grid)
        n = grid.shape[0]
        for k in CURVE_NAMES:
            put(k, _as_table(getattr(self, k), k, n, k in SIGMA_CURVES))
        if self.fp_power_offset_db is not None:
            put("fp_power_offset_db", _as_table(self.fp_power_offset_db, "fp_power_offset_db", n, False))
        if self.min_power_dbm is not None:
            put("min_power_dbm", _finite_float(self.min_power_dbm, "min_power_dbm"))
        put("max_range_m", _finite_float(self.max_range_m, "max_range_m"))
        if not self.max_range_m > 0:
            raise ProfileError(f"must be > 0, got {self.max_range_m!r}", field="max_range_m")
        if self.interpolation not in INTERPOLATIONS:
            raise ProfileError(
                f"must be one of {INTERPOLATIONS}, got {self.interpolation!r}", field="interpolation"
            )
        if not isinstance(self.source, str):
            raise ProfileError("must be a string", field="source")
        notes = (self.notes,) if isinstance(self.notes, str) else tuple(self.notes)
        if not all(isinstance(s, str) for s in notes):
            raise ProfileError("must be a list of strings", field="notes")
        put("notes", notes)
        if not isinstance(self.extras, Mapping):
            raise ProfileError("must be a mapping", field="extras")
        put("extras", _freeze(self.extras, "extras"))
        if self.link_offsets is not None and not isinstance(self.link_offsets, LinkOffsetModel):
            raise ProfileError("must be a LinkOffsetModel", field="link_offsets")
        stack = np.stack([getattr(self, k) for k in CURVE_NAMES])  # (4, 3, n)
        stack.setflags(write=False)
        put("_stack", stack)

    @property
    def step_m(self) -> float:
        """Grid step Δ [m]."""
        return float(self.grid_m[1])

    @property
    def n_rows(self) -> int:
        return int(self.grid_m.shape[0])

    def row_index(self, d_m: np.ndarray) -> np.ndarray:
        """Plugin row of distance d [m]: i = round(d/Δ) (half away from zero, like C++ ``round``),
        clamped to [0, n−1]; non-finite d gives row 0 (callers mask NaN)."""
        x = np.clip(np.nan_to_num(np.asarray(d_m, dtype=float) / self.step_m, nan=0.0), 0, self.n_rows - 1)
        fl = np.floor(x)
        return (fl + (x - fl >= 0.5)).astype(np.int64)

    def _sample(self, tables: np.ndarray, link_class: Any, d_m: Any) -> np.ndarray:
        """Curves ``tables`` (k, 3, n) at (class, d), element-wise with broadcasting → (k, *shape)."""
        c, d = np.broadcast_arrays(np.asarray(link_class), np.asarray(d_m, dtype=float))
        ci = c.astype(np.int64)
        if np.any((ci != c) | (ci < 0) | (ci > int(LinkClass.OUT))):
            raise ValueError(f"link_class must hold LinkClass codes 0..3, got {np.unique(c)}")
        out = (ci == LinkClass.OUT) | np.isnan(d)
        ci = np.where(out, 0, ci)
        if self.interpolation == "nearest":
            vals = tables[:, ci, self.row_index(d)]
        else:
            pos = np.clip(np.nan_to_num(d / self.step_m, nan=0.0), 0.0, self.n_rows - 1.0)
            i0 = np.minimum(np.floor(pos).astype(np.int64), self.n_rows - 2)
            t = pos - i0
            vals = tables[:, ci, i0] * (1.0 - t) + tables[:, ci, i0 + 1] * t
        return np.where(out, np.nan, vals)

    def curves(self, link_class: Any, d_m: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(offset_m [m], range_sigma_m [m], rss_mean_dbm [dBm], rss_sigma_db [dB]) at distances
        ``d_m`` [m] for classes ``link_class`` (LinkClass codes), element-wise with broadcasting.

        Distances beyond the grid clamp to the last row (the curves continue as a plateau at their
        last value); negative d clamps to row 0. Class OUT (3) and NaN distances give NaN.
        """
        v = self._sample(self._stack, link_class, d_m)  # type: ignore[attr-defined]
        return v[0], v[1], v[2], v[3]

    def lookup(self, curve: str, link_class: Any, d_m: Any) -> np.ndarray:
        """One curve (a name in CURVE_NAMES or ``fp_power_offset_db``) at (class, d); as :meth:`curves`."""
        table = getattr(self, curve) if curve in (*CURVE_NAMES, "fp_power_offset_db") else None
        if table is None:
            raise ValueError(f"no curve {curve!r} in profile {self.name!r}")
        return self._sample(table[None], link_class, d_m)[0]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ChannelProfile):
            return NotImplemented
        arrays = ("grid_m", *CURVE_NAMES, "fp_power_offset_db")  # array_equal(None, None) is True
        return all(np.array_equal(getattr(self, k), getattr(other, k)) for k in arrays) and all(
            getattr(self, k) == getattr(other, k) for k in _SCALARS
        )

    def __hash__(self) -> int:
        return hash((self.name, self.grid_m.tobytes(), self._stack.tobytes()))  # type: ignore[attr-defined]


_SCALARS = (
    "name",
    "min_power_dbm",
    "max_range_m",
    "interpolation",
    "source",
    "notes",
    "extras",
    "link_offsets",
)


def _finite_float(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ProfileError(f"must be a number, got {value!r}", field=name)
    if not np.isfinite(value):
        raise ProfileError(f"must be finite, got {value!r}", field=name)
    return float(value)


# ---------------------------------------------------------------------------------------------
# File format
# ---------------------------------------------------------------------------------------------


def profile_to_dict(profile: ChannelProfile) -> dict[str, Any]:
    """The profile as the plain mapping (dicts, lists, scalars) written to YAML (format version 1)."""
    classes: dict[str, Any] = {}
    for c, key in enumerate(CLASS_KEYS):
        cls = {k: getattr(profile, k)[c].tolist() for k in CURVE_NAMES}
        if profile.fp_power_offset_db is not None:
            cls["fp_power_offset_db"] = profile.fp_power_offset_db[c].tolist()
        classes[key] = cls
    return {
        "format": FORMAT_TAG,
        "version": FORMAT_VERSION,
        "name": profile.name,
        "source": profile.source,
        "notes": list(profile.notes),
        "min_power_dbm": profile.min_power_dbm,
        "max_range_m": profile.max_range_m,
        "interpolation": profile.interpolation,
        "grid": {"start_m": 0.0, "step_m": profile.step_m, "count": profile.n_rows},
        "classes": classes,
        "extras": _thaw(profile.extras),
    } | ({} if profile.link_offsets is None else {"link_offsets": link_offsets_to_dict(profile.link_offsets)})


def save_profile(profile: ChannelProfile, path: str | os.PathLike) -> None:
    """Write ``profile`` as YAML to ``path`` atomically (temp file in the same directory, then
    ``os.replace``), so a reader never sees a half-written file."""
    path = Path(path)
    doc = _thaw(profile_to_dict(profile), flow=True)
    text = yaml.dump(doc, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=100)
    atomic_write_text(path, f"# forktrack channel profile (docs/channel.md)\n{text}")


def load_profile(path: str | os.PathLike) -> ChannelProfile:
    """Read a profile YAML file; any problem raises ProfileError naming the file and the field."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ProfileError(f"cannot read profile file: {e}", file=path) from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ProfileError(f"not valid YAML: {' '.join(str(e).split())}", file=path) from None
    try:
        return profile_from_dict(doc)
    except ProfileError as e:
        raise ProfileError(e.reason, file=path, field=e.field) from None


_TOP_REQUIRED = ("name", "min_power_dbm", "max_range_m", "interpolation", "grid", "classes")
_TOP_KEYS = ("format", "version", *_TOP_REQUIRED, "source", "notes", "extras", "link_offsets")


def _check_keys(m: Any, where: str, required: tuple[str, ...], allowed: tuple[str, ...]) -> None:
    if not isinstance(m, Mapping):
        raise ProfileError(f"must be a mapping, got {type(m).__name__}", field=where or None)
    for k in m:
        if k not in allowed:
            raise ProfileError(f"unknown key {k!r} (allowed: {', '.join(allowed)})", field=where or None)
    for k in required:
        if k not in m:
            raise ProfileError("missing key", field=f"{where}.{k}" if where else k)


def _numbers(value: Any, where: str, n: int, nonneg: bool) -> list[float]:
    if not isinstance(value, list):
        raise ProfileError(f"must be a list of {n} numbers", field=where)
    if len(value) != n:
        raise ProfileError(f"has {len(value)} values, expected {n} (grid.count)", field=where)
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ProfileError(f"element {i} is not a number: {v!r}", field=where)
        if not np.isfinite(v):
            raise ProfileError(f"element {i} is not finite: {v!r}", field=where)
        if nonneg and v < 0:
            raise ProfileError(f"element {i} is negative ({v!r}); σ must be ≥ 0", field=where)
    return [float(v) for v in value]


def _grid_from_dict(g: Any) -> np.ndarray:
    _check_keys(g, "grid", ("start_m", "step_m", "count"), ("start_m", "step_m", "count"))
    if g["start_m"] != 0 or isinstance(g["start_m"], bool):
        raise ProfileError(f"must be 0, got {g['start_m']!r}", field="grid.start_m")
    step = _finite_float(g["step_m"], "grid.step_m")
    if not step > 0:
        raise ProfileError(f"must be > 0, got {step!r}", field="grid.step_m")
    count = g["count"]
    if isinstance(count, bool) or not isinstance(count, int) or count < 2:
        raise ProfileError(f"must be an integer ≥ 2, got {count!r}", field="grid.count")
    return np.arange(count) * step


def _classes_from_dict(classes: Any, n: int) -> dict[str, np.ndarray | None]:
    _check_keys(classes, "classes", CLASS_KEYS, CLASS_KEYS)
    out: dict[str, Any] = {}
    allowed = (*CURVE_NAMES, "fp_power_offset_db")
    for key in CLASS_KEYS:
        _check_keys(classes[key], f"classes.{key}", CURVE_NAMES, allowed)
    for k in allowed:
        have = [k in classes[key] for key in CLASS_KEYS]
        if not any(have):
            out[k] = None
            continue
        if not all(have):  # only the optional fp_power_offset_db can get here
            missing = CLASS_KEYS[have.index(False)]
            raise ProfileError("missing key (given for another class)", field=f"classes.{missing}.{k}")
        rows = [_numbers(classes[key][k], f"classes.{key}.{k}", n, k in SIGMA_CURVES) for key in CLASS_KEYS]
        out[k] = np.array(rows)
    return out


def profile_from_dict(doc: Any) -> ChannelProfile:
    """Validate a parsed version-1 profile mapping and build the ChannelProfile."""
    _check_keys(doc, "", ("format",), _TOP_KEYS)  # format and version first, then the rest
    if doc["format"] != FORMAT_TAG:
        raise ProfileError(f"expected {FORMAT_TAG!r}, got {doc['format']!r}", field="format")
    _check_keys(doc, "", ("version",), _TOP_KEYS)
    if doc["version"] != FORMAT_VERSION or isinstance(doc["version"], bool):
        raise ProfileError(f"unsupported version {doc['version']!r} (this reader: 1)", field="version")
    _check_keys(doc, "", _TOP_REQUIRED, _TOP_KEYS)
    grid = _grid_from_dict(doc["grid"])
    curves = _classes_from_dict(doc["classes"], grid.shape[0])
    notes = doc.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(s, str) for s in notes):
        raise ProfileError("must be a list of strings", field="notes")
    mp = doc["min_power_dbm"]
    return ChannelProfile(
        name=doc["name"] if isinstance(doc["name"], str) else str(doc["name"]),
        grid_m=grid,
        min_power_dbm=None if mp is None else _finite_float(mp, "min_power_dbm"),
        max_range_m=_finite_float(doc["max_range_m"], "max_range_m"),
        interpolation=doc["interpolation"],
        source=doc.get("source", "") or "",
        notes=tuple(notes),
        extras=doc.get("extras") or {},
        link_offsets=None if doc.get("link_offsets") is None else link_offsets_from_dict(doc["link_offsets"]),
        **curves,  # type: ignore[arg-type]
    )
