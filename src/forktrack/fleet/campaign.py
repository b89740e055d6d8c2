"""Fleet campaigns: R replays of N trucks sharing the channel, per scheme and fleet size.

A task is one replay r: it simulates the largest fleet once per UWB cycle rate (a truck's streams
do not depend on N, :mod:`forktrack.fleet.replay`), then for every scheme (``none`` / ``tdma`` /
``aloha``) and fleet size N applies the channel to the first N trucks and locates each. Tasks
run one after another, on a process pool (``workers``) or as Dask tasks (``dask``); the results
do not depend on which.

Statistics per (scheme, N), pooled over replays (evo's rule: pooled errors, never averages of
per-run figures):

- per truck: ``mae_m`` (pooled errors), ``update_rate_hz`` = cycles with ≥ 1 range passed / route
  time, ``fix_rate_hz`` (≥ 3 ranges), ``loss_rate`` = 1 − passed / offered ranges, ``starved``
  replays (locator never initialised);
- fleet: ``mae_m`` pooled over all trucks' errors, ``update_rate_hz`` mean over trucks,
  ``loss_rate`` pooled over ranges, ``starved_fraction`` of truck-replays;
- analytic (:mod:`forktrack.fleet.channel_access`): TDMA r_tdma(N) and the number of served tags;
  ALOHA the offered load G = N r T of a receiver hearing every tag, its success e^(−2G) and
  the update rate r e^(−2G) (all tags in range: a lower bound on what a large hall gives).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache

import numpy as np

from ..errors import ForktrackError
from ..estimation import parse_config
from ..scenario import ChannelAccess, LoadedScenario, check_channel_access, load_scenario
from .channel_access import aloha_success_analytic, tdma_rate_hz, tdma_served_tags
from .replay import TruckResult, cycle_rate_hz, fleet_replay, simulate_trucks, slim

MODES = ("none", "tdma", "aloha")


@lru_cache(maxsize=4)
def _load(scenario: str) -> LoadedScenario:
    """The scenario in a worker (routes were checked once, by :func:`run_fleet_campaign`)."""
    return load_scenario(scenario, check_route=False)


def fleet_task(scenario: str, run: int, seed: int, config: str, modes: tuple[str, ...],
               counts: tuple[int, ...]) -> tuple[int, dict[str, dict[int, list[TruckResult]]]]:  # fmt: skip
    """Replay ``run``: {mode: {N: [TruckResult per truck]}}."""
    loaded = _load(scenario)
    scn = loaded.scenario
    inertial = bool(parse_config(config)[0] - {"uwb"})
    sims: dict[float, list] = {}
    out: dict[str, dict[int, list[TruckResult]]] = {}
    for mode in modes:
        ca = check_channel_access(loaded, mode)
        rate = cycle_rate_hz(ca, scn.sensors.uwb.rate_hz)
        if rate not in sims:
            runs = simulate_trucks(loaded, max(counts), run, seed, rate)
            sims[rate] = [slim(r, inertial) for r in runs]
        out[mode] = {n: fleet_replay(loaded, sims[rate][:n], ca, run, seed, config) for n in counts}
    return run, out


def _map(tasks: list[tuple], workers: int, dask: str | None, progress: Callable[[int, int], None] | None):
    if dask is not None:
        from ..dask_exec import map_on_dask

        yield from map_on_dask(fleet_task, tasks, dask, progress)
        return
    if workers <= 1 or len(tasks) == 1:
        for i, t in enumerate(tasks):
            yield fleet_task(*t)
            if progress:
                progress(i + 1, len(tasks))
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
        for i, res in enumerate(pool.map(fleet_task, *zip(*tasks, strict=True))):
            yield res
            if progress:
                progress(i + 1, len(tasks))


def run_fleet_campaign(
    scenario: str,
    *,
    runs: int,
    seed: int,
    config: str = "uwb",
    modes: Sequence[str] | None = None,
    counts: Sequence[int] | None = None,
    workers: int = 1,
    dask: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Run the fleet campaign and return its summary (JSON-ready; module docstring)."""
    loaded = load_scenario(scenario)
    scn = loaded.scenario
    if scn.fleet is None:
        raise ForktrackError("the scenario has no 'fleet' section", file=loaded.path, field="fleet")
    modes = tuple(modes or (scn.channel_access.mode,))
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise ForktrackError(
            f"unknown scheme(s) {', '.join(bad)}; known: {', '.join(MODES)}", field="--modes"
        )
    for m in modes:
        check_channel_access(loaded, m)
    n_max = len(scn.fleet.trucks)
    counts = tuple(sorted(set(counts or (n_max,))))
    if counts[0] < 1 or counts[-1] > n_max:
        raise ForktrackError(f"fleet sizes must be in 1..{n_max} (the scenario's trucks)", field="--trucks")
    if runs < 1:
        raise ForktrackError(f"must be >= 1, got {runs}", field="--runs")
    tasks = [(scenario, r, seed, config, modes, counts) for r in range(runs)]
    by_run = dict(_map(tasks, workers, dask, progress))
    results = {m: {n: [by_run[r][m][n] for r in range(runs)] for n in counts} for m in modes}
    return {
        "scenario": scn.name,
        "seed": seed,
        "runs": runs,
        "config": config,
        "channel_access": scn.channel_access.model_dump(mode="json"),
        "frame_airtime_us": round(scn.channel_access.frame_airtime_s() * 1e6, 3),
        "schemes": {
            m: {str(n): summarize_fleet(results[m][n], scn.channel_access, m, n) for n in counts}
            for m in modes
        },
    }


