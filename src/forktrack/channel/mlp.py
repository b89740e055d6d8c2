"""Heteroscedastic MLP curves stored in plain data: evaluation without scikit-learn.

A fitted quantity y (range error r − d [m], or RSS [dBm]) of one link class is modelled as

    y | d ~ N(μ(d), σ(d)²),   μ(d) = y₀ + s_y · f(x),   σ(d)² = k · s_y² · exp(g(x)),   x = (d − x₀)/s_x

where f (the *mean* network) and g (the *log-variance* network) are scikit-learn MLPRegressors
(:mod:`.fit`), x₀, s_x and y₀, s_y standardise input and target, and k (``var_gain``) rescales the
variance so that it matches the mean squared training residual. Distances outside the training
span ``span_m`` [m] are clamped to it (the curves continue as plateaus, like the GTEC tables).

A network is stored as ``{activation, coefs, intercepts}``: ``coefs[i]`` is the (n_in, n_out) weight
matrix of layer i (nested lists), ``intercepts[i]`` its bias; the output layer is linear. This is
what ``extras.classes.<class>.<range|rss>.model`` of a fitted profile file holds;
:func:`regenerate_tables` recomputes a fitted profile's grid tables from them (numpy only).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .gtec_tables import RSS_SIGMA_FLOOR_DB
from .profile import CLASS_KEYS

RANGE_SIGMA_FLOOR_M = 1e-3  #: smallest range σ written to a profile [m]
LOG_VAR_CLIP = (-30.0, 10.0)  # bounds of g(x) (standardised log-variance), for numerical safety
ACTIVATIONS = {
    "identity": lambda z: z,
    "tanh": np.tanh,
    "logistic": lambda z: 1.0 / (1.0 + np.exp(-z)),
    "relu": lambda z: np.maximum(z, 0.0),
}


def net_to_dict(mlp: Any) -> dict[str, Any]:
    """Plain-data copy of a fitted sklearn MLPRegressor (activation, weights, biases)."""
    return {
        "activation": str(mlp.activation),
        "coefs": [np.asarray(w, dtype=float).tolist() for w in mlp.coefs_],
        "intercepts": [np.asarray(b, dtype=float).tolist() for b in mlp.intercepts_],
    }


def forward(net: Mapping[str, Any], x: np.ndarray) -> np.ndarray:
    """Output (n,) of a stored network at standardised inputs x (n,): hidden layers use the
    net's activation, the output layer is linear (as MLPRegressor)."""
    act = ACTIVATIONS[net["activation"]]
    h = np.asarray(x, dtype=float).reshape(-1, 1)
    coefs, intercepts = net["coefs"], net["intercepts"]
    for i, (w, b) in enumerate(zip(coefs, intercepts, strict=True)):
        h = h @ np.asarray(w, dtype=float) + np.asarray(b, dtype=float)
        if i < len(coefs) - 1:
            h = act(h)
    return h[:, 0]


def hetero_predict(model: Mapping[str, Any], d_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(μ, σ) of a stored heteroscedastic model at distances ``d_m`` [m] (clamped to its span)."""
    lo, hi = model["span_m"]
    x = (np.clip(np.asarray(d_m, dtype=float), lo, hi) - model["x_shift"]) / model["x_scale"]
    mu = model["y_shift"] + model["y_scale"] * forward(model["mean"], x)
    g = np.clip(forward(model["log_var"], x), *LOG_VAR_CLIP)
    sigma = model["y_scale"] * np.sqrt(model["var_gain"] * np.exp(g))
    return mu, sigma


def gaussian_nll(y: np.ndarray, mu: np.ndarray, sigma: np.ndarray) -> float:
    """Mean Gaussian negative log-likelihood per sample, ½ log(2πσ²) + (y − μ)²/(2σ²) [nats]."""
    var = np.maximum(np.asarray(sigma, float), 1e-12) ** 2
    return float(np.mean(0.5 * np.log(2.0 * np.pi * var) + (y - mu) ** 2 / (2.0 * var)))


def grid_tables(fits: dict[int, dict], base: Any, grid: np.ndarray, *, nlos_hard_zero: bool):
    """Profile tables (3, n) on ``grid`` [m] from per-class fitted models (``fits[c]["range"|"rss"]
    ["model"]``, ``fits[c]["fp_power_offset_db"]``); classes not in ``fits`` copy ``base``'s curves.
    offset(L) = μ(L) (0 for NLOS-hard if ``nlos_hard_zero``); σ, RSS mean and σ at L' from the fit at
    L' − offset(L'). Returns (tables by curve name, fp_power_offset_db table or None)."""
    tabs = {
        k: np.zeros((3, len(grid))) for k in ("offset_m", "range_sigma_m", "rss_mean_dbm", "rss_sigma_db")
    }
    fp = np.zeros((3, len(grid)))
    have_fp = True
    for c in range(3):
        if c in fits:
            rm, sm = fits[c]["range"]["model"], fits[c]["rss"]["model"]
            zero = c == 2 and nlos_hard_zero
            off = np.zeros_like(grid) if zero else hetero_predict(rm, grid)[0]
            d_true = np.maximum(grid - off, 0.0)
            tabs["offset_m"][c] = off
            tabs["range_sigma_m"][c] = np.maximum(hetero_predict(rm, d_true)[1], RANGE_SIGMA_FLOOR_M)
            mu, sd = hetero_predict(sm, d_true)
            tabs["rss_mean_dbm"][c], tabs["rss_sigma_db"][c] = mu, np.maximum(sd, RSS_SIGMA_FLOOR_DB)
            v = fits[c]["fp_power_offset_db"]
            have_fp &= v is not None
            fp[c] = v if v is not None else 0.0
        else:
            vals = base.curves(c, grid)  # type: ignore[union-attr]
            for k, v in zip(tabs, vals, strict=True):
                tabs[k][c] = v
            have_fp &= base.fp_power_offset_db is not None  # type: ignore[union-attr]
            if base.fp_power_offset_db is not None:  # type: ignore[union-attr]
                fp[c] = base.lookup("fp_power_offset_db", c, grid)  # type: ignore[union-attr]
    return tabs, (fp if have_fp else None)


def regenerate_tables(profile: Any) -> dict[str, np.ndarray]:
    """Recompute the fitted classes' grid tables from the stored networks (no scikit-learn);
    classes taken from the base profile keep their stored rows."""
    zero = profile.extras["fit"]["config"]["nlos_hard_offset"] == "zero"
    fits = {}
    for c, key in enumerate(CLASS_KEYS):
        cls = profile.extras["classes"][key]
        if "range" in cls:
            fits[c] = {"range": {"model": cls["range"]["model"]}, "rss": {"model": cls["rss"]["model"]},
                       "fp_power_offset_db": cls["fp_power_offset_db"]}  # fmt: skip
    tabs, _ = grid_tables(fits, profile, profile.grid_m, nlos_hard_zero=zero)
    return tabs
