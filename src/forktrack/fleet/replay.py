"""One fleet replay: simulate every truck, pass its ranges through the shared channel, locate it.

Seed tree: truck i of replay r of scenario s draws its streams from
``SeedSequence(seed, spawn_key=(crc32(s), r, i))`` and its channel draws (ALOHA phases) from
``SeedSequence(seed, spawn_key=(crc32(s), r, i, CHANNEL_KEY))``: a truck's noise does not depend on
how many trucks share the channel, so the N-truck fleets of a capacity curve are paired.

Per truck the replay reports the position errors at its UWB updates (the locator's estimate right
after each range batch, scored against truth as :mod:`forktrack.campaign` does), the ranges the
scheme offered and the ones that passed, and the number of cycles that delivered ≥ 1 range
(updates) and ≥ 3 ranges (fixes). A truck whose locator never initialises (no cycle with ≥ 3
ranges: a starved TDMA tag) has no errors and is counted as starved.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass

import numpy as np

from ..campaign import correct_range_bias, locator_config_for
from ..errors import ForktrackError
from ..estimation import ObsKind, parse_config, run_locator
from ..metrics import position_errors
from ..scenario import ChannelAccess, LoadedScenario
from ..simulation import SimulatedRun, simulate_run
from ..streams import LinkClass
from .medium import TruckTrace, cell_of_rows, channel_masks
from .trucks import truck_scenario

CHANNEL_KEY = 0x13C4  #: last spawn-key element of a truck's channel draws
MIN_FIX_RANGES = 3


def truck_seed(seed: int, scenario: str, run: int, truck: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(zlib.crc32(scenario.encode("utf-8")), run, truck))


def channel_rng(seed: int, scenario: str, run: int, truck: int) -> np.random.Generator:
    key = (zlib.crc32(scenario.encode("utf-8")), run, truck, CHANNEL_KEY)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def cycle_rate_hz(ca: ChannelAccess, default_hz: float) -> float:
    """The UWB cycle rate the trucks are simulated at for this scheme."""
    if ca.mode == "tdma":
        return 1e3 / ca.tdma.superframe_ms
    if ca.mode == "aloha":
        return ca.aloha.rate_per_tag_hz
    return default_hz


@dataclass(frozen=True)
class TruckResult:
    """One truck in one replay."""

    truck: int
    errors_m: np.ndarray | None  #: position errors at the UWB updates (None: never initialised)
    offered: int  #: ranges the scheme offered
    passed: int  #: ranges that reached the locator
    updates: int  #: cycles with >= 1 range passed
    fixes: int  #: cycles with >= 3 ranges passed
    duration_s: float  #: route duration [s]


def simulate_trucks(
    loaded: LoadedScenario, n: int, run: int, seed: int, rate_hz: float
) -> list[SimulatedRun]:
    """The first ``n`` trucks' runs of replay ``run`` at UWB cycle rate ``rate_hz``."""
    fleet = loaded.scenario.fleet
    if fleet is None or n > len(fleet.trucks):
        have = 0 if fleet is None else len(fleet.trucks)
        raise ForktrackError(f"{n} trucks asked, the scenario's fleet has {have}", field="--trucks")
    out = []
    for i in range(n):
        one = truck_scenario(loaded, i, uwb_rate_hz=rate_hz)
        out.append(simulate_run(one, truck_seed(seed, loaded.name, run, i)))
    return out


def trace_of(run: SimulatedRun, offset_s: float) -> TruckTrace:
    lc = run.links.link_class
    heard = lc != int(LinkClass.OUT)
    power = np.full(lc.shape, -np.inf)
    if heard.any():
        _, _, rss, _ = run.profile.curves(lc[heard], run.links.path_m[heard])
        power[heard] = rss
    return TruckTrace(run.cycle_t_s, offset_s, lc, power, run.ranges, run.anchors.anchor_id)


def locate_truck(
    run: SimulatedRun, keep: np.ndarray, config: str, loaded: LoadedScenario
) -> np.ndarray | None:
    """Position errors of ``config`` on the passed ranges (None if it never initialises)."""
    ranges = correct_range_bias(run.ranges.select(keep), run.profile)
    if len(ranges) == 0:
        return None
    cfg = locator_config_for(loaded.scenario)
    try:
        est = run_locator(run.anchors, ranges, run.imu, run.flow, config, cfg)
    except ForktrackError:
        return None
    at = est.sensor == int(ObsKind.RANGE)
    if not at.any():
        return None
    truth = run.truth
    errors, _ = position_errors(est.t_s[at], est.x_m[at], est.y_m[at], truth.t_s, truth.x_m, truth.y_m)
    return errors


def fleet_replay(
    loaded: LoadedScenario, runs: list[SimulatedRun], ca: ChannelAccess, run: int, seed: int, config: str
) -> list[TruckResult]:
    """Apply the channel ``ca`` to the trucks' runs and locate every truck."""
    _, strategy = parse_config(config)
    if strategy is not None and (strategy.evidence_required or strategy.truth_oracle):
        raise ForktrackError(
            f"{config!r} needs link evidence; fleet campaigns do not provide it", field="--config"
        )
    trucks = loaded.scenario.fleet.trucks
    traces = [trace_of(r, trucks[i].start_offset_s) for i, r in enumerate(runs)]
    rngs = [channel_rng(seed, loaded.name, run, i) for i in range(len(runs))]
    offered, passed = channel_masks(traces, ca, rngs)
    out = []
    for i, r in enumerate(runs):
        cyc, _ = cell_of_rows(traces[i])
        per_cycle = np.bincount(cyc[passed[i]], minlength=len(r.cycle_t_s))
        out.append(
            TruckResult(
                truck=i,
                errors_m=locate_truck(r, passed[i], config, loaded),
                offered=int(offered[i].sum()),
                passed=int(passed[i].sum()),
                updates=int(np.count_nonzero(per_cycle >= 1)),
                fixes=int(np.count_nonzero(per_cycle >= MIN_FIX_RANGES)),
                duration_s=float(r.truth.t_s[-1] - r.truth.t_s[0]),
            )
        )
    return out


def slim(run: SimulatedRun, keep_inertial: bool) -> SimulatedRun:
    """The run without what a fleet replay does not read (memory for 100-truck fleets)."""
    return dataclasses.replace(
        run, imu=run.imu if keep_inertial else None, flow=run.flow if keep_inertial else None
    )
