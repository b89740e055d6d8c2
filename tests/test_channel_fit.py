"""`channel fit`: recovering known curves from synthetic data, determinism, profile round trip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("sklearn")
pytest.importorskip("optuna")

from forktrack.channel import get_profile, save_profile
from forktrack.channel.datasets import MeasurementTable
from forktrack.channel.fit import FitConfig, fit_profile
from forktrack.channel.mlp import regenerate_tables
from forktrack.errors import DataError

# the known channel: per class (offset a + b·d [m], σ c + e·d [m], RSS f + g·d [dBm], σ_RSS h [dB])
TRUE = {
    0: dict(a=0.10, b=0.02, c=0.03, e=0.006, f=-75.0, g=-1.0, h=1.0),
    1: dict(a=0.25, b=0.01, c=0.08, e=0.010, f=-80.0, g=-1.5, h=2.0),
}
DISTANCES = np.arange(1.0, 13.0)  # one static set-up per distance and repeat [m]


def synthetic(classes=(0, 1), per_group=60, repeats=2, seed=7) -> MeasurementTable:
    rng = np.random.default_rng(seed)
    cols = {k: [] for k in ("true_dist_m", "range_m", "rss_dbm", "fp_dbm", "link_class", "group", "source")}
    for c in classes:
        p = TRUE[c]
        for rep in range(repeats):
            for d in DISTANCES:
                n = per_group
                cols["true_dist_m"].append(np.full(n, d))
                cols["range_m"].append(
                    d + p["a"] + p["b"] * d + (p["c"] + p["e"] * d) * rng.standard_normal(n)
                )
                rss = p["f"] + p["g"] * d + p["h"] * rng.standard_normal(n)
                cols["rss_dbm"].append(rss)
                cols["fp_dbm"].append(rss - 3.0)
                cols["link_class"].append(np.full(n, c))
                cols["group"].append(np.full(n, f"syn:{c}:{rep}:{d:g}"))
                cols["source"].append(np.full(n, "synthetic"))
    return MeasurementTable(
        **{k: np.concatenate(v) for k, v in cols.items()}, provenance=({"source": "synthetic"},)
    )


CFG = FitConfig(seed=3, trials=3, folds=3, holdout=0.0, workers=1)


@pytest.fixture(scope="module")
def fitted():
    return fit_profile(synthetic(), CFG, name="syn")


def test_fit_recovers_known_curves(fitted):
    d = np.linspace(2.0, 11.0, 10)
    for c, p in TRUE.items():
        _, sig, rss, rss_sig = fitted.curves(c, d + p["a"] + p["b"] * d)  # at L', as the sensor
        np.testing.assert_allclose(fitted.lookup("offset_m", c, d), p["a"] + p["b"] * d, atol=0.02)
        np.testing.assert_allclose(sig, p["c"] + p["e"] * d, rtol=0.25)
        np.testing.assert_allclose(rss, p["f"] + p["g"] * d, atol=0.6)
        np.testing.assert_allclose(rss_sig, p["h"], rtol=0.25)
        assert fitted.extras["classes"][("los", "nlos_soft")[c]]["fp_power_offset_db"] == pytest.approx(
            -3.0, abs=0.05
        )
    assert fitted.fp_power_offset_db is None  # the base class (gtec-2020) has no first-path curve
    cls = fitted.extras["classes"]["los"]
    for q in ("range", "rss"):
        assert cls[q]["cv_nll"] < cls[q]["baseline_cv_nll"]  # beats a constant Gaussian in grouped CV
    assert fitted.extras["classes"]["nlos_hard"]["from_base"] == "gtec-2020"
    ref = get_profile("gtec-2020")
    np.testing.assert_allclose(fitted.range_sigma_m[2, :100], ref.curves(2, fitted.grid_m[:100])[1])
    assert fitted.max_range_m == pytest.approx(12.0) and fitted.interpolation == "linear"


def test_fitted_profile_roundtrip_and_regenerates(fitted, tmp_path):
    path = tmp_path / "syn.yaml"
    save_profile(fitted, path)
    loaded = get_profile(str(path))
    assert loaded == fitted
    tabs = regenerate_tables(loaded)  # from the stored network weights, no sklearn involved
    for k, v in tabs.items():
        np.testing.assert_allclose(v[:2], getattr(loaded, k)[:2], rtol=1e-12, atol=1e-12)
    fit = loaded.extras["fit"]
    assert fit["config"]["seed"] == 3 and fit["data"][0]["source"] == "synthetic"


def test_fit_is_deterministic():
    t = synthetic(classes=(0,), per_group=30)
    cfg = FitConfig(seed=11, trials=2, folds=3, holdout=0.0)
    assert fit_profile(t, cfg, name="a") == fit_profile(t, cfg, name="a")


def test_fit_errors():
    t = synthetic(classes=(0,), per_group=30)
    with pytest.raises(DataError, match="nlos_soft: fewer than 20 measurements and no base"):
        fit_profile(t, FitConfig(trials=1, base=None), name="x")
    with pytest.raises(DataError, match="nlos_hard_offset"):
        fit_profile(t, FitConfig(trials=1, nlos_hard_offset="maybe"), name="x")


def test_fitted_profile_usable_in_a_scenario(fitted, tmp_path):
    from forktrack.scenario import load_scenario, scenario_path
    from forktrack.simulation import effective_profile

    prof = tmp_path / "syn.yaml"
    save_profile(fitted, prof)
    text = scenario_path("corridor").read_text() + f"sensors:\n  uwb:\n    profile: {prof}\n"
    (tmp_path / "scn.yaml").write_text(text)
    loaded = load_scenario(tmp_path / "scn.yaml", check_route=False)
    assert effective_profile(loaded.scenario) == fitted


@pytest.mark.slow
def test_fit_same_with_two_workers():
    t = synthetic(per_group=30)
    cfg = FitConfig(seed=5, trials=3, folds=3, holdout=0.0)
    assert fit_profile(t, cfg, name="w") == fit_profile(t, dataclasses.replace(cfg, workers=2), name="w")
