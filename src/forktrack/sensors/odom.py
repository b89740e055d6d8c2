"""Wheel odometry / truck CAN-bus speed: truth → :class:`~forktrack.streams.OdomStream`.

At every sample k (rate ``sensors.odom.rate_hz``, instantaneous, truth rows 0, s, 2s, …) the truck
reports its signed forward speed and its yaw rate (counter-clockwise positive):

    speed_k    = c · v_k + σ_v · n_k + slip_k · σ_slip · m_k
    yaw_rate_k = (1 − slip_k · f_slip) · ω_k + σ_ω · u_k

with the truth's forward speed v [m/s] and yaw rate ω [rad/s]; n, m, u ~ N(0, 1) white. The speed
scale c = 1 + ``speed_scale_error`` + ``speed_scale_sigma`` · z (z ~ N(0, 1) drawn once per run)
models a worn or mis-sized wheel. ``slip_k`` is 1 while the truck spins (|ω_k| ≥
``slip_min_yaw_rate_radps``): the wheels scrub, so the speed gets the extra noise σ_slip and the
yaw rate under-reads by the fraction f_slip (``slip_yaw_fraction``).

Random draws, in this order, independent of the parameters: z (1), then n (K), u (K), m (K).
"""

from __future__ import annotations

import numpy as np

from ..scenario import OdomSensor
from ..streams import OdomStream, Truth
from .sampling import truth_sample_indices


def simulate_odom(truth: Truth, cfg: OdomSensor, rng: np.random.Generator, *, step_hz: float) -> OdomStream:
    """Odometry samples of one run (module docstring for the model)."""
    idx = truth_sample_indices(truth, step_hz, cfg.rate_hz)
    k = idx.shape[0]
    z = rng.standard_normal()
    n, u, m = rng.standard_normal(k), rng.standard_normal(k), rng.standard_normal(k)
    scale = 1.0 + cfg.speed_scale_error + cfg.speed_scale_sigma * z
    v, w = truth.v_mps[idx], truth.omega_radps[idx]
    slip = (np.abs(w) >= cfg.slip_min_yaw_rate_radps).astype(float)
    speed = scale * v + cfg.speed_noise_sigma_mps * n + slip * cfg.slip_speed_sigma_mps * m
    yaw_rate = (1.0 - slip * cfg.slip_yaw_fraction) * w + cfg.yaw_rate_noise_sigma_radps * u
    return OdomStream(t_s=truth.t_s[idx].copy(), speed_mps=speed, yaw_rate_radps=yaw_rate)
