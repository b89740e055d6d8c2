"""Per-range features of the link-level NLOS classifier (docs/nlos.md, "Classifier").

Only what a DW1000-class device reports with every two-way ranging is used, so the same features
come from a real log and from the simulator (:func:`forktrack.sensors.uwb.simulate_first_path`):

=====================  =====  ==================================================================
``rss_dbm``            dBm    received (RX) power estimate
``fp_dbm``             dBm    first-path power estimate
``fp_minus_rss_db``    dB     first-path minus RX power (≈ −2…−4 dB LOS, ≪ 0 without a direct path)
``range_m``            m      the reported range
=====================  =====  ==================================================================

Feature sets: ``full`` (all four), ``relative`` (``fp_minus_rss_db``, ``range_m``: free of the
absolute power calibration, which differs between devices and between real and simulated data) and
``fp_gap`` (``fp_minus_rss_db`` alone: also free of the building's range distribution; the shipped
model's set, docs/nlos.md explains why). Models clamp each feature to its training range before
predicting (no extrapolation of a logistic score beyond the data).

The innovation of a range against the filter's prediction is *not* a classifier feature: the
classifier runs before the update (two-stage design, docs/nlos.md) and the robust update's own
χ² gate / leave-one-out / IRLS blocks act on the innovation afterwards.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError

ALL_FEATURES: tuple[str, ...] = ("rss_dbm", "fp_dbm", "fp_minus_rss_db", "range_m")
FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "full": ALL_FEATURES,
    "relative": ("fp_minus_rss_db", "range_m"),
    "fp_gap": ("fp_minus_rss_db",),
}


def feature_matrix(rss_dbm, fp_dbm, range_m, features: tuple[str, ...] = ALL_FEATURES) -> np.ndarray:
    """(n, len(features)) float matrix of the named features (NaN where an input is NaN)."""
    rss = np.asarray(rss_dbm, dtype=float)
    fp = np.asarray(fp_dbm, dtype=float)
    rng = np.asarray(range_m, dtype=float)
    if not (rss.ndim == fp.ndim == rng.ndim == 1) or not (rss.shape == fp.shape == rng.shape):
        raise DataError(
            f"rss_dbm, fp_dbm and range_m must be equally long 1-D arrays, got {rss.shape}, {fp.shape}, "
            f"{rng.shape}"
        )
    cols = {"rss_dbm": rss, "fp_dbm": fp, "fp_minus_rss_db": fp - rss, "range_m": rng}
    unknown = [f for f in features if f not in cols]
    if unknown:
        raise DataError(f"unknown feature(s) {unknown}; known: {', '.join(ALL_FEATURES)}", field="features")
    return np.column_stack([cols[f] for f in features]) if features else np.zeros((rss.shape[0], 0))


def table_features(table, features: tuple[str, ...] = ALL_FEATURES) -> np.ndarray:
    """Features of a :class:`~forktrack.channel.datasets.MeasurementTable`."""
    return feature_matrix(table.rss_dbm, table.fp_dbm, table.range_m, features)


def finite_rows(X: np.ndarray) -> np.ndarray:
    """Rows whose features are all finite."""
    return np.all(np.isfinite(X), axis=1)
