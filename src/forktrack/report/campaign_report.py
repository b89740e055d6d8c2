"""A campaign's outputs: ``summary.json`` (stable keys), ``runs.csv``, figures and ``report.md``.

``summary.json``::

    {"kind": "forktrack-campaign",
     "scenarios": {NAME: {"runs": N, "locator": {...effective locator configuration...},
                          "link_time_fraction": {"los", "nlos_soft", "nlos_hard", "out"},
                          "configs": {CONFIG: {"mae_m", "mae_ci95_m": [lo, hi], "rmse_m", "p50_m",
                                               "p95_m", "max_m", "heading_mae_rad", "samples",
                                               "coverage", ...}}}},
     "seed": S, "configs": [...], "evaluation": "...", "evaluation_rule": "uwb-updates",
     "versions": {...}}

Errors follow :func:`forktrack.evaluation.score` (rule ``uwb-updates``); ``coverage`` is the pooled
fraction of truth stamps in the range logs' spans that lie inside the estimates' spans.

``heading_mae_rad`` is null for configurations that cannot observe the heading (UWB only).
Every file is written atomically and ``summary.json`` last, so its presence marks a complete
campaign; an interrupted campaign leaves no summary.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np

from .. import __version__
from ..campaign import SIMULATED_RULE
from ..io.atomic import atomic_write_text
from ..locator_config import config_dict, locator_config_for
from .figures import plot_ecdf, plot_mae_bars, plot_trajectories
from .floorplan import floorplan_of

EVALUATION = (
    "position error at every UWB cycle after initialisation (the estimate right after the UWB "
    "update) against truth interpolated there; mae_m pooled over all samples of all runs; "
    "mae_ci95_m Student-t 95% interval of the per-run MAEs; rmse_m from pooled squared errors"
)
SUMMARY_KEYS = ("mae_m", "mae_ci95_m", "rmse_m", "p50_m", "p95_m", "max_m", "heading_mae_rad", "samples",
                "coverage")  # fmt: skip
#: the ``kind`` key of summary.json (what ``forktrack compare`` recognises)
SUMMARY_KIND = "forktrack-campaign"
RUN_COLUMNS = ("scenario", "run", "config", "mae_m", "rmse_m", "p50_m", "p95_m", "max_m", "samples",
               "heading_mae_rad")  # fmt: skip


def versions() -> dict[str, str]:
    import numba
    import scipy

    return {
        "forktrack": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
    }


def summary_dict(result) -> dict:
    """The JSON-ready summary of a :class:`forktrack.campaign.CampaignResult`."""
    scenarios = {}
    for name, sr in result.scenarios.items():
        configs = {}
        for c in result.configs:
            s = sr.config_summary(c)
            configs[c] = {k: s[k] for k in SUMMARY_KEYS}
            screening = sr.screening_summary(c)
            if screening is not None:
                configs[c]["screening"] = screening
        scenarios[name] = {
            "runs": len(sr.runs),
            "locator": config_dict(locator_config_for(sr.loaded.scenario)),
            "link_time_fraction": sr.link_time_fraction(),
            "configs": configs,
        }
    return {
        "kind": SUMMARY_KIND,
        "scenarios": scenarios,
        "seed": result.seed,
        "configs": list(result.configs),
        "range_bias_correction": result.bias_correction,
        "evaluation": EVALUATION,
        "evaluation_rule": SIMULATED_RULE,
        "versions": versions(),
    }


def runs_csv_text(result) -> str:
    lines = [",".join(RUN_COLUMNS)]
    for name, sr in result.scenarios.items():
        for r in sr.runs:
            for c in result.configs:
                cr = r.configs[c]
                m = cr.metrics
                h = "" if cr.heading_errors_rad is None else f"{float(np.mean(cr.heading_errors_rad)):.6f}"
                lines.append(
                    f"{name},{r.run},{c},{m.mae_m:.6f},{m.rmse_m:.6f},{m.p50_m:.6f},{m.p95_m:.6f},"
                    f"{m.max_m:.6f},{m.n},{h}"
                )
    return "\n".join(lines) + "\n"


def write_figures(result, out: Path) -> list[Path]:
    """Per scenario: trajectories of run 0 (Figs. 9/12), MAE bars (10/13), ECDF (11/14)."""
    written: list[Path] = []
    for name, sr in result.scenarios.items():
        floor = floorplan_of(sr.loaded.scenario)
        first = sr.runs[0]
        if first.truth_xy is not None:
            est = {c: first.configs[c].trajectory_xy for c in result.configs}
            written += plot_trajectories(floor, first.truth_xy, est, out / f"{name}-trajectories",
                                         f"{name}: trajectories (run 0)")  # fmt: skip
        summ = {c: sr.config_summary(c) for c in result.configs}
        written += plot_mae_bars(
            list(result.configs), [summ[c]["mae_m"] for c in result.configs],
            [tuple(summ[c]["mae_ci95_m"]) for c in result.configs], out / f"{name}-mae",
            f"{name}: MAE of the position, 95 % CI over {len(sr.runs)} runs",
        )  # fmt: skip
        pooled = {c: np.concatenate([r.configs[c].errors_m for r in sr.runs]) for c in result.configs}
        written += plot_ecdf(pooled, out / f"{name}-ecdf", f"{name}: ECDF of the position error")
    return written


def report_markdown(summary: dict) -> str:
    lines = ["# forktrack campaign report", "", f"Seed {summary['seed']}. {summary['evaluation']}.", ""]
    for name, s in summary["scenarios"].items():
        ltf = s["link_time_fraction"]
        screened: list[tuple[str, dict]] = []
        lines += [
            f"## {name} ({s['runs']} runs)",
            "",
            "Link time: " + ", ".join(f"{k} {v:.1%}" for k, v in ltf.items()),
            "",
            "| configuration | MAE [m] | 95 % CI [m] | RMSE [m] | p50 [m] | p95 [m] | max [m] "
            "| heading MAE [rad] |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for c, m in s["configs"].items():
            h = "—" if m["heading_mae_rad"] is None else f"{m['heading_mae_rad']:.3f}"
            if "screening" in m:
                screened.append((c, m["screening"]))
            lo, hi = m["mae_ci95_m"]
            lines.append(
                f"| {c} | {m['mae_m']:.3f} | [{lo:.3f}, {hi:.3f}] | {m['rmse_m']:.3f} | {m['p50_m']:.3f} | "
                f"{m['p95_m']:.3f} | {m['max_m']:.3f} | {h} |"
            )
        if screened:
            lines += _screening_table(screened)
        lines += [
            "",
            f"![trajectories]({name}-trajectories.png) ![MAE]({name}-mae.png) ![ECDF]({name}-ecdf.png)",
            "",
        ]
    return "\n".join(lines)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{x:.1%}"


def _screening_table(screened: list[tuple[str, dict]]) -> list[str]:
    """Markdown rows: what each robust configuration did to the ranges, by true link class."""
    lines = [
        "",
        "| robust configuration | NLOS-hard caught | NLOS-hard rejected | LOS wrongly caught |",
        "|---|---|---|---|",
    ]
    for c, sc in screened:
        lines.append(
            f"| {c} | {_pct(sc['nlos_hard_caught_fraction'])} | {_pct(sc['nlos_hard_rejected_fraction'])} "
            f"| {_pct(sc['los_caught_fraction'])} |"
        )
    return lines


def write_campaign_outputs(result, out: Path, *, figures: bool = True) -> list[Path]:
    """Write runs.csv, the figures, report.md and — last — summary.json; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    summary = summary_dict(result)
    atomic_write_text(out / "runs.csv", runs_csv_text(result))
    written = [out / "runs.csv"]
    if figures:
        written += write_figures(result, out)
    atomic_write_text(out / "report.md", report_markdown(summary))
    written.append(out / "report.md")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    written.append(out / "summary.json")
    return written
