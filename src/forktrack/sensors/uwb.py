"""UWB two-way ranging: traced links → a :class:`~forktrack.streams.RangeStream`.

Semantics of the 2020 gtec_uwb_plugin (paper §3), per cycle n and anchor m with propagation path
length L [m] (the direct tag–anchor distance for LOS / NLOS-soft, the single-bounce path for
NLOS-hard) and class c from the link tracer:

    L'   = max(L + μ_c(L), 0)                 apparent distance (the NLOS-hard offset μ is 0)
    r    = max(L' + σ_c(L') · z_r, 0)         range [m],   z_r ~ N(0, 1)
    rss  = P_c(L') + σ_P,c(L') · z_p          RSS [dBm],   z_p ~ N(0, 1)

and no measurement when c is OUT, or L > max_range_m, or rss < min_power_dbm (when the profile
has a minimum power). The range is clamped at 0 m because a DW1000 time of flight cannot be
negative; the clamp only bites for very short links with large spread.

The profile is duck-typed (``forktrack.channel.ChannelProfile`` or a test fake): attributes
``min_power_dbm: float | None`` and ``max_range_m: float``, and ``curves(link_class, d_m) ->
(offset_m, range_sigma_m, rss_mean_dbm, rss_sigma_db)`` evaluated element-wise.

First-path power (:func:`simulate_first_path`, issue 6) is drawn separately, from its own
generator, so adding it changed none of the range / RSS draws.

Two-level model (profiles with ``link_offsets``, :mod:`forktrack.channel.link_offsets`, and a
caller that passes ``link_z``, the per-link persistent field values of
:class:`~forktrack.sensors.link_field.LinkField`): for the classes the model covers, σ_c(L')·z_r
becomes τ_c(L')·Q_c(Φ(z_link)) + σ_w,c·z_r (τ² = σ² − σ_w²: the same marginal spread, split into
a persistent and a per-ranging part) and the RSS likewise, plus s_c·ℓ, with ℓ the
traced interaction loss (``loss_db``, 0 when not given) — a persistent offset per link plus
per-ranging noise. Without ``link_z`` (or without the block) every ranging is drawn independently.

Reproducibility: the two standard normals (z_r, z_p) are drawn for all N×M links in one call,
whatever the classes are, so cutting or adding a link never shifts another link's draws.
"""

from __future__ import annotations

import numpy as np

from ..anchor_ids import as_id_array
from ..streams import LinkClass, RangeStream

_OUT = int(LinkClass.OUT)


def apparent_distance(profile, link_class: np.ndarray, path_m: np.ndarray) -> np.ndarray:
    """L' = max(L + μ_c(L), 0) [m], element-wise.

    The same formula as ``forktrack.channel.apparent_distance``; kept in this one helper so the
    channel package's version can replace it. ``link_class`` must not contain OUT and ``path_m``
    must be finite (the caller substitutes placeholders and masks those links afterwards).
    """
    offset_m = np.asarray(profile.curves(link_class, path_m)[0], dtype=float)
    return np.maximum(path_m + offset_m, 0.0)


def _check_shapes(t_cycle_s, anchor_ids, link_class, path_m) -> tuple[int, int]:
    if t_cycle_s.ndim != 1 or anchor_ids.ndim != 1:
        raise ValueError("t_cycle_s and anchor_ids must be 1-D")
    n, m = t_cycle_s.shape[0], anchor_ids.shape[0]
    for name, a in (("link_class", link_class), ("path_m", path_m)):
        if a.shape != (n, m):
            raise ValueError(f"{name} has shape {a.shape}, expected (cycles, anchors) = {(n, m)}")
    return n, m


