"""Per-link persistent offsets: the two-level (random-effects) channel model of a profile.

A static anchor–tag placement does not scatter its rangings about the class curve with the
curve's full spread: it sits at its own bias (its multipath is fixed) and scatters a few cm about
that. For link class c, path length L [m] and apparent distance L' = max(L + μ_c(L), 0)
(:mod:`.profile`), the two-level model is

    r   = max(L' + τ_c(L') Q_c(u) + σ_w,c z_r, 0)       τ_c² = max(σ_c(L')² − σ_w,c², 0)     [m]
    rss = P_c(L') + s_c ℓ + τ_P,c(L') Q^P_c(u) + σ_wP,c z_p                               [dBm]

with z_r, z_p ~ N(0, 1) drawn per ranging, and u ∈ (0, 1) per *link*, persistent: u = Φ(z(x)) for a
stationary unit Gaussian random field z of the tag position x per anchor
(:class:`forktrack.sensors.link_field.LinkField`), so the offset is reproducible from the seed and
spatially consistent (correlation exp(−|Δx|² / (2 λ²)), λ = :attr:`LinkOffsetModel.correlation_m`).
σ_c(L') is the profile's range σ curve: the spread of a *new* placement about the class curve
(fitted on out-of-group residuals), which the two-level model splits into the between-placement
part τ_c (persistent) and the within-placement σ_w,c (pooled, one-way ANOVA), so the marginal
spread of a link stays σ_c(L') and only its correlation in time changes. Q_c is the empirical
quantile function of the training placements' standardised offsets ζ_i = b̂_i / τ_c(L_i) (b̂_i
out-of-group mean residuals, :mod:`.link_fit`; rescaled to unit RMS): sorted values at plotting
positions p_i = (i − ½)/n, linear in between, constant beyond — a non-parametric random-effect
shape (no Gaussian assumed, the data's outliers are kept) on the fitted heteroscedastic scale.
The RSS terms are the same with the RSS σ curve. ℓ [dB] is the traced path's interaction loss and
s_c [dB/dB] the RSS slope over it (0 where not fitted).

Stored in the profile YAML under ``link_offsets`` (optional; profiles without it, like the built-in
gtec ones, draw every ranging independently with σ_c(L'), as the paper).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ProfileError

CLASS_KEYS = ("los", "nlos_soft", "nlos_hard")
_CLASS_FIELDS = ("effects", "within_sigma_m", "rss_effects", "rss_within_sigma_db", "rss_loss_slope")


def between_sigma(total_sigma: np.ndarray, within_sigma: float) -> np.ndarray:
    """τ = √max(σ² − σ_w², 0): the persistent part of a total spread σ (element-wise)."""
    return np.sqrt(np.maximum(np.asarray(total_sigma, dtype=float) ** 2 - within_sigma**2, 0.0))


def quantile_map(values: tuple[float, ...] | np.ndarray, u: np.ndarray) -> np.ndarray:
    """Q(u) of the empirical distribution of ``values``: sorted values at p_i = (i − ½)/n, linear in
    between, constant outside [p_1, p_n]. One value: that value everywhere."""
    v = np.sort(np.asarray(values, dtype=float))
    p = (np.arange(v.size) + 0.5) / v.size
    return np.interp(np.asarray(u, dtype=float), p, v)


@dataclass(frozen=True)
class ClassLinkOffsets:
    """Two-level model of one link class (units in the names; see the module docstring)."""

    effects: tuple[float, ...]  #: the training placements' standardised range offsets ζ_i, sorted
    within_sigma_m: float  #: pooled within-placement range σ [m]
    rss_effects: tuple[float, ...]  #: the placements' standardised RSS offsets, sorted
    rss_within_sigma_db: float  #: pooled within-placement RSS σ [dB]
    rss_loss_slope: float = 0.0  #: s_c: RSS change per dB of interaction loss [dB/dB]

    def __post_init__(self) -> None:
        for name in ("effects", "rss_effects"):
            v = tuple(sorted(float(x) for x in getattr(self, name)))
            if not v or not all(np.isfinite(v)):
                raise ProfileError("must be a non-empty list of finite numbers", field=name)
            object.__setattr__(self, name, v)
        for name in ("within_sigma_m", "rss_within_sigma_db", "rss_loss_slope"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, int | float) or not np.isfinite(x):
                raise ProfileError(f"must be a finite number, got {x!r}", field=name)
            object.__setattr__(self, name, float(x))
        if self.within_sigma_m < 0 or self.rss_within_sigma_db < 0:
            raise ProfileError("σ must be ≥ 0", field="within_sigma_m")


@dataclass(frozen=True)
class LinkOffsetModel:
    """Per-class :class:`ClassLinkOffsets` (keys of :data:`CLASS_KEYS`; classes without one keep
    the independent draws) and the field's correlation length λ [m]."""

    correlation_m: float
    classes: tuple[tuple[str, ClassLinkOffsets], ...]

    def __post_init__(self) -> None:
        c = self.correlation_m
        if isinstance(c, bool) or not isinstance(c, int | float) or not (np.isfinite(c) and c > 0):
            raise ProfileError(f"must be a number > 0, got {c!r}", field="link_offsets.correlation_m")
        object.__setattr__(self, "correlation_m", float(c))
        items = tuple(dict(self.classes).items())
        for k, _ in items:
            if k not in CLASS_KEYS:
                raise ProfileError(f"unknown class {k!r} (allowed: {', '.join(CLASS_KEYS)})",
                                   field="link_offsets.classes")  # fmt: skip
        object.__setattr__(self, "classes", items)

    def of_class(self, code: int) -> ClassLinkOffsets | None:
        """The model of LinkClass code ``code`` (0..2), or None."""
        return dict(self.classes).get(CLASS_KEYS[code]) if 0 <= code < 3 else None


def link_offsets_to_dict(model: LinkOffsetModel) -> dict[str, Any]:
    """Plain mapping for the profile YAML."""

    def plain(v: Any) -> Any:
        return list(v) if isinstance(v, tuple) else v

    classes = {k: {f: plain(getattr(m, f)) for f in _CLASS_FIELDS} for k, m in model.classes}
    return {"correlation_m": model.correlation_m, "classes": classes}


def link_offsets_from_dict(doc: Any) -> LinkOffsetModel:
    """Validate the ``link_offsets`` mapping of a profile file."""
    if not isinstance(doc, Mapping) or set(doc) != {"correlation_m", "classes"}:
        raise ProfileError("must be a mapping with keys correlation_m and classes", field="link_offsets")
    if not isinstance(doc["classes"], Mapping):
        raise ProfileError("must be a mapping of class → model", field="link_offsets.classes")
    out = []
    for key, m in doc["classes"].items():
        where = f"link_offsets.classes.{key}"
        if not isinstance(m, Mapping):
            raise ProfileError("must be a mapping", field=where)
        unknown = set(m) - set(_CLASS_FIELDS)
        missing = set(_CLASS_FIELDS[:4]) - set(m)
        if unknown or missing:
            raise ProfileError(f"unknown keys {sorted(unknown)} / missing keys {sorted(missing)}",
                               field=where)  # fmt: skip
        try:
            out.append((key, ClassLinkOffsets(**m)))
        except ProfileError as e:
            raise ProfileError(e.reason, field=f"{where}.{e.field}") from None
        except (TypeError, ValueError) as e:
            raise ProfileError(f"not a list of numbers: {e}", field=where) from None
    return LinkOffsetModel(correlation_m=doc["correlation_m"], classes=tuple(out))
