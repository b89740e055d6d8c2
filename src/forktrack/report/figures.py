"""The figures of a simulation and a campaign (paper Figs. 1, 9–14), from plain numpy data.

Each figure has a ``make_*_figure(...) -> Figure`` that builds it (for inspection and tests) and a
``plot_*(..., path, ...) -> list[Path]`` that builds and saves it as ``<path>.png`` and
``<path>.svg`` via :func:`save_figure`. Figures are :class:`matplotlib.figure.Figure` objects made
directly (no pyplot, no global rcParams change: the house style is applied with
``matplotlib.rc_context`` while building and saving). Output is deterministic: the same input gives
the same bytes (fixed ``svg.hashsalt``, no date in the metadata).

Colours: the link classes use ``streams.LINK_CLASS_COLOURS`` (paper Fig. 1: green LOS, yellow
NLOS-soft, blue NLOS-hard, red out of range); truth is green and the paper's configurations keep
its colours (dark red UWB only, orange-yellow UWB+IMU, purple UWB+IMU+flow); other configurations
get further distinct colours in order of appearance (:func:`config_colours`).
"""

from __future__ import annotations

import functools
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from forktrack.report.floorplan import FloorPlan, draw_floorplan, extent
from forktrack.streams import LINK_CLASS_COLOURS

#: house style, applied only inside rc_context (never globally)
STYLE: dict[str, object] = {
    "font.size": 11,
    "axes.titlesize": 12,
    "axes.labelsize": 11,
    "legend.fontsize": 10,
    "xtick.labelsize": 10,
    "ytick.labelsize": 10,
    "figure.titlesize": 14,
    "axes.grid": False,
    "svg.hashsalt": "forktrack",
    "svg.fonttype": "path",
    "path.simplify": True,
}
DPI = 150
TRUTH_COLOUR = "#2ca02c"
PAPER_CONFIG_COLOURS = {"uwb": "#8b0000", "uwb+imu": "#f0a30a", "uwb+imu+flow": "#7b2cbf"}
EXTRA_COLOURS = ("#1f77b4", "#17becf", "#e377c2", "#8c564b", "#7f7f7f", "#bcbd22", "#ff7f0e", "#000000")
LINK_CLASS_LABELS = ("LOS", "NLOS soft", "NLOS hard", "out of range")
_SHORT_LABELS = ("LOS", "soft", "hard", "out")


def _styled(make):
    @functools.wraps(make)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(STYLE):
            return make(*args, **kwargs)

    return wrapper


def config_colours(names: Sequence[str]) -> dict[str, str]:
    """Colour per configuration name: the paper's for uwb / uwb+imu / uwb+imu+flow, then
    :data:`EXTRA_COLOURS` in order (cycling) for the others."""
    out, k = {}, 0
    for name in names:
        if name in PAPER_CONFIG_COLOURS:
            out[name] = PAPER_CONFIG_COLOURS[name]
        else:
            out[name] = EXTRA_COLOURS[k % len(EXTRA_COLOURS)]
            k += 1
    return out


