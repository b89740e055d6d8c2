"""First-path power model of the simulator: per class c, FP − RSS ~ N(μ_c(r), σ_c(r)²) [dB] vs the
reported range r, clamped at ≤ 0 dB (the first path cannot carry more power than the whole
received signal).

The curve is a per-class binned fit (:func:`fit_fp_curve`: bins of ``bin_m`` metres over the range,
mean and standard deviation of FP − RSS per bin with at least ``min_rows`` rows; bins with fewer
rows copy the nearest filled bin), evaluated by linear interpolation between bin centres (clamped
at the ends). The shipped curve ``data/nlos/kolakowski-2018-apartment-fp-curve.json`` was fitted on
the whole kolakowski-2018-apartment set (EVK1000 / DW1000, channel 2, CC BY 4.0, Kolakowski et al.;
``forktrack nlos fp-curve ../shared/data/kolakowski-2018-apartment --out FILE`` reproduces it).
The gtec profiles have no first-path curve, so it is the simulator's default
(:func:`forktrack.sensors.uwb.simulate_first_path`).

File format: JSON, ``format: forktrack-fp-curve``, ``version: 1``, ``centres_m`` and per class
``mean_db``, ``sigma_db``, ``rows`` (lists as long as ``centres_m``), and ``provenance``.
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..io.atomic import atomic_write_text
from .model import CLASSES, shipped_json

FORMAT_TAG = "forktrack-fp-curve"
FORMAT_VERSION = 1
DEFAULT_FP_CURVE_FILE = "kolakowski-2018-apartment-fp-curve.json"


@dataclass(frozen=True, eq=False)
class FirstPathCurve:
    centres_m: np.ndarray  #: (n,) bin centres [m], increasing
    mean_db: np.ndarray  #: (3, n) mean FP − RSS [dB] per class
    sigma_db: np.ndarray  #: (3, n) standard deviation [dB]
    rows: np.ndarray  #: (3, n) data rows behind each bin (0 = copied from the nearest bin)
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = np.asarray(self.centres_m, float)
        n = c.shape[0]
        if c.ndim != 1 or n < 1 or np.any(np.diff(c) <= 0) or not np.all(np.isfinite(c)):
            raise DataError(
                "centres_m must be a non-empty increasing list of finite numbers", field="centres_m"
            )
        for k in ("mean_db", "sigma_db", "rows"):
            a = np.asarray(getattr(self, k), float)
            if a.shape != (3, n) or not np.all(np.isfinite(a)):
                raise DataError(f"must be 3 finite lists of {n} numbers", field=k)
            object.__setattr__(self, k, a)
        if np.any(self.sigma_db < 0):
            raise DataError("σ must be >= 0", field="sigma_db")
        object.__setattr__(self, "centres_m", c)

    def sample(self, link_class: np.ndarray, range_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(μ, σ) [dB] of FP − RSS at (class, range), element-wise."""
        lc = np.asarray(link_class, np.int64)
        r = np.asarray(range_m, float)
        mu = np.zeros(np.broadcast(lc, r).shape)
        sd = np.zeros_like(mu)
        lc, r = np.broadcast_arrays(lc, r)
        for c in range(3):
            m = lc == c
            if m.any():
                mu[m] = np.interp(r[m], self.centres_m, self.mean_db[c])
                sd[m] = np.interp(r[m], self.centres_m, self.sigma_db[c])
        return mu, sd

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_TAG,
            "version": FORMAT_VERSION,
            "centres_m": self.centres_m.tolist(),
            "classes": {
                name: {
                    "mean_db": self.mean_db[c].tolist(),
                    "sigma_db": self.sigma_db[c].tolist(),
                    "rows": [int(v) for v in self.rows[c]],
                }
                for c, name in enumerate(CLASSES)
            },
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, doc: Any, *, file: str | None = None) -> FirstPathCurve:
        if not isinstance(doc, dict) or doc.get("format") != FORMAT_TAG:
            raise DataError(f"not a {FORMAT_TAG} file", file=file)
        if doc.get("version") != FORMAT_VERSION:
            raise DataError(f"unsupported version {doc.get('version')!r}", file=file)
        try:
            cl = doc["classes"]
            tabs = {k: [cl[name][k] for name in CLASSES] for k in ("mean_db", "sigma_db", "rows")}
            return cls(
                np.asarray(doc["centres_m"], float), **tabs, provenance=dict(doc.get("provenance", {}))
            )
        except (KeyError, TypeError, ValueError) as e:
            raise DataError(f"invalid first-path curve: {e!r}", file=file) from None
        except DataError as e:
            raise DataError(e.reason, file=file, field=e.field) from None


