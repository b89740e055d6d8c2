"""Report figures: files written atomically as PNG + SVG, deterministic bytes, labelled axes."""

from __future__ import annotations

import subprocess
import sys

import matplotlib
import numpy as np
import pytest
from matplotlib.collections import LineCollection, PolyCollection

from forktrack.report import (
    FloorPlan,
    box_polygon,
    config_colours,
    link_class_fractions,
    make_ecdf_figure,
    make_mae_bars_figure,
    make_scene_figure,
    make_trajectories_figure,
    plot_ecdf,
    plot_mae_bars,
    plot_scene,
    plot_trajectories,
    save_figure,
    wall_polygon,
)
from forktrack.report.figures import _class_runs
from forktrack.streams import LINK_CLASS_COLOURS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def floor() -> FloorPlan:
    walls = [
        (0, 0, 12, 0, 0.3),
        (12, 0, 12, 8, 0.3),
        (12, 8, 0, 8, 0.3),
        (0, 8, 0, 0, 0.3),
        (6, 0, 6, 5, 0.2),
    ]
    boxes = [(3, 5, 2, 1, 0.0), (9, 3, 1, 2, 0.5)]
    return FloorPlan(walls, boxes, [(1, 0.5, 0.5), (2, 11.5, 0.5), (3, 11.5, 7.5), (4, 0.5, 7.5)])


@pytest.fixture
def route() -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, 400)
    return np.column_stack([6 + 4 * np.cos(t), 4 + 2.5 * np.sin(t)])


def _scene_args(floor, route):
    cycles = route[::10]
    d = np.linalg.norm(cycles[:, None, :] - floor.anchor_xy[None], axis=2)
    lc = np.digitize(d, [5.0, 7.0, 9.0])
    return floor, route, cycles, lc, floor.anchor_xy


# ---- floor plan geometry -----------------------------------------------------------------------


def test_wall_polygon_is_centred_on_segment():
    p = wall_polygon(0.0, 0.0, 4.0, 0.0, 0.2)
    np.testing.assert_allclose(p, [[0, -0.1], [4, -0.1], [4, 0.1], [0, 0.1]])


def test_box_polygon_rotated():
    p = box_polygon(1.0, 1.0, 2.0, 1.0, np.pi / 2)
    np.testing.assert_allclose(p, [[1.5, 0.0], [1.5, 2.0], [0.5, 2.0], [0.5, 0.0]], atol=1e-12)


def test_link_class_fractions_and_runs():
    lc = np.array([[0, 3], [0, 3], [1, 3], [2, 0]])
    np.testing.assert_allclose(link_class_fractions(lc), [[0.5, 0.25, 0.25, 0.0], [0.25, 0, 0, 0.75]])
    xy = np.arange(8.0).reshape(4, 2)
    runs = _class_runs(xy, lc[:, 0])  # segments 0→1 (0), 1→2 (0), 2→3 (1)
    assert [k for k, _ in runs] == [0, 1]
    np.testing.assert_array_equal(runs[0][1], xy[0:3])
    np.testing.assert_array_equal(runs[1][1], xy[2:4])


def test_config_colours_keep_paper_colours_and_distinct_extras():
    c = config_colours(["uwb", "uwb+imu", "uwb+imu+flow", "a", "b"])
    assert c["uwb"] == "#8b0000" and c["uwb+imu+flow"] == "#7b2cbf"
    assert len(set(c.values())) == 5


# ---- figure objects ----------------------------------------------------------------------------


def test_scene_figure_panels(floor, route):
    fig = make_scene_figure(*_scene_args(floor, route), "scene")
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 4
    for ax in axes:
        assert ax.get_aspect() == 1.0
        assert ax.get_title().startswith("anchor ")
        assert "LOS" in ax.get_title() and "%" in ax.get_title()
    assert axes[2].get_xlabel() == "x [m]" and axes[2].get_ylabel() == "y [m]"
    assert axes[0].get_xlabel() == ""  # inner panel of a 2 × 2 grid
    lines = [c for c in axes[0].collections if isinstance(c, LineCollection)]
    used = {matplotlib.colors.to_hex(c) for c in lines[0].get_colors()}
    assert used <= {matplotlib.colors.to_hex(c) for c in LINK_CLASS_COLOURS}
    assert any(isinstance(c, PolyCollection) for c in axes[0].collections)  # walls / boxes
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()][:4] == ["LOS", "NLOS soft", "NLOS hard", "out of range"]


def test_scene_rejects_bad_class_codes(floor, route):
    args = list(_scene_args(floor, route))
    args[3] = args[3] + 4
    with pytest.raises(ValueError, match=r"0\.\.3"):
        make_scene_figure(*args)


def test_trajectories_figure(floor, route):
    est = {"uwb": route + 0.3, "uwb+imu": route + 0.1, "uwb+imu+flow": route - 0.05, "mine": route * 1.01}
    fig = make_trajectories_figure(floor, route, est, "trajectories")
    ax = fig.axes[0]
    assert ax.get_aspect() == 1.0
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [m]", "y [m]")
    by_label = {ln.get_label(): ln for ln in ax.get_lines()}
    assert matplotlib.colors.to_hex(by_label["truth"].get_color()) == "#2ca02c"
    assert matplotlib.colors.to_hex(by_label["uwb"].get_color()) == "#8b0000"
    assert {"uwb+imu", "uwb+imu+flow", "mine", "start", "end"} <= set(by_label)
    legend_texts = {t.get_text() for t in fig.legends[0].get_texts()}
    assert {"truth", "uwb", "mine", "anchor"} <= legend_texts


