"""Where the first ``forktrack paper`` on an empty numba cache spends its time.

Runs the paper's campaign (scenarios A and B x the three configurations, ``--runs`` replays each,
one process) against a fresh, empty ``NUMBA_CACHE_DIR`` (or the cache given with ``--cache-dir``,
to time the warm path) and prints:

- the wall time of each phase (imports, scenario loading, campaign, report);
- every numba function compiled: how many specialisations (type signatures), its inclusive compile
  time (its callees' compiles included) and its exclusive time (without them); inline="always"
  callees are compiled into their callers and never appear on their own;
- the time spent loading and saving cache entries.

Usage: ``uv run python benchmarks/bench_cold_compile.py [--runs 2] [--cache-dir DIR] [--top 40]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import defaultdict


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--cache-dir", default=None, help="numba cache dir (default: a fresh empty one)")
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--sig-width", type=int, default=150, help="characters of each signature shown")
    ap.add_argument("--no-report", action="store_true", help="skip writing the report and figures")
    args = ap.parse_args()
    cache_dir = args.cache_dir or tempfile.mkdtemp(prefix="numba-cold-")
    os.environ["NUMBA_CACHE_DIR"] = cache_dir
    phases: list[tuple[str, float, float]] = []  # (phase, wall [s], CPU [s])
    t0, c0 = time.perf_counter(), time.process_time()
    import numba  # noqa: F401
    from numba.core import caching, event

    phases.append(("import numba", time.perf_counter() - t0, time.process_time() - c0))
    compiles, cache_io = _install_probes(event, caching)
    t, c = time.perf_counter(), time.process_time()
    from forktrack.campaign import run_campaign
    from forktrack.commands.campaign import PAPER_CONFIGS, PAPER_SCENARIOS
    from forktrack.report.campaign_report import write_campaign_outputs

    phases.append(("import forktrack (campaign, report)", time.perf_counter() - t, time.process_time() - c))
    t, c = time.perf_counter(), time.process_time()
    result = run_campaign(PAPER_SCENARIOS, runs=args.runs, configs=PAPER_CONFIGS, seed=2019, workers=1)
    phases.append(
        (
            f"campaign ({args.runs} runs x 2 scenarios x 3 configs, 1 process)",
            time.perf_counter() - t,
            time.process_time() - c,
        )
    )
    if not args.no_report:
        t, c = time.perf_counter(), time.process_time()
        with tempfile.TemporaryDirectory() as out:
            write_campaign_outputs(result, __import__("pathlib").Path(out), figures=True)
        phases.append(("report and figures", time.perf_counter() - t, time.process_time() - c))
    total = time.perf_counter() - t0
    print(f"numba cache dir: {cache_dir}")
    print(f"{'wall [s]':>9} {'CPU [s]':>8}  phase")
    for name, dt, dc in phases:
        print(f"{dt:9.2f} {dc:8.2f}  {name}")
    print(f"{total:9.2f} {time.process_time() - c0:8.2f}  total")
    _print_compiles(compiles, args.top, args.sig_width)
    print(f"cache: {cache_io['load_n']} loads {cache_io['load_s']:.2f} s, "
          f"{cache_io['save_n']} saves {cache_io['save_s']:.2f} s")  # fmt: skip


def _install_probes(event, caching):
    """Record numba:compile events (nested) and time the cache's load/save calls."""
    compiles: list[tuple[str, str, float, float]] = []  # (name, signature, inclusive, exclusive)
    stack: list[list] = []

    class Probe(event.Listener):
        def on_start(self, ev):
            d = ev.data["dispatcher"]
            stack.append([time.process_time(), 0.0, d.py_func.__qualname__])

        def on_end(self, ev):
            start, child, _ = stack.pop()
            dt = time.process_time() - start
            if stack:
                stack[-1][1] += dt
            d = ev.data["dispatcher"]
            name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
            caller = stack[-1][2] if stack else "-"
            compiles.append((name, f"{ev.data['args']} <- {caller}", dt, dt - child))

    event.register("numba:compile", Probe())
    cache_io = {"load_n": 0, "load_s": 0.0, "save_n": 0, "save_s": 0.0}
    load, save = caching.Cache.load_overload, caching.Cache.save_overload

    def timed_load(self, *a, **k):
        t = time.perf_counter()
        try:
            return load(self, *a, **k)
        finally:
            cache_io["load_n"] += 1
            cache_io["load_s"] += time.perf_counter() - t

    def timed_save(self, *a, **k):
        t = time.perf_counter()
        try:
            return save(self, *a, **k)
        finally:
            cache_io["save_n"] += 1
            cache_io["save_s"] += time.perf_counter() - t

    caching.Cache.load_overload, caching.Cache.save_overload = timed_load, timed_save
    return compiles, cache_io


def _print_compiles(compiles, top: int, args_width: int) -> None:
    by_fn: dict[str, list] = defaultdict(lambda: [0, 0.0, 0.0, []])
    for name, sig, inc, exc in compiles:
        row = by_fn[name]
        row[0] += 1
        row[1] += inc
        row[2] += exc
        row[3].append(sig)
    total_exc = sum(r[2] for r in by_fn.values())
    print(f"\n{len(compiles)} compilations of {len(by_fn)} functions, {total_exc:.1f} s CPU in all")
    print(f"{'excl CPU':>9} {'incl CPU':>9} {'sigs':>4}  function (exclusive: without its callees' compiles)")
    for name, (n, inc, exc, sigs) in sorted(by_fn.items(), key=lambda kv: -kv[1][2])[:top]:
        print(f"{exc:9.2f} {inc:9.2f} {n:4d}  {name}")
        if n > 1 or not name.startswith("forktrack."):
            for s in sigs:
                print(f"{'':26}{s[:args_width]}")


if __name__ == "__main__":
    sys.exit(main())
