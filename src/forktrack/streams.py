"""Columnar measurement streams (struct of numpy arrays) and their time merge.

The hot paths (tracer, sensors, locator) never allocate an object per measurement: each stream is
a frozen dataclass whose fields are equally long 1-D numpy arrays, one row per measurement.
Bag and CSV I/O convert at the edge (see ``forktrack.io``).

Units are SI and named in the field: ``t_s`` [s, simulation time from the start of the run],
``range_m`` [m], ``rss_dbm`` [dBm], angles in rad, accelerations in m/s².
Frames: world x, y on the floor, z up; body frame x forward, y left (docs/conventions.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import ClassVar, Self

import numpy as np

from .anchor_ids import as_id_array


class LinkClass(IntEnum):
    """Propagation class of a tag–anchor link (paper §3, Figure 1 colours)."""

    LOS = 0  #: direct path unobstructed (green)
    NLOS_SOFT = 1  #: direct path through one thin obstacle (yellow)
    NLOS_HARD = 2  #: direct path blocked, one specular wall bounce (blue)
    OUT = 3  #: no path, or path beyond the profile's max range (red)

    @property
    def label(self) -> str:
        return LINK_CLASS_NAMES[int(self)]

    @classmethod
    def from_label(cls, label: str) -> LinkClass:
        try:
            return cls(LINK_CLASS_NAMES.index(label))
        except ValueError:
            raise ValueError(f"unknown link class {label!r}; expected one of {LINK_CLASS_NAMES}") from None


LINK_CLASS_NAMES: tuple[str, ...] = ("los", "nlos_soft", "nlos_hard", "out")
LINK_CLASS_COLOURS: tuple[str, ...] = ("#2ca02c", "#f2c200", "#1f4fd1", "#d62728")


@dataclass(frozen=True)
class Stream:
    """Base of all streams: equal-length 1-D arrays, the first field is always ``t_s``."""

    #: printf formats per column for CSV output (fields not listed use ``%.10g``).
    FORMATS: ClassVar[dict[str, str]] = {}
    #: columns holding integers (sequence numbers, classes, quality).
    INT_COLUMNS: ClassVar[frozenset[str]] = frozenset()
    #: columns holding anchor ids: unicode arrays of canonical ids (forktrack.anchor_ids).
    ID_COLUMNS: ClassVar[frozenset[str]] = frozenset()

    def __post_init__(self) -> None:
        for name in self.ID_COLUMNS:
            object.__setattr__(self, name, as_id_array(getattr(self, name)))
        n = None
        for f in fields(self):
            a = getattr(self, f.name)
            if not isinstance(a, np.ndarray) or a.ndim != 1:
                raise TypeError(f"{type(self).__name__}.{f.name} must be a 1-D numpy array")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(f"{type(self).__name__}.{f.name} has {a.shape[0]} rows, expected {n}")

    def __len__(self) -> int:
        return int(self.t_s.shape[0])  # type: ignore[attr-defined]

    @classmethod
    def column_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    def select(self, index: np.ndarray) -> Self:
        """Rows picked by a boolean mask or an index array, as a new stream."""
        return dataclasses.replace(self, **{f.name: getattr(self, f.name)[index] for f in fields(self)})

    @classmethod
    def empty(cls) -> Self:
        def dtype(name: str):
            return str if name in cls.ID_COLUMNS else np.int64 if name in cls.INT_COLUMNS else float

        return cls(**{f.name: np.zeros(0, dtype=dtype(f.name)) for f in fields(cls)})

    def columns(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Truth(Stream):
    """Ground-truth trajectory of the vehicle centre at the simulation step.

    Position [m], yaw [rad] in (−π, π], world-frame velocity [m/s] and acceleration [m/s²],
    signed forward speed ``v_mps`` (negative when reversing), yaw rate ω [rad/s] and yaw
    acceleration α [rad/s²].
    """

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    v_mps: np.ndarray
    omega_radps: np.ndarray
    alpha_radps2: np.ndarray


@dataclass(frozen=True)
class RangeStream(Stream):
    """UWB two-way ranges, one row per (cycle, anchor) that produced a measurement.

    ``anchor_id`` holds string ids (integers are converted: :mod:`forktrack.anchor_ids`);
    ``seq`` is shared by all ranges of one cycle (gtec_msgs/Ranging.seq); ``link_class`` is the
    true :class:`LinkClass` of the link (a truth column the locator never reads).
    """

    FORMATS: ClassVar[dict[str, str]] = {"t_s": "%.6f", "range_m": "%.6f", "rss_dbm": "%.4f"}

    INT_COLUMNS: ClassVar[frozenset[str]] = frozenset({"seq", "link_class"})
    ID_COLUMNS: ClassVar[frozenset[str]] = frozenset({"anchor_id"})

    t_s: np.ndarray
    anchor_id: np.ndarray
    range_m: np.ndarray
    rss_dbm: np.ndarray
    seq: np.ndarray
    link_class: np.ndarray


@dataclass(frozen=True)
class ImuStream(Stream):
    """IMU samples: specific force in the body frame [m/s²], angular rate [rad/s], and the yaw
    [rad] of the IMU's own orientation estimate (what sensor_msgs/Imu.orientation carries)."""

    FORMATS: ClassVar[dict[str, str]] = {"t_s": "%.6f"}

    t_s: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    az_mps2: np.ndarray
    wx_radps: np.ndarray
    wy_radps: np.ndarray
    wz_radps: np.ndarray
    yaw_rad: np.ndarray


