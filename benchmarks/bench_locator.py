"""Speed of the locator's IEKF loop (config ``uwb``) against FilterPy's EKF on the same problem.

Synthetic problem: a 20 m square hall, anchors on its perimeter at z = 2.5 m (4: the corners),
tag at z = 1.5 m on a vehicle driving a circle (centre (10, 10), radius 6 m, 1 m/s), ranges to every
anchor at 10 Hz with σ = 0.05 m. The locator runs with the matching σ; FilterPy's
``ExtendedKalmanFilter`` does one predict + one (non-iterated) update per cycle with the same F, Q,
R and range model. Rates are measured after a warm-up (numba compilation excluded) on one core.

Run: ``PYTHONPATH=src python benchmarks/bench_locator.py [--batches 50000]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from forktrack.estimation import LocatorConfig, process_noise, run_locator, transition_matrix
from forktrack.streams import Anchors, RangeStream

SIDE_M = 20.0
ANCHOR_Z_M = 2.5
TAG_Z_M = 1.5
RATE_HZ = 10.0
SIGMA_M = 0.05


def perimeter_anchors(n: int) -> Anchors:
    """n anchors evenly spaced along the square's perimeter, starting at the corners."""
    s = np.arange(n) * 4.0 * SIDE_M / n
    side, off = np.divmod(s, SIDE_M)
    xy = _perimeter_xy(side.astype(int), off)
    return Anchors(np.arange(n, dtype=np.int64), xy[:, 0], xy[:, 1], np.full(n, ANCHOR_Z_M))


def _perimeter_xy(side: np.ndarray, off: np.ndarray) -> np.ndarray:
    corners = np.array([[0.0, 0.0], [SIDE_M, 0.0], [SIDE_M, SIDE_M], [0.0, SIDE_M]])
    direction = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    return corners[side] + direction[side] * off[:, None]