def _two_level(model, lc: np.ndarray, link_z: np.ndarray, loss_db: np.ndarray | None, z: np.ndarray,
               sigmas: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(range, RSS) spread terms: σ·z (independent draws), replaced for the classes ``model``
    covers by τ(L')·Q(Φ(z_link)) + σ_w·z (+ s·ℓ for the RSS); ``sigmas`` the curves' σ at L'."""
    from scipy.special import ndtr

    from ..channel.link_offsets import between_sigma, quantile_map

    sig_r, sig_p = sigmas
    rng_term, rss_term = sig_r * z[0], sig_p * z[1]
    u = ndtr(np.asarray(link_z, dtype=float))
    loss = np.zeros(lc.shape) if loss_db is None else np.nan_to_num(np.asarray(loss_db, float), nan=0.0)
    for code in range(3):
        m = model.of_class(code)
        sel = lc == code
        if m is None or not sel.any():
            continue
        tau_r = between_sigma(sig_r[sel], m.within_sigma_m)
        tau_p = between_sigma(sig_p[sel], m.rss_within_sigma_db)
        rng_term[sel] = tau_r * quantile_map(m.effects, u[0][sel]) + m.within_sigma_m * z[0][sel]
        rss_term[sel] = (tau_p * quantile_map(m.rss_effects, u[1][sel]) + m.rss_within_sigma_db * z[1][sel]
                         + m.rss_loss_slope * loss[sel])  # fmt: skip
    return rng_term, rss_term


def _draw_links(profile, lc: np.ndarray, path_m: np.ndarray, rng: np.random.Generator,
                link_z: np.ndarray | None = None, loss_db: np.ndarray | None = None):  # fmt: skip
    """Noisy (range_m, rss_dbm) for every link (placeholders where OUT / NaN), and the usable mask."""
    usable = (lc != _OUT) & np.isfinite(path_m)
    lc_eval = np.where(usable, lc, int(LinkClass.LOS))  # the curves never see OUT or NaN
    path_eval = np.where(usable, path_m, 1.0)
    z = rng.standard_normal((2, *lc.shape))  # drawn for all links: independent of cuts
    d_app = apparent_distance(profile, lc_eval, path_eval)
    _, sigma_m, rss_mean, rss_sigma = profile.curves(lc_eval, d_app)
    sigmas = (np.maximum(np.asarray(sigma_m, float), 0.0), np.maximum(np.asarray(rss_sigma, float), 0.0))
    spread = (sigmas[0] * z[0], sigmas[1] * z[1])
    model = getattr(profile, "link_offsets", None)
    if model is not None and link_z is not None:
        if np.shape(link_z) != (2, *lc.shape):
            raise ValueError(f"link_z has shape {np.shape(link_z)}, expected {(2, *lc.shape)}")
        spread = _two_level(model, np.where(usable, lc, _OUT), link_z, loss_db, z, sigmas)
    range_m = np.maximum(d_app + spread[0], 0.0)
    rss_dbm = np.asarray(rss_mean, float) + spread[1]
    keep = usable & (path_eval <= float(profile.max_range_m))
    if profile.min_power_dbm is not None:
        keep &= rss_dbm >= float(profile.min_power_dbm)
    return range_m, rss_dbm, keep


def simulate_ranges(
    t_cycle_s: np.ndarray,
    anchor_ids: np.ndarray,
    link_class: np.ndarray,
    path_m: np.ndarray,
    profile,
    rng: np.random.Generator,
    *,
    first_seq: int = 0,
    t_link_s: np.ndarray | None = None,
    link_z: np.ndarray | None = None,
    loss_db: np.ndarray | None = None,
) -> RangeStream:
    """Simulate the UWB ranges of N ranging cycles to M anchors (module docstring for the model).

    Parameters: ``t_cycle_s`` (N,) cycle stamps [s]; ``anchor_ids`` (M,) anchor ids (str or int);
    ``link_class`` (N, M) :class:`LinkClass` codes from the tracer; ``path_m`` (N, M) path lengths
    [m], NaN where OUT; ``profile`` a channel profile; ``rng`` this sensor's generator.

    Returns a RangeStream ordered by cycle, then by the order of ``anchor_ids``. ``seq`` is
    ``first_seq + n`` for cycle n, shared by its ranges; cycles without any range still consume
    their number. ``link_class`` is the true class of the link (a truth column).
    With ``t_link_s`` (N, M) (the round-robin schedule), range (n, j) is stamped ``t_link_s[n, j]``
    and numbered ``seq = first_seq + n·M + j``: every range is its own measurement.
    Negative σ values from a profile are clamped to 0. ``link_z`` (2, N, M): the persistent
    per-link field values (range, RSS) of the two-level model, ``loss_db`` (N, M) the traced
    interaction loss [dB] (module docstring); both ignored by profiles without ``link_offsets``.
    """
    t_cycle_s = np.asarray(t_cycle_s, dtype=float)
    anchor_ids = as_id_array(anchor_ids)
    lc = np.asarray(link_class).astype(np.int64)
    path_m = np.asarray(path_m, dtype=float)
    _check_shapes(t_cycle_s, anchor_ids, lc, path_m)
    range_m, rss_dbm, keep = _draw_links(profile, lc, path_m, rng, link_z, loss_db)
    rows, cols = np.nonzero(keep)  # row-major: cycle, then anchor order
    if t_link_s is not None:  # round robin: each range at its own slot, its own seq
        return RangeStream(
            t_s=np.asarray(t_link_s, float)[rows, cols],
            anchor_id=anchor_ids[cols],
            range_m=range_m[rows, cols],
            rss_dbm=rss_dbm[rows, cols],
            seq=(int(first_seq) + rows * lc.shape[1] + cols).astype(np.int64),
            link_class=lc[rows, cols],
        )
    return RangeStream(
        t_s=t_cycle_s[rows],
        anchor_id=anchor_ids[cols],
        range_m=range_m[rows, cols],
        rss_dbm=rss_dbm[rows, cols],
        seq=(int(first_seq) + rows).astype(np.int64),
        link_class=lc[rows, cols],
    )


def simulate_first_path(
    ranges: RangeStream,
    anchor_ids: np.ndarray,
    n_cycles: int,
    fp_curve,
    rng: np.random.Generator,
    *,
    profile=None,
    first_seq: int = 0,
    links_per_seq: int = 1,
) -> np.ndarray:
    """First-path power [dBm] of every range row (issue 6: the NLOS classifier's feature):

        fp = min(rss + μ_c(r) + σ_c(r) · z_f, rss)      z_f ~ N(0, 1)

    with the row's true class c and reported range r; ``fp_curve.sample(c, r) -> (μ, σ)`` [dB]
    (:class:`forktrack.nlos.FirstPathCurve`). If ``profile`` has a ``fp_power_offset_db`` table,
    its value replaces μ (the profile's own mean FP − RSS), σ still comes from ``fp_curve``.
    Round-robin ranges (seq = first_seq + n·M + j) give ``links_per_seq`` = M.
    The clamp keeps FP ≤ RSS. One normal is drawn for each of the N×M links, as for the ranges, so
    the draw of a link does not depend on which other links were measured. ``rng`` must be a
    generator of its own (the run's ``uwb_fp`` seed child): the range and RSS draws stay unchanged."""
    anchor_ids = as_id_array(anchor_ids)
    z = rng.standard_normal((int(n_cycles), anchor_ids.shape[0]))
    if len(ranges) == 0:
        return np.zeros(0)
    order = np.argsort(anchor_ids, kind="stable")
    cols = order[np.searchsorted(anchor_ids[order], ranges.anchor_id)]
    rows = (np.asarray(ranges.seq, np.int64) - int(first_seq)) // int(links_per_seq)
    lc = np.asarray(ranges.link_class, np.int64)
    lc_eval = np.where((lc >= 0) & (lc <= 2), lc, int(LinkClass.LOS))
    mu, sd = fp_curve.sample(lc_eval, ranges.range_m)
    if profile is not None and getattr(profile, "fp_power_offset_db", None) is not None:
        mu = np.asarray(profile.lookup("fp_power_offset_db", lc_eval, ranges.range_m), float)
    rss = np.asarray(ranges.rss_dbm, float)
    return np.minimum(rss + mu + np.maximum(sd, 0.0) * z[rows, cols], rss)
