"""``forktrack fleet campaign``: a fleet campaign's summary, capacity table and capacity figure.

Outputs (written atomically, summary.json last): ``summary.json`` (stable keys,
:func:`forktrack.fleet.campaign.run_fleet_campaign`), ``capacity.csv`` and ``capacity.md`` (one
row per scheme and fleet size: simulated fleet MAE, per-truck update rate, loss, and the analytic
rate beside them) and, when the campaign spans more than one fleet size, ``capacity.png`` /
``capacity.svg`` (deterministic bytes: :func:`forktrack.report.figures.save_figure`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from ..fleet.campaign import run_fleet_campaign
from ..io.atomic import atomic_write_text

COLUMNS = ("scheme", "trucks", "fleet_mae_m", "p95_m", "update_rate_hz", "analytic_rate_hz", "fix_rate_hz",
           "loss_rate", "analytic_success", "starved_fraction")  # fmt: skip


def capacity_rows(summary: dict) -> list[dict]:
    rows = []
    for mode, by_n in summary["schemes"].items():
        for n, s in by_n.items():
            f, a = s["fleet"], s["analytic"]
            rows.append({
                "scheme": mode, "trucks": int(n), "fleet_mae_m": f["mae_m"], "p95_m": f["p95_m"],
                "update_rate_hz": f["update_rate_hz"], "analytic_rate_hz": a.get("update_rate_hz"),
                "fix_rate_hz": f["fix_rate_hz"], "loss_rate": f["loss_rate"],
                "analytic_success": a.get("success"), "starved_fraction": f["starved_fraction"],
            })  # fmt: skip
    return rows


def _cell(v) -> str:
    if v is None:
        return "-"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def capacity_table(summary: dict) -> str:
    """A Markdown table of :func:`capacity_rows` (what the CLI prints and capacity.md holds)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(r[c]) for c in COLUMNS) + " |" for r in capacity_rows(summary)]
    return "\n".join(lines)


def fleet_campaign_to_dir(scenario: str, out: Path, *, runs: int, counts: Sequence[int] | None,
                          modes: Sequence[str] | None, config: str, seed: int, workers: int,
                          dask: str | None) -> tuple[dict, float]:  # fmt: skip
    """Run the fleet campaign and write its outputs; returns (summary, wall seconds)."""
    t0 = time.perf_counter()
    summary = run_fleet_campaign(scenario, runs=runs, seed=seed, config=config, modes=modes, counts=counts,
                                 workers=workers, dask=dask)  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    rows = capacity_rows(summary)
    csv = [",".join(COLUMNS)] + [",".join("" if r[c] is None else str(r[c]) for c in COLUMNS) for r in rows]
    atomic_write_text(out / "capacity.csv", "\n".join(csv) + "\n")
    atomic_write_text(out / "capacity.md", capacity_table(summary) + "\n")
    if len({r["trucks"] for r in rows}) > 1:
        from ..report.capacity import plot_capacity

        plot_capacity(summary, out / "capacity")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary, time.perf_counter() - t0
