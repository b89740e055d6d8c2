"""Channel access: DW1000 air time by hand, pure ALOHA against e^(−2G), TDMA rate against slots."""

import math

import numpy as np
import pytest

from forktrack.fleet.channel_access import (
    aloha_receptions,
    aloha_success_analytic,
    frame_airtime_s,
    superframes_per_update,
    tdma_rate_hz,
    tdma_schedule,
)


def test_frame_airtime_by_hand():
    # 6.8 Mbps, PRF 64, 128 symbols, 12 bytes: (128 + 8) x 1017.63 ns + 21 x 1025.64 ns
    # + (96 + 48) x 128.21 ns
    expect = 136 * 1017.63e-9 + 21 * 1025.64e-9 + 144 * 128.21e-9
    assert frame_airtime_s(6800, 64, 128, 12) == pytest.approx(expect, rel=1e-12)
    assert 170e-6 < expect < 185e-6  # Sewio's RF5 blink: 175 us
    # 110 kbps: 64-symbol SFD, PHR at 110 kbps; 50 bytes = 400 bits -> two RS blocks
    slow = (1024 + 64) * 993.59e-9 + 21 * 8205.13e-9 + (400 + 96) * 8205.13e-9
    assert frame_airtime_s(110, 16, 1024, 50) == pytest.approx(slow, rel=1e-12)
    with pytest.raises(ValueError):
        frame_airtime_s(1000, 64, 128, 12)


@pytest.mark.parametrize("load", [0.05, 0.2, 0.5])
def test_pure_aloha_poisson_success_matches_exp_minus_2g(load):
    rng = np.random.default_rng(7)
    airtime, tags, horizon = 1e-3, 200, 40.0
    rate = load / (tags * airtime)  # G = N r T
    n = rng.poisson(tags * rate * horizon)
    t = rng.uniform(0, horizon, n)
    tag = rng.integers(0, tags, n)
    ok = aloha_receptions(t, tag, np.ones((n, 1), dtype=bool), airtime)[:, 0]
    inner = (t > 1.0) & (t < horizon - 1.0)  # away from the edges of the window
    p = ok[inner].mean()
    sd = math.sqrt(p * (1 - p) / inner.sum())
    assert abs(p - aloha_success_analytic(load)) < 4 * sd + 2e-3


def test_aloha_unheard_frames_do_not_collide_and_capture_saves_the_strong():
    t = np.array([0.0, 0.5e-3, 10e-3])
    tag = np.array([0, 1, 2])
    heard = np.array([[True, True], [True, False], [True, True]])
    ok = aloha_receptions(t, tag, heard, 1e-3)
    assert ok.tolist() == [[False, True], [False, False], [True, True]]
    power = np.array([[-70.0, -70.0], [-80.0, -90.0], [-70.0, -70.0]])
    ok = aloha_receptions(t, tag, heard, 1e-3, power, capture_db=6.0)
    assert ok[:, 0].tolist() == [True, False, True]  # 10 dB stronger survives, the weak one does not


def test_tdma_rate_follows_slot_count():
    slots, sf, rate = 15, 0.1, 10.0
    for n in (1, 5, 15, 20, 50, 100):
        owned = tdma_schedule(n, 1000, slots, superframes_per_update(rate, sf), "slow")
        measured = owned.sum(axis=1) / (1000 * sf)  # updates per second per tag
        expect = rate if n <= slots else slots / (n * sf)
        assert np.allclose(measured, expect, rtol=0.01, atol=0.01)
        assert tdma_rate_hz(n, slots, sf, rate, "slow") == pytest.approx(expect)
        assert owned.sum(axis=0).max() <= slots  # never more tags than slots in a superframe
    starve = tdma_schedule(20, 100, slots, 1, "starve")
    assert starve[:15].all() and not starve[15:].any()


def test_tdma_half_rate_tags_share_slots_over_two_superframes():
    owned = tdma_schedule(30, 10, 15, superframes_per_update(5.0, 0.1), "starve")
    assert (owned.sum(axis=1) == 5).all()  # every tag 5 Hz
    assert (owned.sum(axis=0) == 15).all()  # every slot used
    with pytest.raises(ValueError):
        superframes_per_update(3.0, 0.1)
