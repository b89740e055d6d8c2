"""Robust by default on real logs: `locate` on CSV logs picks <sensors>+nlos, and faults that real
devices produce (a +1000 m range, a range 50 m off, a stuck anchor, a burst of NLOS ranges) move the
estimate by less than the filter's own 3σ."""

from __future__ import annotations

import json

import numpy as np
import pytest

from forktrack.cli import main
from forktrack.estimation import LocatorConfig, run_locator
from forktrack.io.csv_logs import write_anchors_csv, write_stream_csv
from forktrack.io.log_readers import read_ranges_csv
from forktrack.streams import Anchors, RangeStream

XYZ = np.array([[0.0, 0.0, 2.0], [12.0, 0.0, 2.5], [12.0, 9.0, 2.0], [0.0, 9.0, 2.5], [6.0, -1.0, 3.0]])
IDS = np.array(["A1", "A2", "A3", "A4", "A5"])
CFG = LocatorConfig(tag_z_m=1.5, range_sigma_m=0.05)  # the σ of the synthetic ranges of _log


def _log(seed: int = 11):
    """A tag driving a slow arc inside five anchors; every anchor ranged at each 0.1 s stamp."""
    t = np.arange(0.0, 30.0, 0.1)
    tag = np.column_stack([3 + 0.2 * t, 2 + 5 * np.sin(0.05 * t), np.full(t.size, 1.5)])
    rng = np.random.default_rng(seed)
    d = np.linalg.norm(tag[:, None, :] - XYZ[None], axis=2) + rng.normal(0, 0.05, (t.size, len(IDS)))
    return t, d


def _stream(t, d) -> RangeStream:
    m = d.shape[1]
    return RangeStream(
        t_s=np.repeat(t, m),
        anchor_id=np.tile(IDS, t.size),
        range_m=d.ravel(),
        rss_dbm=np.full(d.size, -80.0),
        seq=np.repeat(np.arange(t.size), m),
        link_class=np.full(d.size, -1),
    )


ANCHORS = Anchors(IDS, XYZ[:, 0], XYZ[:, 1], XYZ[:, 2])


def _fault(kind: str, t: np.ndarray, d: np.ndarray) -> np.ndarray:
    d = d.copy()
    k = int(np.searchsorted(t, 15.0))
    if kind == "plus_1000m":
        d[k, 1] += 1000.0
    elif kind == "range_50m_off":
        d[k, 2] = 50.0 + d[k, 2]
    elif kind == "stuck_anchor":  # anchor A4 repeats its last value for 6 s while the tag moves
        d[k : k + 60, 3] = d[k, 3]
    elif kind == "nlos_burst":  # 2 s of NLOS on A1: excess 0.5–3 m
        rng = np.random.default_rng(2)
        d[k : k + 20, 0] += rng.uniform(0.5, 3.0, 20)
    return d


def _through_csv(tmp_path, stream: RangeStream) -> RangeStream:
    """The stream as `locate` sees it: written as a CSV log and read back by the log reader."""
    write_stream_csv(stream, tmp_path / "r.csv")
    return read_ranges_csv(tmp_path / "r.csv", set(IDS.tolist()), drop_stale=True)[0]


@pytest.mark.parametrize("kind", ["plus_1000m", "range_50m_off", "stuck_anchor", "nlos_burst"])
def test_faults_move_the_robust_estimate_less_than_its_3_sigma(kind, tmp_path):
    t, d = _log()
    clean = run_locator(ANCHORS, _through_csv(tmp_path, _stream(t, d)), None, None, "uwb+nlos", CFG)
    hit = run_locator(
        ANCHORS, _through_csv(tmp_path, _stream(t, _fault(kind, t, d))), None, None, "uwb+nlos", CFG
    )
    assert np.array_equal(clean.t_s, hit.t_s)  # every stamp keeps ≥ 1 range: same update times
    shift = np.hypot(hit.x_m - clean.x_m, hit.y_m - clean.y_m)
    # the filter's own 1σ along its worst direction: sqrt of the larger eigenvalue of the 2×2 P
    tr, det = clean.cov_xx + clean.cov_yy, clean.cov_xx * clean.cov_yy - clean.cov_xy**2
    sigma = np.sqrt(tr / 2 + np.sqrt(np.maximum(tr**2 / 4 - det, 0)))
    assert np.all(shift < 3 * sigma), (
        f"{kind}: worst shift {shift.max():.3f} m vs 3σ {3 * sigma[np.argmax(shift)]:.3f}"
    )
    # and the plain filter is not robust to the same fault (the test can fail)
    if kind in ("plus_1000m", "range_50m_off"):
        plain = run_locator(ANCHORS, _stream(t, _fault(kind, t, d)), None, None, "uwb", CFG)
        ref = run_locator(ANCHORS, _stream(t, d), None, None, "uwb", CFG)
        assert np.hypot(plain.x_m - ref.x_m, plain.y_m - ref.y_m).max() > 3 * sigma.max()


def test_locate_on_csv_logs_defaults_to_the_robust_configuration(tmp_path):
    t, d = _log()
    write_anchors_csv(ANCHORS, tmp_path / "anchors.csv")
    write_stream_csv(_stream(t, _fault("plus_1000m", t, d)), tmp_path / "ranges.csv")
    logs = [
        "--ranges",
        str(tmp_path / "ranges.csv"),
        "--anchors",
        str(tmp_path / "anchors.csv"),
        "--tag-z",
        "1.5",
    ]
    assert main(["locate", *logs, "--out", str(tmp_path / "o")]) == 0
    assert json.loads((tmp_path / "o" / "locate.json").read_text())["config"] == "uwb+nlos"
    assert main(["locate", *logs, "--config", "uwb", "--out", str(tmp_path / "p")]) == 0  # plain by name
    assert json.loads((tmp_path / "p" / "locate.json").read_text())["config"] == "uwb"
