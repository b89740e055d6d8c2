"""Persistent per-link random field: one stationary Gaussian field of the tag position per anchor.

The two-level channel model (:mod:`forktrack.channel.link_offsets`) needs, for every link, a
standard normal value that stays the same while the tag stays put and changes smoothly when it
moves. :class:`LinkField` realises, for each anchor j and channel k (0: range offset, 1: RSS
offset), the random-Fourier-feature field

    z_kj(x) = √(2/F) Σ_f cos(ω_kjf · x + φ_kjf),   ω ~ N(0, I₂ / λ²),  φ ~ U(0, 2π)

of the horizontal tag position x [m] (world frame). z has mean 0, variance 1 and covariance
E[z(x) z(x')] = exp(−|x − x'|² / (2 λ²)) (Rahimi & Recht 2007: the expectation over ω of
cos(ω·Δ) is the Gaussian kernel); with F = 64 features its one-point distribution is close to
normal. The parameters are drawn once from the generator given (the run's ``uwb_link`` seed
child), so a seed fixes every link's offset everywhere; different anchors and channels are
independent. Choice and alternatives: docs/channel-paths.md ("Per-link offsets").
"""

from __future__ import annotations

import numpy as np

FEATURES = 64  #: random Fourier features per (channel, anchor)
CHANNELS = 2  #: 0: range offset, 1: RSS offset
CHUNK = 8192  #: cycles evaluated at once


class LinkField:
    """Independent unit Gaussian fields per (channel, anchor index) with correlation length λ [m]."""

    def __init__(self, rng: np.random.Generator, n_anchors: int, correlation_m: float,
                 *, features: int = FEATURES) -> None:  # fmt: skip
        if not (np.isfinite(correlation_m) and correlation_m > 0):
            raise ValueError(f"correlation_m must be > 0, got {correlation_m!r}")
        shape = (CHANNELS, int(n_anchors), int(features))
        self.omega = rng.standard_normal((*shape, 2)) / float(correlation_m)  # [1/m]
        self.phase = rng.uniform(0.0, 2.0 * np.pi, shape)
        self.correlation_m = float(correlation_m)

    @property
    def n_anchors(self) -> int:
        return int(self.omega.shape[1])

    def at(self, tag_xy: np.ndarray, anchor_index: np.ndarray | None = None) -> np.ndarray:
        """(CHANNELS, N, M) field values for tag positions ``tag_xy`` [m], (N, 2) (one position
        per cycle) or (N, M, 2) (one per link), and anchors ``anchor_index`` (M,) (default
        0..n_anchors−1). Non-finite positions give NaN."""
        idx = np.arange(self.n_anchors) if anchor_index is None else np.asarray(anchor_index, np.int64)
        xy = np.asarray(tag_xy, dtype=float)
        if xy.ndim == 2:
            xy = np.broadcast_to(xy[:, None, :], (xy.shape[0], idx.size, 2))
        if xy.ndim != 3 or xy.shape[1:] != (idx.size, 2):
            raise ValueError(f"tag_xy has shape {np.shape(tag_xy)}, expected (N, 2) or (N, {idx.size}, 2)")
        out = np.empty((CHANNELS, xy.shape[0], idx.size))
        gain = np.sqrt(2.0 / self.omega.shape[2])
        for k in range(CHANNELS):
            for j, a in enumerate(idx):  # (N, 2) @ (2, F): one small matrix product per anchor
                for s in range(0, xy.shape[0], CHUNK):  # bounded memory: CHUNK × F
                    arg = xy[s : s + CHUNK, j] @ self.omega[k, a].T + self.phase[k, a]
                    out[k, s : s + CHUNK, j] = gain * np.cos(arg).sum(axis=1)
        return out
