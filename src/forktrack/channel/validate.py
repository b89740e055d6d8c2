"""Simulated versus measured ranges and RSS, per link class and distance bin (paper Figs. 3–5).

For every measured row (class c, true distance d [m]) the UWB sensor model
(:func:`forktrack.sensors.uwb.simulate_ranges`, the same code the simulator runs) draws one range
and one RSS from the profile with path length L = d. For NLOS-hard this is the *direct*
distance: the measured data carry no bounce geometry, so a profile with the paper's zero NLOS-hard
offset is expected to under-predict those ranges (the tracer's bounce path adds the excess in a
scene). Rows the model drops (RSS below ``min_power_dbm`` or L > ``max_range_m``) are counted.

Statistics per class on the range error e = r − d [m] and on the RSS [dBm]: means, σ, the
two-sample Kolmogorov–Smirnov statistic D = sup_x |F_meas(x) − F_sim(x)| (with scipy's p-value)
and the first Wasserstein distance W₁ = ∫ |F_meas − F_sim| dx (in the quantity's unit).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..streams import LINK_CLASS_COLOURS, LINK_CLASS_NAMES
from .datasets import MeasurementTable


def ks_statistic(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sample KS statistic sup_x |F_a(x) − F_b(x)| of the empirical CDFs."""
    a, b = np.sort(np.asarray(a, float)), np.sort(np.asarray(b, float))
    x = np.concatenate([a, b])
    fa = np.searchsorted(a, x, side="right") / len(a)
    fb = np.searchsorted(b, x, side="right") / len(b)
    return float(np.max(np.abs(fa - fb)))


def wasserstein1(a: np.ndarray, b: np.ndarray) -> float:
    """First Wasserstein distance ∫ |F_a − F_b| dx of two empirical distributions (unit of x)."""
    a, b = np.sort(np.asarray(a, float)), np.sort(np.asarray(b, float))
    x = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(a, x[:-1], side="right") / len(a)
    fb = np.searchsorted(b, x[:-1], side="right") / len(b)
    return float(np.sum(np.abs(fa - fb) * np.diff(x)))


def compare(measured: np.ndarray, simulated: np.ndarray) -> dict[str, Any]:
    """Means, σ, KS (statistic, p-value) and W₁ of two samples (NaNs dropped)."""
    from scipy.stats import ks_2samp

    m, s = measured[np.isfinite(measured)], simulated[np.isfinite(simulated)]
    out: dict[str, Any] = {"n_measured": int(m.size), "n_simulated": int(s.size)}
    if m.size == 0 or s.size == 0:
        return out | {"ks": None, "ks_pvalue": None, "wasserstein": None}
    return out | {
        "mean_measured": float(np.mean(m)), "std_measured": float(np.std(m)),
        "mean_simulated": float(np.mean(s)), "std_simulated": float(np.std(s)),
        "ks": ks_statistic(m, s), "ks_pvalue": float(ks_2samp(m, s, method="asymp").pvalue),
        "wasserstein": wasserstein1(m, s),
    }  # fmt: skip


