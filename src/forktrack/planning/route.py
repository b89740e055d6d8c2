"""The bound against the filter along the scenario's route.

A small campaign (``runs`` replays of the route, configuration ``uwb``, the campaign's seed tree
:func:`forktrack.campaign.run_seed_sequence`, range-bias correction as in campaigns) is run; at
every UWB update k of every replay the planner's maps are evaluated at the *true* tag position, so
each sample pairs the filter's error e_k = |p̂_k − p_k| [m] with the bound of the cell it was
in: CRLB_k and total_k = √(CRLB_k² + |b_k|²) (docs/planning.md). The CRLB is a single-cycle
bound: the filter fuses cycles through its motion model and can beat it; the bias term is what a
filter cannot average away. Samples whose position is not covered (fewer than 3 anchors heard)
have an infinite bound and are summarised apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..campaign import correct_range_bias, locator_config_for, run_seed_sequence
from ..estimation import ObsKind, run_locator
from ..metrics import position_errors
from ..scenario import LoadedScenario
from ..simulation import anchors_of, simulate_run
from .site import Site, maps_at


@dataclass(frozen=True)
class RouteComparison:
    """Pooled samples over runs (1-D arrays of equal length) and the per-cycle mean curves."""

    run: np.ndarray
    t_s: np.ndarray
    error_m: np.ndarray
    crlb_m: np.ndarray
    total_m: np.ndarray

    def per_cycle(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t_s, mean error, median CRLB, median total) per distinct stamp over runs."""
        t = np.round(self.t_s, 6)
        ts, inv = np.unique(t, return_inverse=True)
        err = np.bincount(inv, weights=self.error_m) / np.bincount(inv)
        crlb = np.array([np.median(self.crlb_m[inv == i]) for i in range(ts.shape[0])])
        tot = np.array([np.median(self.total_m[inv == i]) for i in range(ts.shape[0])])
        return ts, err, crlb, tot

    def summary(self) -> dict:
        cov = np.isfinite(self.total_m)
        out = {
            "samples": int(self.error_m.shape[0]),
            "runs": int(np.unique(self.run).shape[0]),
            "mae_m": _r(np.mean(self.error_m)),
            "fraction_covered": _r(np.mean(cov)),
        }
        if cov.any():
            e, tot, crlb = self.error_m[cov], self.total_m[cov], self.crlb_m[cov]
            out |= {
                "covered_mae_m": _r(e.mean()),
                "covered_mean_crlb_m": _r(crlb.mean()),
                "covered_mean_total_bound_m": _r(tot.mean()),
                "mae_over_mean_total_bound": _r(e.mean() / max(tot.mean(), 1e-12)),
                "fraction_error_below_total_bound": _r(np.mean(e <= tot)),
                "spearman_error_vs_total_bound": _r(_spearman(e, tot)),
            }
        if (~cov).any():
            out["uncovered_mae_m"] = _r(self.error_m[~cov].mean())
        return out


def _r(x: float) -> float | None:
    x = float(x)
    return round(x, 6) if np.isfinite(x) else None


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    if a.shape[0] < 3:
        return float("nan")
    ra = np.argsort(np.argsort(a)).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def route_comparison(loaded: LoadedScenario, site: Site, *, runs: int, seed: int) -> RouteComparison:
    """Run the small campaign and pair each filter error with the bound at the true position."""
    scn = loaded.scenario
    anchors_xyz = anchors_of(scn).positions()
    cfg = locator_config_for(scn)
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("run", "t_s", "error_m", "crlb_m", "total_m")}
    for r in range(runs):
        run = simulate_run(loaded, run_seed_sequence(seed, loaded.name, r))
        ranges = correct_range_bias(run.ranges, run.profile)
        est = run_locator(run.anchors, ranges, run.imu, run.flow, "uwb", cfg)
        at = est.sensor == int(ObsKind.RANGE)
        t = est.t_s[at]
        err, keep = position_errors(t, est.x_m[at], est.y_m[at], run.truth.t_s, run.truth.x_m, run.truth.y_m)
        t = t[keep]
        k = np.clip(np.searchsorted(run.cycle_t_s, t - 1e-9), 0, run.cycle_t_s.shape[0] - 1)
        cm = maps_at(site, run.cycle_tag_xyz[k, :2], anchors_xyz)
        for key, v in (
            ("run", np.full(t.shape[0], r)),
            ("t_s", t),
            ("error_m", err),
            ("crlb_m", cm.crlb_m),
            ("total_m", cm.total_m),
        ):
            cols[key].append(np.asarray(v))
    return RouteComparison(**{k: np.concatenate(v) for k, v in cols.items()})