def circle_ranges(anchors: Anchors, n_batches: int, seed: int = 1) -> RangeStream:
    """Noisy ranges from the circle trajectory, one cycle (shared seq) per 0.1 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_batches) / RATE_HZ
    phase = t * 1.0 / 6.0
    p = np.column_stack([10 + 6 * np.sin(phase), 10 - 6 * np.cos(phase), np.full(n_batches, TAG_Z_M)])
    a = anchors.positions()
    d = np.linalg.norm(p[:, None, :] - a[None, :, :], axis=2)
    m = len(anchors)
    r = d + rng.normal(0, SIGMA_M, d.shape)
    return RangeStream(
        t_s=np.repeat(t, m), anchor_id=np.tile(anchors.anchor_id, n_batches), range_m=r.reshape(-1),
        rss_dbm=np.zeros(n_batches * m), seq=np.repeat(np.arange(n_batches), m),
        link_class=np.zeros(n_batches * m, dtype=np.int64),
    )  # fmt: skip


def time_locator(
    anchors: Anchors, ranges: RangeStream, repeats: int = 5, config: str = "uwb", offsets: bool = False
) -> tuple[float, float]:
    """(updates/s, mean IEKF iterations) of run_locator, best of ``repeats``; ``offsets``: with the
    anchor-offset block (its white σ the problem's)."""
    cfg = LocatorConfig(range_sigma_m=SIGMA_M, tag_z_m=TAG_Z_M, estimate_anchor_offsets=offsets,
                        anchor_offset_white_sigma_m=SIGMA_M)  # fmt: skip
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        est = run_locator(anchors, ranges, None, None, config, cfg)
        best = min(best, time.perf_counter() - t0)
    return (len(est) - 1) / best, float(np.mean(est.iterations[1:]))


def asynchronous(ranges: RangeStream) -> RangeStream:
    """The same ranges as a round-robin tag gives them: one anchor per stamp (1 ms apart)."""
    m = int(np.count_nonzero(ranges.seq == ranges.seq[0]))
    t = ranges.t_s + np.tile(np.arange(m) * 1e-3, len(ranges) // m)
    return RangeStream(
        t, ranges.anchor_id, ranges.range_m, ranges.rss_dbm, np.arange(len(ranges)), ranges.link_class
    )


def np_range_h(x: np.ndarray, a: np.ndarray, tag_z: float) -> np.ndarray:
    """Range model for FilterPy, plain numpy (as a FilterPy user would write it)."""
    return np.sqrt((x[0] - a[:, 0]) ** 2 + (x[1] - a[:, 1]) ** 2 + (tag_z - a[:, 2]) ** 2)


def np_range_jacobian(x: np.ndarray, a: np.ndarray, tag_z: float) -> np.ndarray:
    rho = np_range_h(x, a, tag_z)
    H = np.zeros((a.shape[0], 8))
    H[:, 0] = (x[0] - a[:, 0]) / rho
    H[:, 1] = (x[1] - a[:, 1]) / rho
    return H


def time_filterpy(anchors: Anchors, ranges: RangeStream, n_batches: int) -> float:
    """updates/s of filterpy.kalman.ExtendedKalmanFilter (predict + update per cycle)."""
    from filterpy.kalman import ExtendedKalmanFilter

    m = len(anchors)
    a = anchors.positions()
    ekf = ExtendedKalmanFilter(dim_x=8, dim_z=m)
    dt = 1.0 / RATE_HZ
    ekf.F = transition_matrix(dt)
    ekf.Q = process_noise(dt, 0.1, 0.5)
    ekf.R = np.eye(m) * SIGMA_M**2
    ekf.x = np.array([10.0, 4.0, 0, 0, 0, 0, 0, 0])
    ekf.P = np.diag([0.01, 0.01, 4, 4, 1, 1, np.pi**2, 0.25])
    z = ranges.range_m.reshape(-1, m)[:n_batches]
    t0 = time.perf_counter()
    for k in range(n_batches):
        ekf.predict()
        ekf.update(z[k], np_range_jacobian, np_range_h, args=(a, TAG_Z_M), hx_args=(a, TAG_Z_M))
    return n_batches / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, default=50_000)
    ap.add_argument("--filterpy-batches", type=int, default=5_000)
    args = ap.parse_args()
    a4 = perimeter_anchors(4)
    time_locator(a4, circle_ranges(a4, 200), repeats=1)  # warm-up: numba compile / cache load
    rng4 = circle_ranges(a4, args.batches)
    rate, iters = time_locator(a4, rng4)
    rate_fp = time_filterpy(a4, rng4, args.filterpy_batches)
    print(f"4 anchors, {args.batches} UWB cycles, config uwb (IEKF, mean {iters:.2f} linearisations)")
    print(f"  forktrack run_locator : {rate:12,.0f} updates/s")
    print(f"  filterpy EKF          : {rate_fp:12,.0f} updates/s")
    print(f"  ratio                 : {rate / rate_fp:12,.1f} x")
    rate_nlos, it_nlos = time_locator(a4, rng4, config="uwb+nlos")
    print(f"  forktrack uwb+nlos    : {rate_nlos:12,.0f} updates/s (mean {it_nlos:.2f} linearisations)")
    rate_1, it_1 = time_locator(a4, asynchronous(rng4))
    print(f"  single-range updates  : {rate_1:12,.0f} updates/s (one anchor per stamp, mean {it_1:.2f})")
    time_locator(a4, circle_ranges(a4, 200), repeats=1, offsets=True)  # warm-up of that kernel
    rate_o, it_o = time_locator(a4, rng4, offsets=True)
    print(
        f"  uwb + anchor offsets  : {rate_o:12,.0f} updates/s (12 states, one range at a time, "
        f"mean {it_o:.2f})"
    )
    time_locator(a4, circle_ranges(a4, 200), repeats=1, config="uwb+nlos", offsets=True)
    rate_on, it_on = time_locator(a4, rng4, config="uwb+nlos", offsets=True)
    print(f"  uwb+nlos + offsets    : {rate_on:12,.0f} updates/s (gate + Huber per range, mean {it_on:.2f})")
    print("\ncost vs number of anchors (20,000 cycles)")
    print(f"  {'anchors':>8} {'updates/s':>12} {'µs/update':>10} {'iters':>6}")
    for n in (4, 8, 16, 32):
        an = perimeter_anchors(n)
        r, it = time_locator(an, circle_ranges(an, 20_000))
        print(f"  {n:>8} {r:12,.0f} {1e6 / r:10.2f} {it:6.2f}")
    print("\ncost vs route length (4 anchors)")
    print(f"  {'cycles':>8} {'route s':>8} {'updates/s':>12} {'total s':>8}")
    for nb in (10_000, 50_000, 200_000):
        r, _ = time_locator(a4, circle_ranges(a4, nb), repeats=2)
        print(f"  {nb:>8} {nb / RATE_HZ:8.0f} {r:12,.0f} {nb / r:8.3f}")


if __name__ == "__main__":
    main()