def save_figure(fig: Figure, path: str | os.PathLike, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write ``fig`` as ``<path>.<fmt>`` for each format, atomically, and return the paths.

    ``path`` is taken without suffix (a trailing ``.png`` / ``.svg`` is stripped); parent
    directories are created. Each file is written to a temporary name in the same directory and
    moved into place with ``os.replace``, so a reader never sees a half-written figure.
    """
    base = Path(path)
    if base.suffix.lower() in (".png", ".svg"):
        base = base.with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    written = []
    with matplotlib.rc_context(STYLE):
        for fmt in formats:
            target = base.parent / f"{base.name}.{fmt}"
            tmp = base.parent / f".{base.name}.{fmt}.{uuid.uuid4().hex}.tmp"
            metadata = {"Date": None} if fmt in ("svg", "pdf") else {"Software": None}
            try:
                with open(tmp, "xb") as fh:
                    fig.savefig(fh, format=fmt, dpi=DPI, metadata=metadata)
                os.replace(tmp, target)
            finally:
                tmp.unlink(missing_ok=True)
            written.append(target)
    return written


# ---- scene (paper Fig. 1): anchor link states along the route ----------------------------------


def link_class_fractions(link_class: np.ndarray) -> np.ndarray:
    """(M, 4) fraction of UWB cycles each anchor spends in each link class (rows sum to 1; cycles
    are evenly spaced in time, so these are time fractions)."""
    lc = np.asarray(link_class)
    counts = np.stack([(lc == k).sum(axis=0) for k in range(4)], axis=1)
    return counts / max(lc.shape[0], 1)


def _class_runs(xy: np.ndarray, cls: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """Split the cycle polyline into runs of equal class; each run also takes the next point so
    the coloured route has no gaps (segment i → i+1 gets the class of cycle i)."""
    if xy.shape[0] < 2:
        return []
    change = np.flatnonzero(cls[1:-1] != cls[:-2]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [xy.shape[0] - 1]])
    return [(int(cls[s]), xy[s : e + 1]) for s, e in zip(starts, ends, strict=True)]


def _grid(m: int) -> tuple[int, int]:
    """(rows, cols) of the small multiples: one row up to 3 anchors, then a near-square grid."""
    ncols = m if m <= 3 else math.ceil(math.sqrt(m))
    return math.ceil(m / ncols), ncols


@_styled
def make_scene_figure(
    floor: FloorPlan | None,
    truth_xy: np.ndarray,
    cycle_xy: np.ndarray,
    link_class: np.ndarray,
    anchor_xy: np.ndarray,
    title: str = "",
    *,
    anchor_ids: Sequence[str | int] | None = None,
) -> Figure:
    """One panel per anchor: the route coloured by that anchor's link class at each UWB cycle.

    ``truth_xy`` (K, 2) is the route [m] (thin grey underlay), ``cycle_xy`` (N, 2) the tag at the
    UWB cycles, ``link_class`` (N, M) the class codes 0..3 of the M anchors at ``anchor_xy``
    (M, 2). Anchor names come from ``anchor_ids``, else from ``floor.anchors`` when it lists M
    anchors (same order), else 1..M. Each panel's title gives the fraction of cycles per class.
    """
    cycle_xy = np.asarray(cycle_xy, dtype=float).reshape(-1, 2)
    anchor_xy = np.asarray(anchor_xy, dtype=float).reshape(-1, 2)
    lc = np.asarray(link_class).reshape(cycle_xy.shape[0], anchor_xy.shape[0])
    if lc.size and (lc.min() < 0 or lc.max() > 3):
        raise ValueError("link_class codes must be 0..3 (streams.LinkClass)")
    m = anchor_xy.shape[0]
    if anchor_ids is None:
        anchor_ids = [a[0] for a in floor.anchors] if floor is not None and len(floor.anchors) == m else None
    ids = list(anchor_ids) if anchor_ids is not None else list(range(1, m + 1))
    xmin, xmax, ymin, ymax = extent(floor, truth_xy, cycle_xy, anchor_xy)
    nrows, ncols = _grid(max(m, 1))
    panel_w = 4.2
    panel_h = min(max((panel_w - 0.5) * (ymax - ymin) / (xmax - xmin), 2.0), 6.0) + 0.75
    fig = Figure(figsize=(panel_w * ncols + 0.4, panel_h * nrows + 0.9), dpi=DPI, layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=True, sharey=True, squeeze=False)
    frac = link_class_fractions(lc)
    truth = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
    for j, ax in enumerate(axes.flat):
        if j >= m:
            ax.set_visible(False)
            continue
        draw_floorplan(ax, floor, anchor_labels=False, anchor_size=25.0, muted=True)
        ax.plot(truth[:, 0], truth[:, 1], color="#b0b0b0", lw=0.8, zorder=3)
        runs = _class_runs(cycle_xy, lc[:, j])
        if runs:
            ax.add_collection(
                LineCollection(
                    [p for _, p in runs], colors=[LINK_CLASS_COLOURS[k] for k, _ in runs],
                    linewidths=3.0, capstyle="round", joinstyle="round", zorder=4,
                )
            )  # fmt: skip
        ax.scatter(
            [anchor_xy[j, 0]], [anchor_xy[j, 1]], s=170, marker="*", c="black", edgecolors="white",
            linewidths=0.8, zorder=8,
        )  # fmt: skip
        shares = "  ".join(f"{_SHORT_LABELS[k]} {100 * frac[j, k]:.0f}%" for k in range(4))
        ax.set_title(f"anchor {ids[j]}\n{shares}", fontsize=10)
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
        if j + ncols < m:
            ax.set_xlabel("")
            ax.tick_params(labelbottom=False)
        else:
            ax.tick_params(labelbottom=True)
        if j % ncols > 0:
            ax.set_ylabel("")
    handles = [
        Line2D([], [], color=LINK_CLASS_COLOURS[k], lw=4, label=LINK_CLASS_LABELS[k]) for k in range(4)
    ]
    handles.append(Line2D([], [], ls="", marker="*", ms=12, color="black", mec="white", label="this anchor"))
    fig.legend(handles=handles, loc="outside lower center", ncols=5, frameon=False)
    if title:
        fig.suptitle(title)
    return fig


def plot_scene(floor, truth_xy, cycle_xy, link_class, anchor_xy, path, title="", **kw) -> list[Path]:
    """:func:`make_scene_figure` saved as ``path.png`` / ``path.svg``."""
    return save_figure(make_scene_figure(floor, truth_xy, cycle_xy, link_class, anchor_xy, title, **kw), path)


# ---- trajectories (paper Figs. 9, 12) ----------------------------------------------------------


@_styled
def make_trajectories_figure(
    floor: FloorPlan | None, truth_xy: np.ndarray, estimates: Mapping[str, np.ndarray], title: str = ""
) -> Figure:
    """Each configuration's estimated track [m] over the floor plan, truth (green) on top.

    Legend order: anchors, configurations in the order given, truth, start / end markers."""
    truth = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
    est = {k: np.asarray(v, dtype=float).reshape(-1, 2) for k, v in estimates.items()}
    xmin, xmax, ymin, ymax = extent(floor, truth, *est.values())
    width = 8.0
    height = min(max((width - 0.8) * (ymax - ymin) / (xmax - xmin), 3.0), 9.0) + 1.3
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    draw_floorplan(ax, floor)
    colours = config_colours(list(est))
    for name, xy in est.items():
        ax.plot(xy[:, 0], xy[:, 1], color=colours[name], lw=1.4, alpha=0.9, zorder=4, label=name)
    # truth on top, narrower: visible even where an estimate lies on it
    ax.plot(truth[:, 0], truth[:, 1], color=TRUTH_COLOUR, lw=1.6, zorder=5, label="truth")
    if truth.shape[0]:
        ax.plot(*truth[0], ls="", marker="o", ms=8, mfc="white", mec="black", zorder=9, label="start")
        ax.plot(*truth[-1], ls="", marker="s", ms=7, mfc="black", mec="black", zorder=9, label="end")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    fig.legend(loc="outside lower center", ncols=min(len(est) + 4, 5), frameon=False)
    if title:
        ax.set_title(title)
    return fig


def plot_trajectories(floor, truth_xy, estimates, path, title="") -> list[Path]:
    """:func:`make_trajectories_figure` saved as ``path.png`` / ``path.svg``."""
    return save_figure(make_trajectories_figure(floor, truth_xy, estimates, title), path)


# ---- MAE bars (paper Figs. 10, 13) -------------------------------------------------------------


@_styled
def make_mae_bars_figure(
    configs: Sequence[str], mae: Sequence[float], ci: Sequence[tuple[float, float]], title: str = ""
) -> Figure:
    """Bars of the MAE [m] per configuration with the 95 % CI as error bars, value on each bar.

    Error-bar arms are max(0, mae − lo) and max(0, hi − mae): the pooled MAE can sit slightly
    outside a run-level interval when runs differ in length (see ``metrics.summarize``). A NaN
    bound draws no arm.
    """
    configs = list(configs)
    mae_a = np.asarray(mae, dtype=float)
    ci_a = np.asarray(ci, dtype=float).reshape(-1, 2)
    if not (len(configs) == mae_a.shape[0] == ci_a.shape[0]):
        raise ValueError("configs, mae and ci must have one entry per configuration")
    yerr = np.nan_to_num(np.clip(np.stack([mae_a - ci_a[:, 0], ci_a[:, 1] - mae_a]), 0.0, None))
    fig = Figure(figsize=(max(4.5, 1.6 * len(configs) + 2.0), 4.8), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    colours = config_colours(configs)
    x = np.arange(len(configs))
    ax.bar(
        x, mae_a, width=0.6, color=[colours[c] for c in configs], edgecolor="black", linewidth=0.6, zorder=2
    )
    ax.errorbar(x, mae_a, yerr=yerr, fmt="none", ecolor="black", elinewidth=1.3, capsize=7, zorder=3)
    top = float(np.nanmax(mae_a + yerr[1])) if len(configs) else 1.0
    for xi, m, up in zip(x, mae_a, yerr[1], strict=True):
        ax.annotate(
            f"{m:.3f} m", (xi, m + up), xytext=(0, 4), textcoords="offset points", ha="center", va="bottom",
            fontsize=10,
        )  # fmt: skip
    ax.set_xticks(x, configs)
    ax.set_xlabel("configuration")
    ax.set_ylabel("MAE [m] (95% CI)")
    ax.set_ylim(0.0, top * 1.18 if top > 0 else 1.0)
    ax.grid(axis="y", color="#dddddd", zorder=0)
    ax.set_axisbelow(True)
    if title:
        ax.set_title(title)
    return fig


def plot_mae_bars(configs, mae, ci, path, title="") -> list[Path]:
    """:func:`make_mae_bars_figure` saved as ``path.png`` / ``path.svg``."""
    return save_figure(make_mae_bars_figure(configs, mae, ci, title), path)


# ---- ECDF (paper Figs. 11, 14) -----------------------------------------------------------------

#: at most this many points per ECDF curve are drawn (invisible at 150 dpi, keeps SVGs small)
ECDF_MAX_POINTS = 4000


def _ecdf_curve(errors: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    e = np.sort(np.asarray(errors, dtype=float).ravel())
    e = e[np.isfinite(e)]
    n = e.shape[0]
    if n == 0:
        return np.zeros(0), np.zeros(0)
    if n <= max_points:  # exact steps: (x_i, (i−1)/n) → (x_i, i/n)
        return np.repeat(e, 2), np.column_stack([np.arange(n), np.arange(1, n + 1)]).ravel() / n
    idx = np.unique(np.round(np.linspace(0, n - 1, max_points)).astype(int))
    return e[idx], (idx + 1) / n


@_styled
def make_ecdf_figure(
    errors: Mapping[str, np.ndarray], title: str = "", *, x_max_m: float | None = None
) -> Figure:
    """ECDF F(e) = #{e_j ≤ e}/n of the pooled position errors [m] of each configuration.

    The x axis runs from 0 to the largest error (+3 %) or to ``x_max_m`` when given (to zoom past
    a long tail; the curves are cut, not rescaled). Each curve stays at 1 to the right edge.
    """
    fig = Figure(figsize=(7.0, 4.8), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    colours = config_colours(list(errors))
    curves = {name: _ecdf_curve(e, ECDF_MAX_POINTS) for name, e in errors.items()}
    top = max((float(x[-1]) for x, _ in curves.values() if x.shape[0]), default=0.0)
    right = x_max_m if x_max_m is not None else (top * 1.03 if top > 0 else 1.0)
    for name, (x, f) in curves.items():
        if x.shape[0]:
            n = int(np.count_nonzero(np.isfinite(np.asarray(errors[name], dtype=float))))
            xs, fs = np.r_[0.0, x, max(right, x[-1])], np.r_[0.0, f, 1.0]
            ax.plot(xs, fs, color=colours[name], lw=2.0, label=f"{name} (n={n})")
    ax.set_xlim(0.0, right)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("position error [m]")
    ax.set_ylabel("ECDF")
    ax.grid(color="#dddddd")
    ax.legend(loc="lower right")
    if title:
        ax.set_title(title)
    return fig


def plot_ecdf(errors, path, title="", **kw) -> list[Path]:
    """:func:`make_ecdf_figure` saved as ``path.png`` / ``path.svg``."""
    return save_figure(make_ecdf_figure(errors, title, **kw), path)