def _r(x: float | None, nd: int = 6) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def _truck_stats(per_run: list[TruckResult]) -> dict:
    errs = [r.errors_m for r in per_run if r.errors_m is not None and r.errors_m.size]
    time_s = sum(r.duration_s for r in per_run)
    offered = sum(r.offered for r in per_run)
    return {
        "mae_m": _r(float(np.mean(np.concatenate(errs)))) if errs else None,
        "update_rate_hz": _r(sum(r.updates for r in per_run) / time_s),
        "fix_rate_hz": _r(sum(r.fixes for r in per_run) / time_s),
        "loss_rate": _r(1 - sum(r.passed for r in per_run) / offered) if offered else None,
        "starved": len(per_run) - len(errs),
    }


def summarize_fleet(replays: list[list[TruckResult]], ca: ChannelAccess, mode: str, n: int) -> dict:
    """Per-truck, fleet and analytic statistics of one (scheme, N) over the replays."""
    trucks = [_truck_stats([rep[i] for rep in replays]) for i in range(n)]
    flat = [t for rep in replays for t in rep]
    errs = [t.errors_m for t in flat if t.errors_m is not None and t.errors_m.size]
    offered = sum(t.offered for t in flat)
    fleet = {
        "mae_m": _r(float(np.mean(np.concatenate(errs)))) if errs else None,
        "p95_m": _r(float(np.percentile(np.concatenate(errs), 95))) if errs else None,
        "update_rate_hz": _r(float(np.mean([t["update_rate_hz"] for t in trucks]))),
        "fix_rate_hz": _r(float(np.mean([t["fix_rate_hz"] for t in trucks]))),
        "loss_rate": _r(1 - sum(t.passed for t in flat) / offered) if offered else None,
        "starved_fraction": _r((len(flat) - len(errs)) / len(flat)),
    }
    return {"trucks": n, "fleet": fleet, "analytic": analytic(ca, mode, n), "per_truck": trucks}


def analytic(ca: ChannelAccess, mode: str, n: int) -> dict:
    """Closed-form capacity figures of the scheme for n tags (module docstring)."""
    if mode == "tdma":
        t = ca.tdma
        sf = t.superframe_ms / 1e3
        return {
            "update_rate_hz": _r(tdma_rate_hz(n, t.slots, sf, t.rate_per_tag_hz, t.overflow)),
            "served_tags": tdma_served_tags(n, t.slots, sf, t.rate_per_tag_hz, t.overflow),
        }
    if mode == "aloha":
        a = ca.aloha
        airtime = a.frames_per_update * ca.frame_airtime_s()
        g = n * a.rate_per_tag_hz * airtime
        p = float(aloha_success_analytic(g))
        return {"offered_load": _r(g), "success": _r(p), "update_rate_hz": _r(a.rate_per_tag_hz * p)}
    return {}
