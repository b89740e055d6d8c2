"""One evaluation rule: an estimated trajectory scored against truth, for ``locate``, campaigns,
``score`` and reports alike (docs/evaluation.md).

Inputs are a :class:`Track` (the estimate: stamps t̂_j [s], planar position x̂_j, ŷ_j [m], optional
yaw θ̂_j [rad], and which rows are UWB updates) and a truth trajectory (stamps t_k, x_k, y_k,
optional θ_k). The *reference span* [t_a, t_b] is the range log's time span (the interval in which
a tracker can know anything); without one it is the truth's own span.

Two named rules choose the instants scored (:data:`RULES`):

- ``truth-stamps`` (real logs: truth is sparse, e.g. 8 Hz RTK, and the estimate dense): every
  truth stamp t_k in the overlap O = [max(t_a, t̂_first), min(t_b, t̂_last)] is scored, with the
  estimate interpolated there — position linearly between the two neighbouring estimate rows,
  yaw on the circle (the short way round: θ̂(t) = θ̂_j + s·wrap(θ̂_{j+1} − θ̂_j), s the time
  fraction). Estimate rows sharing a stamp keep the last (the posterior after all of them).
- ``uwb-updates`` (simulated runs: truth at the 200 Hz simulation step): the posterior right after
  each UWB update (the initial fix included) whose stamp lies in the reference span, against truth
  interpolated there (position linearly, yaw on the unwrapped truth); the paper's campaign rule.
  Every configuration is scored at the same UWB cycles, so a configuration that updates more often
  is not scored on more samples.

Either way the planar error is e_i = √((x̂_i − x_i)² + (ŷ_i − y_i)²) [m] and the heading error
η_i = |wrap(θ̂_i − θ_i)| ∈ [0, π] [rad] (only when both sides carry yaw). *Coverage* is the same
for both rules: of the truth stamps in the reference span, the fraction that lie inside the
estimate's span [t̂_first, t̂_last]; a tracker that starts late or stops early is charged for it
here, not silently scored on the easy part. The largest gap between consecutive estimate rows is
reported beside it (interpolation bridges gaps; a long one shows there).

Statistics (:class:`~forktrack.metrics.RunMetrics`): RMSE, MAE, p50, p95 (numpy ``linear``
percentiles), max and n. The result (:class:`EvaluationResult`) is plain data that ``forktrack
compare`` reads back from ``locate.json`` or ``score.json``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from forktrack.errors import DataError
from forktrack.geometry import wrap_angles
from forktrack.metrics import RunMetrics, heading_errors, position_errors

TRUTH_STAMPS = "truth-stamps"
UWB_UPDATES = "uwb-updates"
#: rule name → one-line statement (written into every result)
RULES: dict[str, str] = {
    TRUTH_STAMPS: (
        "every truth stamp in the overlap of the estimate's span and the range log's span, the "
        "estimate interpolated there (position linearly, yaw on the circle)"
    ),
    UWB_UPDATES: (
        "the posterior right after every UWB update (initial fix included) inside the range log's "
        "span, against truth interpolated there (position linearly, yaw unwrapped)"
    ),
}
#: the ``kind`` key of a ``forktrack score`` result file
SCORE_KIND = "forktrack-score"


@dataclass(frozen=True)
class Track:
    """An estimated trajectory: stamps [s] (non-decreasing), planar position [m], optional yaw
    [rad], and ``uwb`` — which rows are the posterior after a UWB update (None: every row)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray | None = None
    uwb: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = np.asarray(self.t_s, dtype=float)
        shapes = {
            np.shape(a) for a in (self.t_s, self.x_m, self.y_m, self.yaw_rad, self.uwb) if a is not None
        }
        if t.ndim != 1 or len(shapes) != 1:
            raise ValueError(f"track: columns must be equally long 1-D arrays, got shapes {sorted(shapes)}")
        if t.shape[0] and (not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0)):
            raise DataError("estimate stamps must be finite and non-decreasing", field="t_s")

    def __len__(self) -> int:
        return int(np.shape(self.t_s)[0])

    @classmethod
    def from_estimate(cls, est, *, with_yaw: bool) -> Track:
        """A locator :class:`~forktrack.estimation.Estimate` (sensor code 0 marks UWB rows);
        ``with_yaw`` False for configurations that cannot observe the heading."""
        return cls(est.t_s, est.x_m, est.y_m, est.yaw_rad if with_yaw else None, est.sensor == 0)


