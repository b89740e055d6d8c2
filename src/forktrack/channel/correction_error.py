"""The error a bias-corrected range keeps: a white part and a part that is a function of distance.

The simulated sensor (sensors/uwb.py) draws r = max(g(L) + σ_c(g(L)) z, 0), z ~ N(0, 1), with
g(L) = max(L + offset_c(L), 0); the campaign corrects r by L̂ = g⁻¹(r) (``invert_offset``, the
mean of its solutions where g is not monotone). Where the offset curve jumps between its rows, g⁻¹
cannot undo it, and the corrected range errs by

    e(L, z) = g⁻¹(g(L) + σ_c z) − L = μ(L) + ε(L, z),   μ(L) = E_z e(L, z),

a deterministic field μ of the distance plus a zero-mean part ε, independent between rangings.
:func:`correction_error_model` measures both on a distance grid by Monte Carlo over z:

- ``white_sigma_m``: RMS over the grid of std_z e(L, z) — the σ_r of a range model that carries
  the field in a state (the sensor's σ_c, amplified where g⁻¹ has several branches);
- ``field_sigma_m``: std of μ over the grid, and ``field_mean_m`` its mean;
- ``length_m``: the field's correlation length, the lag ℓ at which the sample autocorrelation of
  μ − mean first falls to 1/e (linear between grid lags) — ρ(Δ) ≈ exp(−|Δ|/ℓ), the model of the
  locator's anchor offsets (estimation/anchor_offsets.py), whose σ_o and ℓ default to these
  figures for gtec-2020's LOS curve over its measured span.

These figures come from the channel profile alone, not from any run: they are what a user of a
profile can compute before recording anything (``uv run python -m
forktrack.channel.correction_error [PROFILE]`` prints them).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from ..streams import LinkClass
from .gtec_tables import GTEC_2020_VALID_SPAN_M, apparent_distance, invert_offset


@dataclass(frozen=True)
class CorrectionError:
    """The corrected range's error model of one link class over ``span_m`` [m] (module docstring)."""

    white_sigma_m: float
    field_sigma_m: float
    field_mean_m: float
    length_m: float
    span_m: tuple[float, float]


def correction_error_model(
    profile,
    link_class: int = int(LinkClass.LOS),
    span_m: tuple[float, float] = GTEC_2020_VALID_SPAN_M,
    step_m: float = 0.005,
    draws: int = 200,
    seed: int = 0,
) -> CorrectionError:
    """Measure the corrected range's error on a grid of ``step_m`` over ``span_m`` with ``draws``
    normal draws per grid point from ``np.random.default_rng(seed)`` (module docstring)."""
    lo, hi = (float(v) for v in span_m)
    if not (0 < lo < hi) or not step_m > 0 or draws < 2:
        raise ValueError(
            f"need 0 < span_m[0] < span_m[1], step_m > 0 and draws >= 2; got {span_m}, {step_m}, {draws}"
        )
    L = np.arange(lo, hi, float(step_m))
    if L.shape[0] < 4:
        raise ValueError(f"span_m {span_m} holds fewer than 4 grid points of {step_m} m")
    cls = np.full(L.shape, int(link_class))
    g = apparent_distance(profile, cls, L)
    sigma = np.maximum(np.asarray(profile.curves(cls, g)[1], float), 0.0)
    z = np.random.default_rng(seed).standard_normal((int(draws), L.shape[0]))
    r = np.maximum(g + sigma * z, 0.0)
    e = invert_offset(profile, np.broadcast_to(cls, r.shape), r) - L
    e = np.where(np.isfinite(e), e, np.nan)
    mu = np.nanmean(e, axis=0)
    white = float(np.sqrt(np.nanmean(np.nanvar(e, axis=0, ddof=1))))
    length = correlation_length(mu, float(step_m))
    return CorrectionError(white, float(np.std(mu)), float(np.mean(mu)), length,
                           (lo, hi))  # fmt: skip


def correlation_length(field: np.ndarray, step: float) -> float:
    """The lag [in ``step`` units × step] at which the sample autocorrelation of ``field`` (on a
    uniform grid of ``step``) first falls to 1/e, interpolated linearly between grid lags; the
    longest lag (half the grid) if it never does."""
    f = np.asarray(field, float) - np.mean(field)
    var = float(np.dot(f, f))
    if not var > 0:
        return 0.0
    target = np.exp(-1.0)
    prev = 1.0
    for lag in range(1, f.shape[0] // 2 + 1):
        rho = float(np.dot(f[lag:], f[:-lag]) / var)
        if rho <= target:
            return step * (lag - 1 + (prev - target) / (prev - rho))
        prev = rho
    return step * (f.shape[0] // 2)


def main(argv: list[str] | None = None) -> None:
    from . import get_profile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("profile", nargs="?", default="gtec-2020")
    ap.add_argument("--span", type=float, nargs=2, default=GTEC_2020_VALID_SPAN_M)
    args = ap.parse_args(argv)
    profile = get_profile(args.profile)
    for c in (LinkClass.LOS, LinkClass.NLOS_SOFT):
        m = correction_error_model(profile, int(c), tuple(args.span))
        print(f"{args.profile} {c.name} over {m.span_m[0]:g}–{m.span_m[1]:g} m: "
              f"white σ {m.white_sigma_m:.4f} m, field σ {m.field_sigma_m:.4f} m "
              f"(mean {m.field_mean_m:+.4f}), length {m.length_m:.4f} m")  # fmt: skip


if __name__ == "__main__":
    main()