def test_mae_bars_figure():
    fig = make_mae_bars_figure(["uwb", "uwb+imu"], [1.2, 0.8], [(1.0, 1.4), (0.75, 0.85)], "MAE")
    ax = fig.axes[0]
    assert ax.get_ylabel().startswith("MAE [m]")
    assert [t.get_text() for t in ax.get_xticklabels()] == ["uwb", "uwb+imu"]
    assert [p.get_height() for p in ax.patches] == pytest.approx([1.2, 0.8])
    texts = [t.get_text() for t in ax.texts]
    assert texts == ["1.200 m", "0.800 m"]
    assert ax.get_ylim()[1] > 1.4


def test_mae_bars_tolerate_mae_outside_ci_and_nan():
    make_mae_bars_figure(["a", "b"], [1.0, 0.5], [(1.1, 1.3), (np.nan, np.nan)])
    with pytest.raises(ValueError, match="one entry"):
        make_mae_bars_figure(["a"], [1.0, 2.0], [(0, 1)])


def test_ecdf_figure():
    errors = {"uwb": np.array([0.3, 0.1, 0.2]), "uwb+imu": np.linspace(0, 0.5, 10_000)}
    fig = make_ecdf_figure(errors, "ECDF")
    ax = fig.axes[0]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("position error [m]", "ECDF")
    uwb = ax.get_lines()[0]
    # exact steps for small n: 0 → (0.1: 0 → 1/3) → (0.2: 1/3 → 2/3) → (0.3: 2/3 → 1) → right edge
    np.testing.assert_allclose(uwb.get_xdata()[:7], [0, 0.1, 0.1, 0.2, 0.2, 0.3, 0.3])
    np.testing.assert_allclose(uwb.get_ydata(), [0, 0, 1 / 3, 1 / 3, 2 / 3, 2 / 3, 1, 1])
    big = ax.get_lines()[1]
    assert len(big.get_xdata()) <= 4002 and big.get_ydata()[-1] == 1.0
    assert ax.get_legend() is not None


# ---- files -------------------------------------------------------------------------------------


def test_plot_functions_write_png_and_svg(tmp_path, floor, route):
    written = []
    written += plot_scene(*_scene_args(floor, route), tmp_path / "scene", "scene")
    written += plot_trajectories(floor, route, {"uwb": route + 0.2}, tmp_path / "traj", "t")
    written += plot_mae_bars(["uwb"], [0.5], [(0.4, 0.6)], tmp_path / "mae", "m")
    written += plot_ecdf({"uwb": np.abs(np.sin(np.arange(50.0)))}, tmp_path / "sub" / "ecdf", "e")
    names = sorted(p.relative_to(tmp_path).as_posix() for p in written)
    assert names == sorted(f"{b}.{s}" for b in ("scene", "traj", "mae", "sub/ecdf") for s in ("png", "svg"))
    for p in written:
        data = p.read_bytes()
        if p.suffix == ".png":
            assert data.startswith(PNG_MAGIC) and len(data) > 1000
        else:
            assert data.lstrip().startswith(b"<?xml") and b"<svg" in data[:2000]
            assert b"<dc:date>" not in data
    # no temporary files left behind
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]


def test_save_strips_suffix_and_replaces_existing(tmp_path):
    fig = make_mae_bars_figure(["uwb"], [0.5], [(0.4, 0.6)])
    (tmp_path / "fig.png").write_bytes(b"old")
    out = save_figure(fig, tmp_path / "fig.png", formats=("png",))
    assert out == [tmp_path / "fig.png"]
    assert out[0].read_bytes().startswith(PNG_MAGIC)


def test_same_input_same_svg_bytes(tmp_path, floor, route):
    for name in ("a", "b"):
        plot_scene(*_scene_args(floor, route), tmp_path / f"scene_{name}", "scene")
        plot_trajectories(floor, route, {"uwb": route + 0.2}, tmp_path / f"traj_{name}")
        plot_mae_bars(["uwb", "x"], [0.5, 0.2], [(0.4, 0.6), (0.1, 0.3)], tmp_path / f"mae_{name}")
        plot_ecdf({"uwb": np.linspace(0, 1, 30)}, tmp_path / f"ecdf_{name}")
    for base in ("scene", "traj", "mae", "ecdf"):
        for suffix in ("svg", "png"):
            a = (tmp_path / f"{base}_a.{suffix}").read_bytes()
            b = (tmp_path / f"{base}_b.{suffix}").read_bytes()
            assert a == b, f"{base}.{suffix} differs between identical renders"


def test_no_global_rcparams_change(tmp_path):
    before = dict(matplotlib.rcParams)
    plot_mae_bars(["uwb"], [0.5], [(0.4, 0.6)], tmp_path / "mae")
    assert dict(matplotlib.rcParams) == before


def test_report_does_not_import_pyplot():
    code = "import sys, forktrack.report; print('matplotlib.pyplot' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
