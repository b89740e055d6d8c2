"""Initialisation from a window of asynchronous ranges (forktrack.estimation.initialise), on an
excerpt of a real DWM1001 log (Hanyang outdoor dynamic, LOS trajectory A case 1: one anchor per
stamp, anchor ids 3/5/9/12, tag at z = 1.1 m)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from forktrack.estimation import LocatorConfig, run_locator
from forktrack.estimation.initialise import InitWindow, multilaterate, window_from_rate
from forktrack.estimation.online import run_online
from forktrack.streams import Anchors, RangeStream

DATA = Path(__file__).parent / "data" / "estimation" / "hanyang_los_traja_case_1"
TAG_Z = 1.1


def _csv(name: str) -> np.ndarray:
    return np.genfromtxt(DATA / name, delimiter=",", names=True)


@pytest.fixture(scope="module")
def log():
    a = _csv("anchors.csv")
    anchors = Anchors(a["anchor_id"].astype(np.int64), a["x_m"], a["y_m"], a["z_m"])
    r = _csv("ranges.csv")
    t = r["t_s"]
    seq = np.concatenate([[0], np.cumsum(np.diff(t) != 0)]).astype(np.int64)  # rows sharing a stamp
    z = np.zeros(t.shape[0])
    ranges = RangeStream(t, r["anchor_id"].astype(np.int64), r["range_m"], z, seq, z.astype(np.int64))
    return anchors, ranges, _csv("truth.csv")


def test_log_is_asynchronous(log):
    _, ranges, _ = log
    n_batches = np.unique(ranges.seq).shape[0]
    assert n_batches >= len(ranges) - 2  # (almost) no two rows share a stamp


def test_batch_initialises_from_a_window(log):
    anchors, ranges, truth = log
    est = run_locator(anchors, ranges, None, None, "uwb", LocatorConfig(tag_z_m=TAG_Z))
    info = est.init
    n_batches = np.unique(ranges.seq).shape[0]
    assert len(est) == n_batches - est.counts["uwb_cycles_before_init"]
    # the window: 1.5 × the median per-anchor interval, computed here independently
    periods = [np.median(np.diff(ranges.t_s[ranges.anchor_id == a])) for a in anchors.anchor_id]
    assert info.window_s == pytest.approx(1.5 * np.median(periods), rel=1e-12)
    assert 0.09 < np.median(periods) < 0.11  # the DWM1001 ranges each anchor at ~10 Hz
    assert info.n_anchors == info.n_ranges >= 3 and info.n_batches == info.n_ranges
    assert 0 < info.t_end_s - info.t_start_s <= info.window_s
    assert est.t_s[0] == info.t_end_s
    # the fix equals a multilateration over the latest range of each anchor in that window
    sel = (ranges.t_s >= info.t_start_s) & (ranges.t_s <= info.t_end_s)
    assert np.unique(ranges.anchor_id[sel]).shape[0] == info.n_anchors == np.count_nonzero(sel)
    row_of = {a: j for j, a in enumerate(anchors.anchor_id.tolist())}  # ids are strings (any anchor id)
    rows = np.array([row_of[a] for a in ranges.anchor_id[sel].tolist()])
    p, _ = multilaterate(anchors.positions()[rows], ranges.range_m[sel], np.full(rows.shape[0], 0.1), TAG_Z)
    np.testing.assert_allclose([est.x_m[0], est.y_m[0]], p, atol=1e-12)
    # the truck stands still at the start: the fix is within a metre of the RTK truth
    assert np.hypot(est.x_m[0] - truth["x_m"][0], est.y_m[0] - truth["y_m"][0]) < 1.0
    used = est.range_status == 4
    assert np.count_nonzero(used) == info.n_ranges


def test_online_equals_batch_with_the_same_window(log):
    anchors, ranges, _ = log
    cfg = LocatorConfig(tag_z_m=TAG_Z)
    batch = run_locator(anchors, ranges, None, None, "uwb", cfg, init_window_s=0.15)
    online = run_online(anchors, ranges, None, None, "uwb", cfg, init_window_s=0.15)
    assert len(batch) == len(online) > 700
    np.testing.assert_array_equal(online.t_s, batch.t_s)
    np.testing.assert_allclose(online.state, batch.state, rtol=0, atol=1e-9)


def test_window_override_and_refusal(log):
    anchors, ranges, _ = log
    cfg = LocatorConfig(tag_z_m=TAG_Z)
    wide = run_locator(anchors, ranges, None, None, "uwb", cfg, init_window_s=2.0)
    # a longer window still uses the first stamps at which 3 anchors are covered
    assert wide.init.window_s == 2.0 and wide.init.n_anchors >= 3
    none = run_locator(anchors, ranges, None, None, "uwb", cfg, init_window_s=1e-4)
    assert len(none) == 0  # one anchor per stamp: no window of 0.1 ms sees 3 anchors
    two = ranges.select(np.isin(ranges.anchor_id, [3, 5]))
    assert len(run_locator(anchors, two, None, None, "uwb", cfg)) == 0  # only 2 anchors ever


def test_init_window_latest_range_per_anchor():
    xyz = np.array([[0.0, 0, 2], [10, 0, 2], [0, 10, 2], [10, 10, 2]])
    p_true = np.array([3.0, 4.0])
    d = np.hypot(np.linalg.norm(xyz[:, :2] - p_true, axis=1), 1.5 - 2.0)
    iw = InitWindow(xyz, 1.5, 0.5)
    assert iw.add(0.0, np.array([0]), np.array([d[0] + 5.0]), np.array([0.01]), np.array([10])) is None
    assert iw.add(0.1, np.array([1]), np.array([d[1]]), np.array([0.01]), np.array([11])) is None
    assert iw.add(0.2, np.array([0]), np.array([d[0]]), np.array([0.01]), np.array([12])) is None  # new 0
    fix = iw.add(0.3, np.array([2]), np.array([d[2]]), np.array([0.01]), np.array([13]))
    np.testing.assert_allclose(fix.p, p_true, atol=1e-9)
    assert sorted(fix.rows_used.tolist()) == [11, 12, 13]
    assert (fix.info.t_start_s, fix.info.t_end_s, fix.info.n_batches) == (0.1, 0.3, 3)
    # rows older than the window drop out
    iw2 = InitWindow(xyz, 1.5, 0.15)
    for k, t in enumerate((0.0, 0.1, 0.2)):
        fix2 = iw2.add(t, np.array([k]), np.array([d[k]]), np.array([0.01]), np.array([k]))
    assert fix2 is None
    assert np.isnan(window_from_rate(np.array([0.0, 0.1]), np.array([0, 1])))  # no anchor repeats
