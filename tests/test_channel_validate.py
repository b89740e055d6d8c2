"""`channel validate`: statistics against scipy, simulated rows, summary and figures."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from forktrack.channel import get_profile
from forktrack.channel.datasets import MeasurementTable, write_table
from forktrack.channel.validate import compare, ks_statistic, simulate_rows, validate_profile, wasserstein1
from forktrack.commands.channel import validate_to_dir
from forktrack.errors import DataError, ProfileError

A = np.array([0.3, -1.2, 2.5, 0.3, 0.9, 4.1, -0.7])
B = np.array([1.0, 0.3, 2.2, 3.3, -2.0, 0.5])


@pytest.mark.parametrize(("a", "b"), [(A, B), (B, A), (A, A + 0.25), (np.arange(5.0), np.arange(100.0) / 20)])
def test_ks_and_wasserstein_match_scipy(a, b):
    assert ks_statistic(a, b) == pytest.approx(stats.ks_2samp(a, b).statistic, abs=1e-15)
    assert wasserstein1(a, b) == pytest.approx(stats.wasserstein_distance(a, b), rel=1e-12)


def test_compare_fields_and_hand_values():
    r = compare(np.array([0.0, 1.0, np.nan]), np.array([1.0, 2.0]))
    assert r["ks"] == 0.5 and r["wasserstein"] == pytest.approx(1.0)  # a shift by 1 → W1 = 1
    assert r["n_measured"] == 2 and r["mean_measured"] == 0.5 and r["std_simulated"] == 0.5
    assert compare(np.array([np.nan]), B)["ks"] is None


def table(n_per=200, seed=0) -> MeasurementTable:
    rng = np.random.default_rng(seed)
    d = np.repeat([4.0, 5.0, 6.0, 7.0], n_per)
    c = np.tile(np.repeat([0, 1], n_per // 2), 4)
    return MeasurementTable(
        true_dist_m=d, range_m=d + 0.1 + 0.05 * rng.standard_normal(d.size),
        rss_dbm=-80.0 - d + rng.standard_normal(d.size), fp_dbm=np.full(d.size, np.nan),
        link_class=c, group=np.array([f"t:{x:g}" for x in d]), source=np.full(d.size, "t"),
    )  # fmt: skip


def test_simulate_rows_is_the_sensor_model():
    prof = get_profile("gtec-2020")
    t = table()
    r1, p1 = simulate_rows(prof, t, seed=5)
    r2, _ = simulate_rows(prof, t, seed=5)
    np.testing.assert_array_equal(r1, r2)  # seeded
    ok = np.isfinite(r1)
    off = prof.lookup("offset_m", t.link_class, t.true_dist_m)
    d_app = np.maximum(t.true_dist_m + off, 0)[ok]
    z = (r1[ok] - d_app) / prof.lookup("range_sigma_m", t.link_class[ok], d_app)
    assert abs(np.mean(z)) < 0.15 and abs(np.std(z) - 1) < 0.1
    assert np.all(p1[ok] >= prof.min_power_dbm)


def test_validate_summary_and_figures(tmp_path):
    t = table()
    write_table(t, tmp_path / "m.csv")
    s = validate_to_dir("gtec-2020", [tmp_path / "m.csv"], tmp_path / "out", seed=1, bin_m=1.0)
    doc = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert doc["split"] == "all" and set(doc["classes"]) == {"los", "nlos_soft"}
    los = doc["classes"]["los"]
    assert [b["lo_m"] for b in los["bins"]] == [4.0, 5.0, 6.0, 7.0]
    assert los["bins"][0]["n_measured"] == 100
    assert los["bins"][0]["range_m_mean_measured"] == pytest.approx(4.1, abs=0.02)
    sim = validate_profile(get_profile("gtec-2020"), t, seed=1)["classes"]["los"]["range_error_m"]
    assert sim["ks"] == los["range_error_m"]["ks"]  # the same draws
    for f in s["figures"]:
        assert (tmp_path / "out" / f).stat().st_size > 1000
    with pytest.raises(ProfileError, match="lists no held-out groups"):
        validate_to_dir("gtec-2020", [tmp_path / "m.csv"], tmp_path / "o2", split="holdout")
    with pytest.raises(DataError, match="--split"):
        validate_to_dir("gtec-2020", [tmp_path / "m.csv"], tmp_path / "o2", split="some")
