"""Channel profiles: GTEC table loading and quirks, lookups, offset model, file format, registry.

Expected numbers are read here from the shipped CSV copies with the csv module, independently of
forktrack.channel.gtec_tables.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import pickle
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import yaml

from forktrack.channel import (
    DEFAULT_PROFILE,
    ChannelProfile,
    apparent_distance,
    builtin_profile_names,
    get_profile,
    invert_offset,
    load_profile,
    load_rostoa_bias_tables,
    profile_to_dict,
    rostoa_bias,
    save_profile,
)
from forktrack.errors import ProfileError
from forktrack.streams import LinkClass

LOS, SOFT, HARD, OUT = (int(c) for c in LinkClass)
DATA = resources.files("forktrack") / "data" / "gtec-uwb-tables"
SUFFIX = {LOS: "LOS", SOFT: "NLOS_S", HARD: "NLOS_H"}


def csv_rows(name: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO((DATA / name).read_text(encoding="utf-8"))))


LUT20 = csv_rows("uwb_plugin_lut_2020-01-30_c9958e7.csv")
LUT19 = csv_rows("uwb_plugin_lut_2019-09-06_397d05c.csv")


def mm(row: dict[str, str], col: str) -> float:
    return float(row[col]) / 1000.0


@pytest.fixture(scope="module")
def p20() -> ChannelProfile:
    return get_profile("gtec-2020")


@pytest.fixture(scope="module")
def p19() -> ChannelProfile:
    return get_profile("gtec-2019")


# --- lookups ---------------------------------------------------------------------------------


def test_row_lookup_at_5_04_m_is_row_50(p20):
    row = LUT20[50]
    assert row["distance_m"] == "5.0"
    for c, s in SUFFIX.items():
        off, sig, mu, srss = p20.curves(c, 5.04)
        assert sig == mm(row, f"rangingStd_mm_{s}")
        assert mu == float(row[f"rssMean_dBm_{s}"])
        assert srss == float(row[f"rssStd_dB_{s}"])
        assert off == (0.0 if c == HARD else mm(row, f"rangingOffset_mm_{s}"))


def test_row_index_rounds_half_away_from_zero_like_cpp(p20):
    assert p20.row_index(np.array([0.0, 0.04, 0.05, 0.25, 0.45, 5.04, 5.06])).tolist() == [
        0,
        0,
        1,
        3,
        5,
        50,
        51,
    ]


def test_nearest_vs_linear(p20):
    lin = dataclasses.replace(p20, interpolation="linear")
    a, b = mm(LUT20[50], "rangingStd_mm_LOS"), mm(LUT20[51], "rangingStd_mm_LOS")
    assert p20.curves(LOS, 5.06)[1] == b
    assert lin.curves(LOS, 5.04)[1] == pytest.approx(0.6 * a + 0.4 * b, rel=1e-12)
    assert lin.curves(LOS, 5.0)[1] == pytest.approx(a, rel=1e-12)
    mu_a, mu_b = float(LUT20[50]["rssMean_dBm_NLOS_S"]), float(LUT20[51]["rssMean_dBm_NLOS_S"])
    assert lin.curves(SOFT, 5.075)[2] == pytest.approx(0.25 * mu_a + 0.75 * mu_b, rel=1e-12)


@pytest.mark.parametrize("interp", ["nearest", "linear"])
def test_clamping_beyond_grid_and_below_zero(p20, interp):
    p = dataclasses.replace(p20, interpolation=interp)
    last, first = LUT20[140], LUT20[0]
    for d in (14.0, 14.04, 20.0, 1e6, np.inf):
        assert p.curves(HARD, d)[1] == pytest.approx(mm(last, "rangingStd_mm_NLOS_H"), rel=1e-12)
        assert p.curves(LOS, d)[0] == pytest.approx(mm(last, "rangingOffset_mm_LOS"), rel=1e-12)
    for d in (-0.01, -5.0):
        assert p.curves(LOS, d)[2] == float(first["rssMean_dBm_LOS"])


def test_curves_broadcast_and_out_class_is_nan(p20):
    cls = np.array([[LOS], [SOFT], [HARD], [OUT]])
    d = np.array([1.0, 5.04, 9.96, 30.0])
    out = p20.curves(cls, d)
    assert all(a.shape == (4, 4) for a in out)
    assert np.all(np.isnan(out[0][3])) and np.all(np.isfinite(out[1][:3]))
    assert out[1][2, 1] == mm(LUT20[50], "rangingStd_mm_NLOS_H")
    assert out[2][1, 2] == float(LUT20[100]["rssMean_dBm_NLOS_S"])
    assert np.isnan(p20.curves(LOS, np.nan)[0])
    with pytest.raises(ValueError):
        p20.curves(np.array([4]), 1.0)


def test_builtin_profile_metadata(p20, p19):
    assert DEFAULT_PROFILE == "gtec-2020" and builtin_profile_names() == ("gtec-2020", "gtec-2019")
    assert (p20.n_rows, p20.step_m, p20.min_power_dbm, p20.max_range_m) == (141, 0.1, -94.5, 14.0)
    assert (p19.n_rows, p19.min_power_dbm, p19.max_range_m) == (151, None, 15.0)
    assert p20.interpolation == p19.interpolation == "nearest"
    assert np.all(p19.offset_m == 0) and np.all(p20.offset_m[HARD] == 0)
    assert p19.range_sigma_m[SOFT, 150] == mm(LUT19[150], "rangingStd_mm_NLOS_S")
    assert get_profile("gtec-2020") is get_profile("gtec-2020")
    assert not p20.offset_m.flags.writeable


# --- quirks ----------------------------------------------------------------------------------


def test_quirk_negative_nlos_hard_sigma_clamped_to_first_positive(p20):
    raw = np.array([mm(r, "rangingStd_mm_NLOS_H") for r in LUT20])
    bad = raw <= 0
    assert bad[:33].all() and not bad[33:].any()  # d ≤ 3.2 m
    assert raw[33] == pytest.approx(0.033958)
    assert np.all(p20.range_sigma_m[HARD, :33] == raw[33])
    assert np.array_equal(p20.range_sigma_m[HARD, 33:], raw[33:])
    assert p20.curves(HARD, 1.0)[1] == pytest.approx(0.033958)
    assert np.all(p20.range_sigma_m >= 0) and any("NLOS_H" in n and "clamped" in n for n in p20.notes)


def test_quirk_2020_extrapolated_start_kept_and_span_recorded(p20):
    for i in range(32):
        assert p20.offset_m[LOS, i] == mm(LUT20[i], "rangingOffset_mm_LOS")
        assert p20.rss_mean_dbm[LOS, i] == float(LUT20[i]["rssMean_dBm_LOS"])
    ramp = np.diff(p20.offset_m[[LOS, SOFT], :32], axis=1)
    assert np.allclose(ramp, 0.001, atol=1e-9)
    assert tuple(p20.extras["valid_span_m"]) == (4.0, 12.0)
    assert any("extrapolation" in n for n in p20.notes)


def test_quirk_2019_rss_sigma_floored(p19):
    i = 104
    assert LUT19[i]["distance_m"] == "10.4" and float(LUT19[i]["rssStd_dB_NLOS_H"]) < 1e-3
    assert p19.curves(HARD, 10.4)[3] == 0.1
    assert p19.rss_sigma_db.min() == 0.1
    raw = np.array([float(r["rssStd_dB_NLOS_H"]) for r in LUT19])
    keep = raw >= 0.1
    assert np.array_equal(p19.rss_sigma_db[HARD, keep], raw[keep])
    assert any("floored" in n for n in p19.notes)


def test_quirk_apparent_distance_clamped_at_zero(p20):
    assert mm(LUT20[0], "rangingOffset_mm_LOS") < 0
    L = np.array([0.0, 0.05, 5.04])
    got = apparent_distance(p20, LOS, L)
    assert got[0] == 0.0 and got[1] == 0.0  # 0.05 − 0.086505 < 0
    assert got[2] == 5.04 + mm(LUT20[50], "rangingOffset_mm_LOS")
    assert apparent_distance(p20, HARD, 7.3) == 7.3
    assert apparent_distance(p20, SOFT, 0.0) == mm(LUT20[0], "rangingOffset_mm_NLOS_S")


@pytest.mark.parametrize("interp", ["nearest", "linear"])
def test_invert_offset_on_measured_span(p20, interp):
    p = dataclasses.replace(p20, interpolation=interp)
    L = np.linspace(4.0, 12.0, 2001)
    for c in (LOS, SOFT):
        r = apparent_distance(p, c, L)
        closest = invert_offset(p, c, r, mode="closest")
        # an exact solution of L + offset(L) = r, but the table's g is not monotone: not always L
        assert np.allclose(apparent_distance(p, c, closest), r, atol=1e-9)
        assert np.max(np.abs(closest - L)) < 0.45
        mean = invert_offset(p, c, r)
        assert np.max(np.abs(mean - L)) < 0.3 and np.mean(np.abs(mean - L)) < 0.05
        assert np.mean(np.abs(mean - L) < 1e-9) > 0.35  # exact wherever the solution is unique
    assert np.array_equal(invert_offset(p, HARD, L), L)


@pytest.mark.parametrize("interp", ["nearest", "linear"])
def test_invert_offset_exact_for_monotone_offset(p20, interp):
    grid = p20.grid_m
    # g(L) = L + offset(L) is monotone for "nearest" only if the offset never decreases row to row
    smooth = np.vstack([0.03 * np.sqrt(grid) - 0.05, 0.2 + 0.01 * grid, np.zeros_like(grid)])
    p = dataclasses.replace(p20, offset_m=smooth, interpolation=interp)
    L = np.linspace(0.5, 13.5, 999)
    for c in (LOS, SOFT, HARD):
        assert np.allclose(invert_offset(p, c, apparent_distance(p, c, L)), L, atol=1e-9)


def _brute_inverse(p, c, r, mode):
    """invert_offset by its definition, one range at a time over every linear piece of
    g(L) = L + offset_c(L) (nearest: row i on [(i − ½)h, (i + ½)h]; linear: between nodes, slope 1
    past the last), clamped at 0."""
    off, h = p.offset_m[c], p.step_m
    if p.interpolation == "nearest":
        n = off.shape[0]
        a = np.maximum((np.arange(n) - 0.5) * h, 0.0)
        b = np.append((np.arange(n - 1) + 0.5) * h, 1e3)
        ga, gb = a + off, b + off
    else:
        a, b = p.grid_m, np.append(p.grid_m[1:], 1e3)
        ga, gb = a + off, np.append(p.grid_m[1:] + off[1:], 1e3 + off[-1])
    out = []
    for ri in np.maximum(r, 0.0):
        sols, weights = [], []
        for k in range(a.shape[0]):
            if ri <= 0 and ga[k] <= 0:
                sols.append(a[k])
                weights.append(0.0)
            elif gb[k] != ga[k] and 0 <= (ri - ga[k]) / (gb[k] - ga[k]) <= 1:
                sols.append(a[k] + (ri - ga[k]) / (gb[k] - ga[k]) * (b[k] - a[k]))
                weights.append((b[k] - a[k]) / abs(gb[k] - ga[k]))
        if not sols:  # the piece end whose clamped g is nearest
            ends, g = np.concatenate([a, b]), np.maximum(np.concatenate([ga, gb]), 0.0)
            out.append(ends[np.argmin(np.abs(g - ri))])
        elif mode == "mean" and ri > 0 and sum(weights) > 0:
            out.append(np.dot(weights, sols) / sum(weights))
        else:
            out.append(sols[int(np.argmin(np.abs(np.array(sols) - ri)))])
    return np.array(out)


@pytest.mark.parametrize("interp", ["nearest", "linear"])
@pytest.mark.parametrize("mode", ["mean", "closest"])
def test_invert_offset_equals_its_definition(p20, interp, mode):
    p = dataclasses.replace(p20, interpolation=interp)
    rng = np.random.default_rng(4)
    r = np.concatenate([rng.uniform(-0.5, 16.0, 300), [0.0, 1e-9, 0.05, 0.2, 0.23, 13.95, 14.05]])
    for c in (LOS, SOFT, HARD):
        got = invert_offset(p, c, r, mode=mode)
        assert np.allclose(got, _brute_inverse(p, c, r, mode), rtol=0, atol=1e-12)


def test_invert_offset_edges(p20):
    got = invert_offset(p20, np.array([LOS, SOFT, HARD, OUT, LOS]), np.array([0.0, 0.1, 0.0, 5.0, np.nan]))
    assert got[:3].tolist() == [0.0, 0.0, 0.0] and np.isnan(got[3]) and np.isnan(got[4])
    far = invert_offset(p20, LOS, 20.0)  # beyond the grid the offset plateau holds
    assert far == pytest.approx(20.0 - mm(LUT20[140], "rangingOffset_mm_LOS"))
    assert invert_offset(p20, LOS, np.ones((2, 3)) * 7.0).shape == (2, 3)
    with pytest.raises(ValueError):
        invert_offset(p20, LOS, 1.0, mode="median")


# --- rostoa bias tables ----------------------------------------------------------------------


def test_rostoa_tables_and_hand_picked_cell():
    t = load_rostoa_bias_tables()
    for a in (t.bias_los, t.error_los, t.bias_nlos_fp, t.error_nlos_fp):
        assert a.shape == (57, 80)
    text = (DATA / "rostoa_bias_tables" / "tableBiasLOS.csv").read_text(encoding="utf-8")
    raw = [row for row in csv.reader(io.StringIO(text)) if row]
    # rx −100.2 dBm → row ⌊4.8/0.5⌋ = 9; range 3.7 m = 3700 mm → column ⌊3700/500⌋ = 7
    assert rostoa_bias(t.bias_los, -100.2, 3.7) == float(raw[9][7])
    assert rostoa_bias(t.bias_los, -120.0, -1.0) == float(raw[0][0])
    assert rostoa_bias(t.bias_los, -60.0, 50.0) == float(raw[56][79])
    nlos = [r for r in csv.reader(io.StringIO((DATA / "rostoa_bias_tables/tableBiasNLOSFP.csv").read_text()))]
    got = rostoa_bias(t.bias_nlos_fp, np.array([-77.0, -104.9]), np.array([[0.49], [39.5]]))
    assert got.shape == (2, 2) and got[1, 0] == float(nlos[56][79]) and got[0, 1] == float(nlos[0][0])


# --- file format -----------------------------------------------------------------------------


def test_round_trip_exact(p20, p19, tmp_path):
    n = p20.n_rows
    fancy = dataclasses.replace(
        p20,
        name="fitted",
        interpolation="linear",
        fp_power_offset_db=np.linspace(-3.0, -0.1, 3 * n).reshape(3, n) / 3.0,
        extras={"cv": {"rmse_m": [0.1, 1 / 3], "folds": 5}, "weights": np.eye(2), "ok": True, "x": None},
    )
    for prof in (p20, p19, fancy):
        f = tmp_path / f"{prof.name}.yaml"
        save_profile(prof, f)
        back = load_profile(f)
        assert back == prof and hash(back) == hash(prof)
        for k in ("grid_m", "offset_m", "range_sigma_m", "rss_mean_dbm", "rss_sigma_db"):
            assert np.array_equal(getattr(back, k), getattr(prof, k))
        assert back.notes == prof.notes and back.extras == prof.extras
        assert get_profile(str(f)) == prof
    assert np.array_equal(load_profile(tmp_path / "fitted.yaml").fp_power_offset_db, fancy.fp_power_offset_db)
    doc = yaml.safe_load((tmp_path / "gtec-2020.yaml").read_text())
    assert doc["format"] == "forktrack-channel-profile" and doc["version"] == 1
    assert doc["grid"] == {"start_m": 0.0, "step_m": 0.1, "count": 141}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fitted.yaml", "gtec-2019.yaml", "gtec-2020.yaml"]
    assert pickle.loads(pickle.dumps(fancy)) == fancy


def _doc(p: ChannelProfile) -> dict:
    return yaml.safe_load(yaml.safe_dump(profile_to_dict(p)))  # plain lists/dicts


def _set(path: str, value):
    def edit(doc):
        *head, last = path.split(".")
        node = doc
        for k in head:
            node = node[k]
        if value is KeyError:
            del node[last]
        else:
            node[last] = value(node[last]) if callable(value) else value

    return edit


BROKEN = [
    ("format", _set("format", "something-else")),
    ("version", _set("version", 2)),
    ("grid", _set("grid", KeyError)),
    ("classes", _set("classes", KeyError)),
    ("classes.los.rss_sigma_db", _set("classes.los.rss_sigma_db", KeyError)),
    (None, _set("colour", "red")),  # unknown top-level key: message names it
    ("classes.nlos_soft", _set("classes.nlos_soft.offset_mm", [0.0])),
    ("classes.los.offset_m", _set("classes.los.offset_m", lambda v: v[:-1])),
    ("classes.nlos_hard.rss_mean_dbm", _set("classes.nlos_hard.rss_mean_dbm", lambda v: [*v[:-1], "x"])),
    ("classes.los.range_sigma_m", _set("classes.los.range_sigma_m", lambda v: [-0.012192, *v[1:]])),
    (
        "classes.nlos_soft.rss_sigma_db",
        _set("classes.nlos_soft.rss_sigma_db", lambda v: [float("nan"), *v[1:]]),
    ),
    ("classes.nlos_soft.fp_power_offset_db", _set("classes.los.fp_power_offset_db", [0.0] * 141)),
    ("interpolation", _set("interpolation", "cubic")),
    ("grid.step_m", _set("grid.step_m", 0)),
    ("grid.count", _set("grid.count", 140.5)),
    ("max_range_m", _set("max_range_m", "far")),
    ("notes", _set("notes", "one string")),
]


@pytest.mark.parametrize(("field", "edit"), BROKEN, ids=[f or "unknown-key" for f, _ in BROKEN])
def test_broken_profile_files_name_the_field(p20, tmp_path, field, edit):
    doc = _doc(p20)
    edit(doc)
    f = tmp_path / "broken.yaml"
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(ProfileError) as ei:
        load_profile(f)
    err = ei.value
    assert err.file == str(f)
    if field is None:
        assert "colour" in str(err)
    else:
        assert err.field == field and field in str(err)


@pytest.mark.parametrize(
    ("text", "reason"),
    [("a: [1, 2\n", "not valid YAML"), ("- 1\n- 2\n", "must be a mapping"), ("", "mapping")],
)
def test_broken_yaml(tmp_path, text, reason):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(ProfileError, match=reason):
        load_profile(f)


def test_unreadable_file(tmp_path):
    with pytest.raises(ProfileError, match="cannot read"):
        load_profile(tmp_path / "missing.yaml")
    with pytest.raises(ProfileError, match="cannot read"):
        load_profile(tmp_path)  # a directory


def test_constructor_validation(p20):
    bad_sigma = p20.range_sigma_m.copy()
    bad_sigma[1, 7] = -1e-3
    cases = {
        "range_sigma_m": {"range_sigma_m": bad_sigma},
        "offset_m": {"offset_m": np.zeros((3, 5))},
        "rss_mean_dbm": {"rss_mean_dbm": np.full((3, 141), np.inf)},
    }
    for field, kw in cases.items():
        with pytest.raises(ProfileError) as ei:
            dataclasses.replace(p20, **kw)
        assert ei.value.field == field
    with pytest.raises(ProfileError, match="uniform"):
        dataclasses.replace(p20, grid_m=np.r_[0.0, 0.1, np.linspace(0.25, 14, 139)])
    with pytest.raises(ProfileError, match="start at 0"):
        dataclasses.replace(p20, grid_m=p20.grid_m + 0.1)


def test_get_profile_unknown_name():
    with pytest.raises(ProfileError) as ei:
        get_profile("gtec-2021")
    msg = str(ei.value)
    assert "gtec-2021" in msg and "gtec-2020" in msg and "gtec-2019" in msg


def test_shipped_data_has_licence():
    assert "MIT" in (DATA / "LICENSE").read_text(encoding="utf-8")
    assert Path(str(DATA / "README.md")).name == "README.md" and (DATA / "README.md").is_file()
