"""Wall time of the main job, ``forktrack paper`` (run: ``python benchmarks/bench_paper.py``).

Times the three phases separately — the campaign (200 simulated replays of scenarios A and B, each
fed to the three locator configurations: 600 filter runs) with 1 and with 2 worker processes, and
the report (summary, runs.csv, report.md, 6 figures as PNG + SVG). The numba cache is warmed
first (a 1-run campaign), so the figures are the warm-cache ones the issue targets (≤ 60 s).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from forktrack.campaign import run_campaign
from forktrack.commands.campaign import PAPER_CONFIGS, PAPER_SCENARIOS
from forktrack.report.campaign_report import write_campaign_outputs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=100)
    args = parser.parse_args()
    t0 = time.perf_counter()
    run_campaign(PAPER_SCENARIOS, runs=1, configs=PAPER_CONFIGS, seed=0, workers=1)
    print(f"warm-up (JIT cache load or compile): {time.perf_counter() - t0:.1f} s")
    for workers in (1, 2):
        t0 = time.perf_counter()
        result = run_campaign(
            PAPER_SCENARIOS, runs=args.runs, configs=PAPER_CONFIGS, seed=2019, workers=workers
        )
        print(f"campaign, {workers} worker(s): {time.perf_counter() - t0:.1f} s "
              f"({2 * args.runs} replays, {6 * args.runs} filter runs)")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        write_campaign_outputs(result, Path(tmp))
        print(f"report (summary, runs.csv, report.md, figures): {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
