"""Cost of the two-level channel model in the UWB sensor (run: ``python benchmarks/bench_link_offsets.py``).

Times, on one core, for N cycles × M anchors of NLOS-hard links at 2–12 m: the per-link field
(:class:`forktrack.sensors.link_field.LinkField`, F = 64 random Fourier features per anchor and
channel, evaluated at one tag position per cycle), and :func:`forktrack.sensors.uwb.simulate_ranges`
with independent draws (``gtec-2020``) and with a ``link_offsets`` block (field values given).
Prints wall and CPU time and links per CPU second, best of ``--repeat`` (one thread: set
``OMP_NUM_THREADS=1`` for the one-core figure). The figures set what a campaign pays per run: scenario A has
≈ 2 500 cycles × 3 anchors.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from forktrack.channel import get_profile
from forktrack.channel.link_offsets import ClassLinkOffsets, LinkOffsetModel
from forktrack.sensors.link_field import LinkField
from forktrack.sensors.uwb import simulate_ranges


def best_of(fn, repeat: int) -> tuple[float, float]:
    """(best wall time, best CPU time of this process) [s]."""
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20_000)
    ap.add_argument("--anchors", type=int, default=6)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    n, m = a.cycles, a.anchors
    xy = np.cumsum(rng.normal(0, 0.1, (n, 2)), axis=0)  # a random walk of the tag [m]
    path = rng.uniform(2.0, 12.0, (n, m))
    lc = np.full((n, m), 2)
    t = np.arange(n, dtype=float)
    ids = np.arange(m)
    base = get_profile("gtec-2020")
    zeta = tuple(np.linspace(-1.6, 1.6, 9) / np.sqrt(np.mean(np.linspace(-1.6, 1.6, 9) ** 2)))
    model = LinkOffsetModel(1.0, (("nlos_hard", ClassLinkOffsets(zeta, 0.2, zeta, 0.5, -0.13)),))
    two = dataclasses.replace(base, link_offsets=model)
    field = LinkField(np.random.default_rng(1), m, 1.0)
    z = field.at(xy)
    loss = np.full((n, m), 30.0)
    rows = [
        ("field: LinkField.at", best_of(lambda: field.at(xy), a.repeat)),
        ("simulate_ranges, independent draws", best_of(
            lambda: simulate_ranges(t, ids, lc, path, base, np.random.default_rng(2)), a.repeat)),
        ("simulate_ranges, two-level (field given)", best_of(
            lambda: simulate_ranges(t, ids, lc, path, two, np.random.default_rng(2), link_z=z, loss_db=loss),
            a.repeat)),
    ]  # fmt: skip
    print(f"{n} cycles × {m} anchors = {n * m} links, best of {a.repeat}")
    for name, (wall, cpu) in rows:
        print(f"  {name:<44} wall {wall * 1e3:8.1f} ms  CPU {cpu * 1e3:8.1f} ms  "
              f"{n * m / cpu / 1e6:6.2f} M links/s of CPU")  # fmt: skip


if __name__ == "__main__":
    main()
