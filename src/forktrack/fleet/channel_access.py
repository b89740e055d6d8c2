"""Medium access of many UWB tags on one channel: DW1000 frame air time, TDMA, pure ALOHA.

Pure numpy; every random draw comes from the generator passed in.

**Frame air time** (DW1000 / IEEE 802.15.4a HRP PHY; Decawave DW1000 user manual §9.3)::

    T_frame = (N_pre + N_sfd) · T_psym + 21 · T_phr + (8 B + 48 ⌈8 B / 330⌉) · T_bit

with preamble symbol T_psym = 993.59 ns (PRF 16 MHz) or 1017.63 ns (PRF 64 MHz), N_sfd = 64
symbols at 110 kbps and 8 otherwise, the 21-bit PHY header sent at 850 kbps (110 kbps for the
110 kbps mode: T_phr = 1025.64 ns or 8205.13 ns), B the MAC frame length in bytes (FCS
included) and T_bit = 128.21 ns / 1025.64 ns / 8205.13 ns at 6.8 Mbps / 850 kbps / 110 kbps;
48 Reed–Solomon parity bits protect each block of up to 330 data bits. At 6.8 Mbps, PRF 64,
128-symbol preamble and 12 bytes, T_frame ≈ 178 µs (Sewio's RF5 blink: 175 µs).

**TDMA** (Qorvo PANS-like). A superframe of length T_sf holds S slots of length T_slot
(S · T_slot ≤ T_sf). A tag at rate r needs one slot every m = 1/(r T_sf) superframes, so the
network serves S · m tags at r. Tag i < S·m owns slot i mod S in the superframes k with
k ≡ ⌊i / S⌋ (mod m). Beyond that (N > S·m) the ``overflow`` policy decides: ``starve`` — tags
i ≥ S·m get no slot; ``slow`` — slots go round-robin over all N tags (global slot g = k S + s
belongs to tag g mod N), so every tag gets r' = S / (N T_sf) < r. In a slot the tag ranges
with at most A anchors (``anchors_per_slot``). Per-tag rate:

    r_tdma(N) = r                  if N ≤ S m
              = S / (N T_sf)       if N > S m and overflow = slow   (0 for starved tags)

**Pure ALOHA.** Tags transmit unsynchronised; a frame of air time T at receiver j is lost when
another frame heard by j overlaps it, |t − t'| < T (vulnerable period 2T). For Poisson traffic of
offered load G = N r T (frames per frame time) at a receiver that hears all N tags, the success
probability is P = e^(−2G) (Abramson; the ALOHA closed form Ridolfi et al., Sensors 2018,
18(6):1875 apply to UWB TDoA / TWR). With *capture*, a frame survives the overlap when its
received power exceeds the strongest overlapping frame's by ``capture_db``.
"""

from __future__ import annotations

import math

import numpy as np

PREAMBLE_SYMBOL_S = {16: 993.59e-9, 64: 1017.63e-9}
#: data bit time [s] and PHY-header bit time [s] by data rate [kbps]
DATA_BIT_S = {110: 8205.13e-9, 850: 1025.64e-9, 6800: 128.21e-9}
PHR_BIT_S = {110: 8205.13e-9, 850: 1025.64e-9, 6800: 1025.64e-9}
PHR_BITS = 21
RS_BLOCK_BITS = 330
RS_PARITY_BITS = 48


def frame_airtime_s(data_rate_kbps: int, prf_mhz: int, preamble_symbols: int, payload_bytes: int) -> float:
    """Air time [s] of one DW1000 frame (module docstring); raises ValueError on an unknown mode."""
    if data_rate_kbps not in DATA_BIT_S or prf_mhz not in PREAMBLE_SYMBOL_S:
        raise ValueError(f"unknown PHY mode {data_rate_kbps} kbps / PRF {prf_mhz} MHz")
    sfd = 64 if data_rate_kbps == 110 else 8
    bits = 8 * payload_bytes
    coded = bits + RS_PARITY_BITS * math.ceil(bits / RS_BLOCK_BITS)
    shr = (preamble_symbols + sfd) * PREAMBLE_SYMBOL_S[prf_mhz]
    return shr + PHR_BITS * PHR_BIT_S[data_rate_kbps] + coded * DATA_BIT_S[data_rate_kbps]