def simulate_rows(profile, table: MeasurementTable, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """One simulated (range_m, rss_dbm) per row (NaN where the model drops the link)."""
    from ..sensors.uwb import simulate_ranges

    n = len(table)
    stream = simulate_ranges(
        np.arange(n, dtype=float), np.array([0]), table.link_class[:, None].astype(np.int64),
        table.true_dist_m[:, None], profile, np.random.default_rng(seed),
    )  # fmt: skip
    rng_m, rss = np.full(n, np.nan), np.full(n, np.nan)
    rng_m[stream.seq], rss[stream.seq] = stream.range_m, stream.rss_dbm
    return rng_m, rss


def _bins(d: np.ndarray, sim_r: np.ndarray, t: MeasurementTable, sim_p: np.ndarray, bin_m: float) -> list:
    edges = np.arange(np.floor(d.min() / bin_m), np.floor(d.max() / bin_m) + 1) * bin_m
    out = []
    for lo in edges:
        m = (d >= lo) & (d < lo + bin_m)
        if not m.any():
            continue
        row: dict[str, Any] = {"lo_m": float(lo), "hi_m": float(lo + bin_m), "n_measured": int(m.sum()),
                               "n_simulated": int(np.isfinite(sim_r[m]).sum())}  # fmt: skip
        for k, meas, sim in (("range_m", t.range_m[m], sim_r[m]), ("rss_dbm", t.rss_dbm[m], sim_p[m])):
            for tag, v in (("measured", meas), ("simulated", sim)):
                v = v[np.isfinite(v)]
                row[f"{k}_mean_{tag}"] = float(np.mean(v)) if v.size else None
                row[f"{k}_std_{tag}"] = float(np.std(v)) if v.size else None
        out.append(row)
    return out


def validate_profile(
    profile, table: MeasurementTable, *, seed: int = 0, bin_m: float = 1.0
) -> dict[str, Any]:
    """Summary (JSON-ready) and the simulated columns, per class: see the module docstring."""
    sim_r, sim_p = simulate_rows(profile, table, seed)
    classes: dict[str, Any] = {}
    for c in range(3):
        m = table.link_class == c
        if not m.any():
            continue
        t = table.select(m)
        classes[LINK_CLASS_NAMES[c]] = {
            "rows": int(m.sum()),
            "dropped_fraction": float(np.mean(~np.isfinite(sim_r[m]))),
            "range_error_m": compare(t.error_m, sim_r[m] - t.true_dist_m),
            "rss_dbm": compare(t.rss_dbm, sim_p[m]),
            "bins": _bins(t.true_dist_m, sim_r[m], t, sim_p[m], bin_m),
        }
    return {"profile": profile.name, "profile_source": profile.source, "seed": seed, "bin_m": bin_m,
            "rows": len(table), "classes": classes, "_sim": (sim_r, sim_p)}  # fmt: skip


def write_figures(summary: dict[str, Any], table: MeasurementTable, out_dir) -> list:
    """Fig. 5-style mean ± σ per class and Figs. 3–4-style scatters; returns the PNG paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim_r, sim_p = summary["_sim"]
    written = []
    for key, unit, meas_all, sim_all in (("range_m", "range [m]", table.range_m, sim_r),
                                         ("rss_dbm", "RSS [dBm]", table.rss_dbm, sim_p)):  # fmt: skip
        names = list(summary["classes"])
        fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.6), squeeze=False)
        for ax, name in zip(axes[0], names, strict=True):
            b = summary["classes"][name]["bins"]
            x = np.array([(r["lo_m"] + r["hi_m"]) / 2 for r in b])
            for tag, dx, style in (("measured", -0.06, "o-"), ("simulated", 0.06, "s--")):
                mu = np.array(
                    [np.nan if r[f"{key}_mean_{tag}"] is None else r[f"{key}_mean_{tag}"] for r in b]
                )
                sd = np.array([np.nan if r[f"{key}_std_{tag}"] is None else r[f"{key}_std_{tag}"] for r in b])
                ax.errorbar(x + dx, mu, yerr=sd, fmt=style, capsize=3, ms=4, label=f"{tag} (mean ± σ)")
            if key == "range_m":
                ax.plot(x, x, ":", color="grey", label="true distance")
            ax.set(title=name, xlabel="true distance [m]", ylabel=unit)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=8)
        fig.suptitle(f"{summary['profile']}: measured vs simulated {unit}")
        fig.tight_layout()
        p = out_dir / f"mean_sigma_{key}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True, sharex=True)
        for ax, vals, title in ((axes[0], meas_all, "measured"), (axes[1], sim_all, "simulated")):
            for c in range(3):
                m = (table.link_class == c) & np.isfinite(vals)
                if m.any():
                    ax.scatter(table.true_dist_m[m], vals[m], s=3, alpha=0.3, color=LINK_CLASS_COLOURS[c],
                               label=LINK_CLASS_NAMES[c])  # fmt: skip
            ax.set(title=f"{title} ({summary['profile']})", xlabel="true distance [m]", ylabel=unit)
            ax.grid(alpha=0.3)
        axes[0].legend(markerscale=4, fontsize=8)
        fig.tight_layout()
        p = out_dir / f"scatter_{key}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written
