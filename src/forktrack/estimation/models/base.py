"""The measurement-model interface: what every sensor model of the locator exposes.

Symbols (see :mod:`forktrack.estimation.motion` for x, P): an event of a sensor carries ``m``
scalar measurement components ``y`` (m,), their variances (the diagonal of R) and, per component,
an auxiliary row ``aux`` (m, w) of known quantities (a range's anchor position, a flow row's
integration time, which odometry component it is); ``consts`` (k,) holds the sensor's constants
(tag height, lever arms) from the :class:`~forktrack.estimation.locator.LocatorConfig`, followed
by the indices of the optional states it reads (:class:`~forktrack.estimation.motion.StateLayout`).

A model is a numba function of the fixed signature :data:`MODEL_SIG`::

    evaluate(x, m, aux, consts, h, H) -> None

writing ``h[j] = h_j(x)`` and the Jacobian in *compact* form ``H[j, c] = ∂h_j/∂x[cols[c]]`` for
the model's state columns ``cols`` (only the columns h depends on: F and H sparsity). Residuals
``y_j − h_j`` of the components listed in ``angles`` are wrapped to (−π, π]. Models are listed in
one registry (:mod:`forktrack.estimation.models.registry`); the update kernels call them through
numba first-class function pointers, so a model registered later (from any module) runs in the
same compiled, cached step without editing the estimation package.

A :class:`Sensor` ties a model to its configuration token (``"imu"``), the stream it reads and the
Python function that turns that stream into measurement rows (:class:`Rows`, cleaned and counted).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import types

from forktrack.estimation.motion import MAX_STATE

#: numba signature of every model's evaluate(x, m, aux, consts, h, H)
MODEL_SIG = types.void(
    types.float64[::1],
    types.int64,
    types.float64[:, :],
    types.float64[::1],
    types.float64[::1],
    types.float64[:, ::1],
)
#: numba type of a model function inside the registry's typed list
MODEL_FN_TYPE = types.FunctionType(MODEL_SIG)
#: largest number of angle components of one model
MAX_ANGLES = 4


@dataclass(frozen=True)
class MeasurementModel:
    """One observation model (module docstring): ``evaluate`` is the compiled h/H, ``cols`` the
    state columns H depends on, ``angles`` the components whose residual is wrapped, ``aux_width``
    the width of its auxiliary rows, ``dim`` its number of components (None: variable, one per
    row — ranges, odometry)."""

    name: str
    evaluate: Callable
    cols: tuple[int, ...]
    angles: tuple[int, ...] = ()
    aux_width: int = 1
    dim: int | None = None

    def __post_init__(self) -> None:
        if (
            not self.cols
            or any(not 0 <= c < MAX_STATE for c in self.cols)
            or list(self.cols) != sorted(set(self.cols))
        ):
            raise ValueError(
                f"model {self.name}: cols must be ascending distinct state indices, got {self.cols}"
            )
        if len(self.angles) > MAX_ANGLES:
            raise ValueError(f"model {self.name}: at most {MAX_ANGLES} angle components")

    def h_and_jacobian(
        self, x: np.ndarray, aux: np.ndarray, consts: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(h(x) (m,), full H (m, n)) as new arrays, n = len(x), for tests and Python callers."""
        aux = np.ascontiguousarray(np.atleast_2d(np.asarray(aux, float)))
        x = np.ascontiguousarray(x, float)
        m, n = aux.shape[0], x.shape[0]
        h = np.zeros(m)
        Hc = np.zeros((m, max(n, len(self.cols))))
        self.evaluate(x, m, aux, np.ascontiguousarray(consts, float), h, Hc)
        H = np.zeros((m, n))
        cols = [c for c in self.cols if c < n]
        H[:, cols] = Hc[:, : len(cols)]
        return h, H

    def residual(self, y: np.ndarray, h: np.ndarray) -> np.ndarray:
        """y − h with the angle components wrapped to (−π, π]."""
        r = np.asarray(y, float) - np.asarray(h, float)
        for j in self.angles:
            if j < r.shape[0]:
                r[j] = (r[j] + np.pi) % (2 * np.pi) - np.pi
        return r


@dataclass(frozen=True)
class Rows:
    """Measurement rows of one sensor, grouped into events: event e is components
    ``bounds[e]:bounds[e+1]`` at stamp ``t_s[e]``; per component y, variance [unit²], aux row.
    ``source`` maps each component to the caller's stream row (for per-row diagnostics)."""

    t_s: np.ndarray  #: (E,) event stamps [s], non-decreasing
    bounds: np.ndarray  #: (E + 1,) int64
    y: np.ndarray  #: (n,)
    var: np.ndarray  #: (n,)
    aux: np.ndarray  #: (n, w)
    source: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @classmethod
    def fixed(cls, t_s, y, var_row, aux=None, source=None) -> Rows:
        """Events of a fixed-dimension sensor: y (E, d), one variance row (d,) for all; aux (E, w)
        repeated on each component of the event (or zeros)."""
        t_s = np.ascontiguousarray(t_s, float)
        y = np.asarray(y, float).reshape(t_s.shape[0], -1)
        e, d = y.shape
        a = np.zeros((e, 1)) if aux is None else np.asarray(aux, float).reshape(e, -1)
        return cls(
            t_s,
            np.arange(0, e * d + 1, d, dtype=np.int64) if e else np.zeros(1, np.int64),
            np.ascontiguousarray(y.reshape(-1)),
            np.tile(np.asarray(var_row, float), e),
            np.ascontiguousarray(np.repeat(a, d, axis=0)),
            np.arange(e, dtype=np.int64).repeat(d) if source is None else source,
        )


@dataclass(frozen=True)
class Sensor:
    """A configuration token bound to a model: ``prepare(stream, cfg, counts) -> Rows`` cleans the
    stream (counting what it drops in ``counts``), ``consts(cfg) -> (k,)`` gives the model's
    constants. ``stream`` names the run_locator keyword (or ``streams`` key) it reads."""

    name: str
    model: MeasurementModel
    prepare: Callable
    consts: Callable
    stream: str
    #: component of its events that is an absolute yaw [rad] seeding θ at initialisation (rows at
    #: or before the start only seed θ); None: rows from the start stamp on are used
    yaw_component: int | None = None
    #: ``layout_consts(layout) -> (k2,)``: constants that depend on the run's state layout
    #: (:class:`~forktrack.estimation.motion.StateLayout`: indices of optional states), appended
    #: after ``consts(cfg)``; None: the model does not read optional states
    layout_consts: Callable | None = None
    #: its measurements tie the heading θ to the data (IMU yaw, flow and odometry body-frame
    #: rates); a configuration without such a sensor cannot rotate the tag's lever arm
    observes_heading: bool = False
