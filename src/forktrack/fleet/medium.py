"""The shared UWB channel applied to a fleet's simulated range streams.

Each truck's streams come from the single-truck simulator on the truck's own clock; its UWB cycle
k at t_local happens at t_fleet = t_local + offset on the fleet clock. The channel decides, per
cycle and anchor, whether a simulated range reaches the locator:

- ``none``: every range passes (each tag alone on its own channel);
- ``tdma`` (cycles at the superframe rate): cycle k of tag i passes when the tag owns a slot in
  superframe K = ⌊t_fleet / T_sf⌋ (:func:`~forktrack.fleet.channel_access.tdma_schedule`; tag
  order = fleet order); within the slot the tag ranges with the ``anchors_per_slot`` anchors
  it hears strongest (highest simulated RSS). Cycles are stamped at the superframe start: the
  slot's offset inside the superframe (< T_sf) is not modelled as a delay.
- ``aloha`` (cycles at the tag rate r): the transmission of cycle k happens at
  t_fleet + u/r, u ~ U(0, 1) (unsynchronised tags with random phase); anchor j hears it when the
  link is not OUT; it is lost at j when another heard transmission overlaps it within the
  update's air time T = frames_per_update · T_frame (optional capture on the mean RSS of the
  links, the profile's P_c(L)). A range passes when its (cycle, anchor) reception survives.

A truck's tag is on only while its route runs; TDMA still reserves its slots (static schedule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scenario import ChannelAccess
from ..streams import LinkClass, RangeStream
from .channel_access import aloha_receptions, superframes_per_update, tdma_schedule


@dataclass(frozen=True)
class TruckTrace:
    """What the channel needs of one truck's run (fleet order = tag order)."""

    cycle_t_s: np.ndarray  #: (N,) local cycle stamps [s]
    offset_s: float  #: start offset on the fleet clock [s]
    link_class: np.ndarray  #: (N, M) LinkClass codes
    rss_mean_dbm: np.ndarray  #: (N, M) mean RSS of the links [dBm], −inf where OUT
    ranges: RangeStream  #: simulated ranges
    anchor_ids: np.ndarray  #: (M,) anchor id of each link column


def cell_of_rows(tr: TruckTrace) -> tuple[np.ndarray, np.ndarray]:
    """(cycle index, anchor column) of every range row (the latest cycle stamp ≤ the row's)."""
    cyc = np.searchsorted(tr.cycle_t_s, tr.ranges.t_s + 1e-9, side="right") - 1
    order = np.argsort(tr.anchor_ids)
    col = order[np.searchsorted(tr.anchor_ids[order], tr.ranges.anchor_id)]
    return np.clip(cyc, 0, len(tr.cycle_t_s) - 1), col


def _strongest(tr: TruckTrace, cyc: np.ndarray, col: np.ndarray, keep: int) -> np.ndarray:
    """Rows among the ``keep`` strongest (mean RSS) of their cycle."""
    power = tr.rss_mean_dbm[cyc, col]
    order = np.lexsort((-power, cyc))  # by cycle, strongest first
    rank = np.empty(len(order), dtype=np.int64)
    first = np.r_[0, np.flatnonzero(np.diff(cyc[order])) + 1]
    starts = np.repeat(first, np.diff(np.r_[first, len(order)]))
    rank[order] = np.arange(len(order)) - starts
    return rank < keep


def tdma_masks(trucks: list[TruckTrace], ca: ChannelAccess) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(offered, passed) row masks per truck under TDMA."""
    t = ca.tdma
    t_sf = t.superframe_ms / 1e3
    every = superframes_per_update(t.rate_per_tag_hz, t_sf)
    supers = [np.floor((tr.cycle_t_s + tr.offset_s) / t_sf + 1e-9).astype(np.int64) for tr in trucks]
    n_sf = 1 + max((int(s.max()) for s in supers if s.size), default=0)
    owned = tdma_schedule(len(trucks), n_sf, t.slots, every, t.overflow)
    offered, passed = [], []
    for i, tr in enumerate(trucks):
        cyc, col = cell_of_rows(tr)
        off = _strongest(tr, cyc, col, t.anchors_per_slot) if len(cyc) else np.zeros(0, dtype=bool)
        offered.append(off)
        passed.append(off & owned[i, supers[i][cyc]])
    return offered, passed


def aloha_masks(
    trucks: list[TruckTrace], ca: ChannelAccess, rngs: list[np.random.Generator]
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(offered, passed) row masks per truck under pure ALOHA (one generator per truck)."""
    a = ca.aloha
    airtime = a.frames_per_update * ca.frame_airtime_s()
    times = [tr.cycle_t_s + tr.offset_s + rng.uniform(0.0, 1.0 / a.rate_per_tag_hz, tr.cycle_t_s.shape)
             for tr, rng in zip(trucks, rngs, strict=True)]  # fmt: skip
    tags = np.concatenate([np.full(len(tr.cycle_t_s), i) for i, tr in enumerate(trucks)])
    heard = np.concatenate([tr.link_class != int(LinkClass.OUT) for tr in trucks])
    power = np.concatenate([tr.rss_mean_dbm for tr in trucks])
    ok = aloha_receptions(np.concatenate(times), tags, heard, airtime, power, a.capture_db)
    offered, passed = [], []
    start = 0
    for tr in trucks:
        cyc, col = cell_of_rows(tr)
        offered.append(np.ones(len(cyc), dtype=bool))
        passed.append(ok[start + cyc, col])
        start += len(tr.cycle_t_s)
    return offered, passed


def channel_masks(trucks: list[TruckTrace], ca: ChannelAccess, rngs: list[np.random.Generator]):
    """(offered, passed) range-row masks per truck for the scenario's channel-access mode."""
    if ca.mode == "tdma":
        return tdma_masks(trucks, ca)
    if ca.mode == "aloha":
        return aloha_masks(trucks, ca, rngs)
    every = [np.ones(len(tr.ranges), dtype=bool) for tr in trucks]
    return every, every
