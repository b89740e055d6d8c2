"""Wall time of `channel fit` on the shared data sets (needs the `fit` extra).

    python benchmarks/bench_channel_fit.py [--trials 20] [--workers 2] [--data ../shared/data/...]

Prints, per data set: rows, wall time [s], and per class the grouped-CV NLL of the chosen model and
of a constant Gaussian [nats/sample]. The machine has 2 cores; other work sharing them slows it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from forktrack.channel.fit import FitConfig
from forktrack.commands.channel import fit_report_lines, fit_to_file

DATA = ("../shared/data/kolakowski-2018-apartment", "../shared/data/hanyang-outdoor-static")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", nargs="*", default=list(DATA))
    a = ap.parse_args()
    cfg = FitConfig(seed=a.seed, trials=a.trials, workers=a.workers)
    with tempfile.TemporaryDirectory() as tmp:
        for path in a.data:
            t0 = time.perf_counter()
            report = fit_to_file([path], Path(tmp) / "p.yaml", cfg)
            wall = time.perf_counter() - t0
            print(f"{path}: {wall:.1f} s ({a.trials} trials, {a.workers} workers)")
            for line in fit_report_lines(report)[1:]:
                print(line)


if __name__ == "__main__":
    main()