@dataclass(frozen=True)
class Coverage:
    """Of ``truth_in_span`` truth stamps in the reference span ``span_s``, ``covered`` lie inside
    the estimate's span; ``fraction`` = covered / truth_in_span (0 when none are in the span)."""

    span_s: tuple[float, float]
    estimate_span_s: tuple[float, float] | None
    truth_in_span: int
    covered: int
    fraction: float
    largest_estimate_gap_s: float | None


@dataclass(frozen=True)
class Scored:
    """Per-instant errors of one track under one rule (arrays in the order of the instants)."""

    rule: str
    t_s: np.ndarray
    errors_m: np.ndarray
    heading_errors_rad: np.ndarray | None
    estimate_xy: np.ndarray  #: (K, 2) the estimate at the instants [m]
    coverage: Coverage


def _truth_columns(truth) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    t = np.asarray(truth.t_s, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise DataError(
            "truth needs two or more samples with finite, strictly increasing stamps", field="t_s"
        )
    yaw = getattr(truth, "yaw_rad", None)
    yaw = None if yaw is None or not np.all(np.isfinite(yaw)) else np.asarray(yaw, dtype=float)
    return t, np.asarray(truth.x_m, dtype=float), np.asarray(truth.y_m, dtype=float), yaw


def _last_per_stamp(track: Track) -> np.ndarray:
    """Row indices keeping the last row of each run of equal stamps."""
    t = np.asarray(track.t_s, dtype=float)
    return np.flatnonzero(np.append(np.diff(t) > 0, True))


def interp_yaw(t: np.ndarray, tp: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Yaw [rad] at ``t`` interpolated on the circle between samples (tp, yaw), in (−π, π]."""
    return wrap_angles(np.interp(t, tp, np.unwrap(np.asarray(yaw, dtype=float))))


def coverage_of(track: Track, truth_t: np.ndarray, span_s: tuple[float, float]) -> Coverage:
    """:class:`Coverage` of the truth stamps in ``span_s`` by the track's span."""
    a, b = span_s
    in_span = (truth_t >= a) & (truth_t <= b)
    n_span = int(in_span.sum())
    if len(track) == 0:
        return Coverage((a, b), None, n_span, 0, 0.0, None)
    t = np.asarray(track.t_s, dtype=float)
    covered = int(np.count_nonzero(in_span & (truth_t >= t[0]) & (truth_t <= t[-1])))
    gap = float(np.max(np.diff(t))) if t.shape[0] > 1 else 0.0
    fraction = covered / n_span if n_span else 0.0
    return Coverage((a, b), (float(t[0]), float(t[-1])), n_span, covered, fraction, gap)


def score(track: Track, truth, *, rule: str, span_s: tuple[float, float] | None = None) -> Scored:
    """Score ``track`` against ``truth`` (any object with t_s, x_m, y_m[, yaw_rad] arrays; yaw NaN
    = absent) under ``rule`` (:data:`TRUTH_STAMPS` or :data:`UWB_UPDATES`), with ``span_s`` the
    range log's span (None: the truth's span). No instant to score gives empty error arrays."""
    if rule not in RULES:
        raise ValueError(f"unknown evaluation rule {rule!r}; known: {', '.join(RULES)}")
    tt, tx, ty, tyaw = _truth_columns(truth)
    a, b = (float(tt[0]), float(tt[-1])) if span_s is None else (float(span_s[0]), float(span_s[1]))
    cov = coverage_of(track, tt, (a, b))
    if rule == TRUTH_STAMPS:
        return _at_truth_stamps(track, tt, tx, ty, tyaw, cov)
    return _at_uwb_updates(track, tt, tx, ty, tyaw, cov)


def _at_truth_stamps(track: Track, tt, tx, ty, tyaw, cov: Coverage) -> Scored:
    if cov.estimate_span_s is None:
        return _empty(TRUTH_STAMPS, cov, tyaw is not None and track.yaw_rad is not None)
    lo, hi = max(cov.span_s[0], cov.estimate_span_s[0]), min(cov.span_s[1], cov.estimate_span_s[1])
    k = np.flatnonzero((tt >= lo) & (tt <= hi))
    keep = _last_per_stamp(track)
    et = np.asarray(track.t_s, dtype=float)[keep]
    t = tt[k]
    ex = np.interp(t, et, np.asarray(track.x_m, dtype=float)[keep])
    ey = np.interp(t, et, np.asarray(track.y_m, dtype=float)[keep])
    errors = np.hypot(ex - tx[k], ey - ty[k])
    heading = None
    if tyaw is not None and track.yaw_rad is not None:
        eyaw = interp_yaw(t, et, np.asarray(track.yaw_rad, dtype=float)[keep])
        heading = np.abs(wrap_angles(eyaw - tyaw[k]))
    return Scored(TRUTH_STAMPS, t, errors, heading, np.column_stack([ex, ey]), cov)


def _at_uwb_updates(track: Track, tt, tx, ty, tyaw, cov: Coverage) -> Scored:
    t = np.asarray(track.t_s, dtype=float)
    rows = np.ones(t.shape[0], bool) if track.uwb is None else np.asarray(track.uwb, bool)
    rows = rows & (t >= cov.span_s[0]) & (t <= cov.span_s[1])
    t = t[rows]
    x, y = np.asarray(track.x_m, dtype=float)[rows], np.asarray(track.y_m, dtype=float)[rows]
    errors, mask = position_errors(t, x, y, tt, tx, ty)
    heading = None
    if tyaw is not None and track.yaw_rad is not None:
        heading, _ = heading_errors(t, np.asarray(track.yaw_rad, dtype=float)[rows], tt, tyaw)
    return Scored(UWB_UPDATES, t[mask], errors, heading, np.column_stack([x[mask], y[mask]]), cov)


def _empty(rule: str, cov: Coverage, with_heading: bool) -> Scored:
    z = np.zeros(0)
    return Scored(rule, z, z, z if with_heading else None, np.zeros((0, 2)), cov)


def heading_stats(errors: np.ndarray) -> dict[str, float | int]:
    """Heading statistics [rad]: MAE, RMSE, p95, max, n (as :class:`RunMetrics` of angles)."""
    m = RunMetrics.from_errors(errors)
    return {"mae_rad": m.mae_m, "rmse_rad": m.rmse_m, "p95_rad": m.p95_m, "max_rad": m.max_m, "n": m.n}


@dataclass(frozen=True)
class EvaluationResult:
    """A scored run as data: what ``locate.json`` (``metrics``) and ``score.json`` hold and what
    ``forktrack compare`` prints. ``position`` / ``heading`` are None when no instant was scored
    (or, for heading, when either side has no yaw)."""

    rule: str
    position: RunMetrics | None
    heading: dict | None
    coverage: Coverage
    config: str | None = None
    locator: dict | None = None

    @classmethod
    def of(
        cls, scored: Scored, *, config: str | None = None, locator: dict | None = None
    ) -> EvaluationResult:
        pos = RunMetrics.from_errors(scored.errors_m) if scored.errors_m.shape[0] else None
        h = scored.heading_errors_rad
        heading = heading_stats(h) if h is not None and h.shape[0] else None
        return cls(scored.rule, pos, heading, scored.coverage, config, locator)

    def metrics_dict(self) -> dict:
        """The scores as a JSON-ready dict with stable keys (``rule``, ``instants``, ``position``,
        ``heading``, ``coverage``); tuples become lists."""
        cov = asdict(self.coverage)
        cov["span_s"] = list(self.coverage.span_s)
        if self.coverage.estimate_span_s is not None:
            cov["estimate_span_s"] = list(self.coverage.estimate_span_s)
        return {
            "rule": self.rule,
            "instants": RULES[self.rule],
            "position": None if self.position is None else self.position.as_dict(),
            "heading": self.heading,
            "coverage": cov,
        }

    def as_document(self, kind: str, **extra) -> dict:
        """A result file: ``{"kind", "config", "locator", **extra, "metrics": metrics_dict()}``."""
        return {
            "kind": kind,
            "config": self.config,
            "locator": self.locator,
            **extra,
            "metrics": self.metrics_dict(),
        }
