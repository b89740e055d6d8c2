"""``forktrack campaign`` and ``forktrack paper``: Monte Carlo campaigns with their report."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

from ..campaign import CampaignResult, run_campaign
from ..report.campaign_report import summary_dict, write_campaign_outputs

PAPER_SCENARIOS = ("scenario-a", "scenario-b")
PAPER_CONFIGS = ("uwb", "uwb+imu", "uwb+imu+flow")


class _Progress:
    """A rich progress bar on stderr when it is a terminal; silent otherwise."""

    def __init__(self, total_label: str):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn(total_label),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            transient=True,
            disable=not sys.stderr.isatty(),
        )
        self._task = None

    def __enter__(self):
        self._progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self._progress.__exit__(*exc)

    def __call__(self, done: int, total: int) -> None:
        if self._task is None:
            self._task = self._progress.add_task("runs", total=total)
        self._progress.update(self._task, completed=done)


def campaign_to_dir(
    scenarios: Sequence[str],
    out: Path,
    *,
    runs: int,
    configs: Sequence[str],
    seed: int,
    workers: int,
    bias_correction: bool = True,
    figures: bool = True,
    dask: str | None = None,
) -> tuple[CampaignResult, dict, float]:
    """Run a campaign and write its outputs; returns (result, summary, wall seconds)."""
    t0 = time.perf_counter()
    with _Progress("replays") as progress:
        result = run_campaign(
            scenarios,
            runs=runs,
            configs=configs,
            seed=seed,
            workers=workers,
            bias_correction=bias_correction,
            progress=progress,
            dask=dask,
        )
    write_campaign_outputs(result, out, figures=figures)
    return result, summary_dict(result), time.perf_counter() - t0


def summary_table(summary: dict) -> str:
    """A plain-text MAE table of a summary (what the CLI prints)."""
    lines = []
    for name, s in summary["scenarios"].items():
        lines.append(f"{name} ({s['runs']} runs)")
        lines.append(
            f"  {'configuration':<22} {'MAE [m]':>8} {'95% CI [m]':>17} {'RMSE':>6} {'p95':>6} {'max':>6}"
        )
        for c, m in s["configs"].items():
            lo, hi = m["mae_ci95_m"]
            lines.append(
                f"  {c:<22} {m['mae_m']:8.3f} [{lo:6.3f}, {hi:6.3f}] {m['rmse_m']:6.3f} {m['p95_m']:6.3f} "
                f"{m['max_m']:6.3f}"
            )
    return "\n".join(lines)