@dataclass(frozen=True)
class FlowStream(Stream):
    """PX4Flow-style integrated optical flow (mavros_msgs/OpticalFlowRad fields, SI units).

    ``t_s`` is the end of the integration interval of length ``integration_time_s``.
    ``integrated_x_rad`` / ``integrated_y_rad`` are the angular flows about the sensor's x / y
    axes over the interval; ``integrated_zgyro_rad`` the gyro's yaw increment; ``distance_m`` the
    sonar height above the floor; ``quality`` 0 (failed) … 255. The mapping between body
    velocity and flow is in docs/conventions.md.
    """

    FORMATS: ClassVar[dict[str, str]] = {"t_s": "%.6f", "integration_time_s": "%.6f"}
    INT_COLUMNS: ClassVar[frozenset[str]] = frozenset({"quality"})

    t_s: np.ndarray
    integration_time_s: np.ndarray
    integrated_x_rad: np.ndarray
    integrated_y_rad: np.ndarray
    integrated_xgyro_rad: np.ndarray
    integrated_ygyro_rad: np.ndarray
    integrated_zgyro_rad: np.ndarray
    distance_m: np.ndarray
    quality: np.ndarray


@dataclass(frozen=True)
class OdomStream(Stream):
    """Wheel odometry / truck CAN-bus speed: signed forward speed along the truck's heading
    ``speed_mps`` [m/s] (negative when reversing) and yaw rate ``yaw_rate_radps`` [rad/s],
    counter-clockwise positive. Either column may be NaN for a truck that gives only the other
    (e.g. speed only): the locator then uses the available component alone."""

    FORMATS: ClassVar[dict[str, str]] = {"t_s": "%.6f", "speed_mps": "%.6f", "yaw_rate_radps": "%.6f"}

    t_s: np.ndarray
    speed_mps: np.ndarray
    yaw_rate_radps: np.ndarray


@dataclass(frozen=True)
class Anchors:
    """Anchor ids (strings, :mod:`forktrack.anchor_ids`) and world positions [m]."""

    anchor_id: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    z_m: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "anchor_id", as_id_array(self.anchor_id))

    def positions(self) -> np.ndarray:
        """(M, 3) array of anchor positions [m]."""
        return np.column_stack([self.x_m, self.y_m, self.z_m])

    def __len__(self) -> int:
        return int(self.anchor_id.shape[0])


def batch_bounds(t_s: np.ndarray, seq: np.ndarray | None = None) -> np.ndarray:
    """Start indices of batches of consecutive rows, plus the end: rows sharing ``seq`` (or, without
    a seq column, the same ``t_s``) form one batch. Returns ``(B + 1,)`` int64 ``bounds`` such that
    batch b is rows ``bounds[b]:bounds[b+1]``. Rows must already be in time order."""
    key = seq if seq is not None else t_s
    n = key.shape[0]
    if n == 0:
        return np.zeros(1, dtype=np.int64)
    change = np.flatnonzero(key[1:] != key[:-1]) + 1
    return np.concatenate([[0], change, [n]]).astype(np.int64)


def merge_batches(batch_times: dict[int, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Merge per-sensor batch times into one processing order.

    ``batch_times`` maps a sensor code (small int; lower codes go first on equal stamps) to the
    stamps of its batches, each already sorted. Returns ``(sensor_code, batch_index)`` arrays in
    non-decreasing time order (stable), the event list the locator walks through.
    """
    codes = []
    idx = []
    times = []
    for code, t in sorted(batch_times.items()):
        codes.append(np.full(t.shape[0], code, dtype=np.int64))
        idx.append(np.arange(t.shape[0], dtype=np.int64))
        times.append(np.asarray(t, dtype=float))
    if not times:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if len(times) == 1:  # one sensor: its own (sorted) order
        return codes[0], idx[0]
    t_all = np.concatenate(times)
    c_all = np.concatenate(codes)
    order = np.lexsort((c_all, t_all))
    return c_all[order], np.concatenate(idx)[order]