def fit_fp_curve(
    table, *, bin_m: float = 1.0, min_rows: int = 30, max_range_m: float | None = None
) -> FirstPathCurve:
    """Per-class binned mean / σ of FP − RSS vs the reported range (module docstring)."""
    d = np.asarray(table.fp_dbm, float) - np.asarray(table.rss_dbm, float)
    r = np.asarray(table.range_m, float)
    ok = np.isfinite(d) & np.isfinite(r) & (r >= 0)
    if not ok.any():
        raise DataError("no row has RSS, first-path power and range")
    if not bin_m > 0:
        raise DataError(f"bin must be > 0, got {bin_m}", field="bin")
    top = float(max_range_m) if max_range_m is not None else float(np.max(r[ok]))
    nb = max(1, int(np.ceil(top / bin_m)))
    centres = (np.arange(nb) + 0.5) * bin_m
    mean = np.zeros((3, nb))
    sig = np.zeros((3, nb))
    rows = np.zeros((3, nb), np.int64)
    lc = np.asarray(table.link_class, np.int64)
    b = np.minimum((r / bin_m).astype(np.int64), nb - 1)
    for c in range(3):
        m = ok & (lc == c)
        if m.sum() < min_rows:
            raise DataError(f"class {CLASSES[c]} has {int(m.sum())} usable rows, need >= {min_rows}")
        filled = []
        for i in range(nb):
            s = m & (b == i)
            if s.sum() >= min_rows:
                mean[c, i], sig[c, i], rows[c, i] = d[s].mean(), d[s].std(ddof=1), s.sum()
                filled.append(i)
        if not filled:  # all bins thin: one pooled bin value
            mean[c], sig[c] = d[m].mean(), d[m].std(ddof=1)
            continue
        for i in range(nb):
            if rows[c, i] == 0:
                j = min(filled, key=lambda k: (abs(k - i), k))
                mean[c, i], sig[c, i] = mean[c, j], sig[c, j]
    prov = {
        "fit": "per-class binned mean/std of fp_dbm - rss_dbm vs range_m",
        "bin_m": bin_m,
        "min_rows": min_rows,
        "data": [
            {k: p.get(k) for k in ("source", "sha256", "rows", "range_column")}
            for p in getattr(table, "provenance", ())
        ],
        "licence": "derived from kolakowski-2018-apartment, CC BY 4.0, M. Kolakowski (2021), "
        "doi:10.5281/zenodo.4742391",
    }
    return FirstPathCurve(centres, mean, sig, rows, prov)


def save_fp_curve(curve: FirstPathCurve, path: str | os.PathLike) -> None:
    atomic_write_text(path, json.dumps(curve.to_dict(), indent=1, allow_nan=False) + "\n")


def load_fp_curve(path: str | os.PathLike) -> FirstPathCurve:
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read first-path curve: {e}", file=p) from None
    return FirstPathCurve.from_dict(doc, file=str(p))


@functools.cache
def default_fp_curve() -> FirstPathCurve:
    """The shipped Kolakowski first-path curve (module docstring)."""
    doc, where = shipped_json(DEFAULT_FP_CURVE_FILE)
    return FirstPathCurve.from_dict(doc, file=where)