# ------------------------------------------------------------------------------------------- TDMA
def superframes_per_update(rate_hz: float, superframe_s: float) -> int:
    """m = 1 / (r T_sf), the superframes between a tag's slots; ValueError if not a whole number."""
    m = 1.0 / (rate_hz * superframe_s)
    if m < 1 - 1e-9 or abs(m - round(m)) > 1e-6:
        raise ValueError(f"1/(rate x superframe) = {m:g} must be a whole number >= 1")
    return round(m)


def tdma_schedule(n_tags: int, n_superframes: int, slots: int, every: int, overflow: str) -> np.ndarray:
    """(n_tags, n_superframes) bool: tag i has a slot in superframe k (module docstring)."""
    k = np.arange(n_superframes)
    owned = np.zeros((n_tags, n_superframes), dtype=bool)
    capacity = slots * every
    if n_tags <= capacity or overflow == "starve":
        for i in range(min(n_tags, capacity)):
            owned[i] = (k % every) == (i // slots)
        return owned
    if overflow != "slow":
        raise ValueError(f"unknown overflow policy {overflow!r}")
    g = k[:, None] * slots + np.arange(slots)[None, :]  # global slot numbers (K, S)
    tag_of = g % n_tags
    for s in range(slots):
        owned[tag_of[:, s], k] = True
    return owned


def tdma_rate_hz(n_tags: int, slots: int, superframe_s: float, rate_hz: float, overflow: str) -> float:
    """Per-tag update rate [Hz] for N tags (0 for the starved ones under ``starve``: the rate of
    a served tag is returned; :func:`tdma_served_tags` gives how many are served)."""
    every = superframes_per_update(rate_hz, superframe_s)
    if n_tags <= slots * every or overflow == "starve":
        return rate_hz
    return slots / (n_tags * superframe_s)


def tdma_served_tags(n_tags: int, slots: int, superframe_s: float, rate_hz: float, overflow: str) -> int:
    every = superframes_per_update(rate_hz, superframe_s)
    return n_tags if overflow == "slow" else min(n_tags, slots * every)


# ------------------------------------------------------------------------------------------ ALOHA
def aloha_success_analytic(offered_load: float | np.ndarray) -> float | np.ndarray:
    """Pure-ALOHA success probability e^(−2G) for offered load G."""
    return np.exp(-2.0 * np.asarray(offered_load, dtype=float))


def aloha_receptions(
    tx_time_s: np.ndarray,
    tx_tag: np.ndarray,
    heard: np.ndarray,
    airtime_s: float,
    power_dbm: np.ndarray | None = None,
    capture_db: float | None = None,
) -> np.ndarray:
    """(n_tx, M) bool: transmission n received by receiver j.

    ``heard`` (n_tx, M) says which receivers are in radio range of each transmission; a heard
    frame is received unless another heard frame (of another tag) overlaps it in time at that
    receiver, |t_n − t_l| < ``airtime_s``; with ``capture_db`` (and ``power_dbm`` (n_tx, M)) it
    survives when its power exceeds every overlapping frame's by at least ``capture_db``."""
    tx_time_s = np.asarray(tx_time_s, dtype=float)
    ok = np.zeros(heard.shape, dtype=bool)
    for j in range(heard.shape[1]):
        idx = np.flatnonzero(heard[:, j])
        if idx.size == 0:
            continue
        order = idx[np.argsort(tx_time_s[idx], kind="stable")]
        t = tx_time_s[order]
        tags = tx_tag[order]
        pw = power_dbm[order, j] if power_dbm is not None else None
        ok[order, j] = _survivors(t, tags, airtime_s, pw, capture_db)
    return ok


def _survivors(t, tags, airtime_s, pw, capture_db) -> np.ndarray:
    """Frames (sorted by time) that no overlapping frame of another tag destroys."""
    n = t.shape[0]
    alive = np.ones(n, dtype=bool)
    strongest = np.full(n, -np.inf)
    collided = np.zeros(n, dtype=bool)
    for d in range(1, n):
        close = (t[d:] - t[:-d]) < airtime_s
        if not close.any():
            break
        a = np.flatnonzero(close & (tags[d:] != tags[:-d]))
        if a.size == 0:
            continue
        b = a + d  # frame a and frame b overlap
        collided[a] = True
        collided[b] = True
        if pw is not None:
            np.maximum.at(strongest, a, pw[b])
            np.maximum.at(strongest, b, pw[a])
    if capture_db is None or pw is None:
        alive &= ~collided
    else:
        alive &= ~collided | (pw >= strongest + capture_db)
    return alive
