"""The capacity figure of a fleet campaign: per-truck update rate and fleet MAE against N.

Left: simulated per-truck update rate [Hz] (markers) and the analytic rate (lines:
TDMA r_tdma(N), ALOHA r e^(−2G)) against the number of trucks N (log axis). Right: fleet MAE [m]
(pooled position errors of all trucks) against N. One colour per scheme.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from .figures import EXTRA_COLOURS, STYLE, save_figure


def plot_capacity(summary: dict, path: Path) -> list[Path]:
    with matplotlib.rc_context(STYLE):
        fig, (ax_rate, ax_mae) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
        for k, (mode, by_n) in enumerate(summary["schemes"].items()):
            c = EXTRA_COLOURS[k % len(EXTRA_COLOURS)]
            n = [int(v) for v in by_n]
            sim = [s["fleet"]["update_rate_hz"] for s in by_n.values()]
            ana = [s["analytic"].get("update_rate_hz") for s in by_n.values()]
            mae = [s["fleet"]["mae_m"] for s in by_n.values()]
            ax_rate.plot(n, sim, "o", color=c, label=f"{mode} simulated")
            if all(a is not None for a in ana):
                ax_rate.plot(n, ana, "-", color=c, label=f"{mode} analytic")
            pts = [(x, y) for x, y in zip(n, mae, strict=True) if y is not None]
            if pts:
                ax_mae.plot(*zip(*pts, strict=True), "o-", color=c, label=mode)
        for ax in (ax_rate, ax_mae):
            ax.set_xscale("log")
            ax.set_xlabel("trucks N")
            ax.grid(True, alpha=0.3)
            ax.legend()
        ax_rate.set_ylabel("per-truck update rate [Hz]")
        ax_mae.set_ylabel("fleet MAE [m]")
        fig.suptitle(
            f"{summary['scenario']}: channel capacity ({summary['runs']} replays, {summary['config']})"
        )
        written = save_figure(fig, path)
        plt.close(fig)
    return written
