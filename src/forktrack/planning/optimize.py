"""Anchor placement: greedy selection from candidates, then CMA-ES refinement (docs/planning.md).

Problem: choose K new anchor positions from a candidate set 𝒞 (:mod:`.candidates`), keeping the
F fixed anchors, to minimise an objective of :mod:`.objective` over the work-area points.

1. **Greedy** on a coarse subset of 𝒞: every candidate's link terms to every work-area point are
   traced once (the tracer's link classes: LOS, NLOS-soft, NLOS-hard with its bounce path, OUT);
   K times, the candidate whose addition gives the lowest objective is added (all candidates are
   scored at once: the terms of a layout are sums over its anchors).
2. **CMA-ES** (the ``cma`` package) over the 2K continuous coordinates (x, y) of the new anchors,
   started at the greedy layout with step σ₀ = 4 × the candidate spacing. Each sample is decoded by
   snapping every anchor to its nearest point of the fine candidate set (so every evaluated layout
   is mountable), traced afresh and scored; a layout that puts two anchors on one point is
   charged +1 per duplicate. The budget is a fixed number of evaluations set from the problem size
   (:func:`cma_budget`), never from the wall clock, so the same seed gives the same layout.

The best layout seen (greedy's included) is returned. Every scored layout is remembered, so
:func:`diverse_top` can hand the next-best *distinct* layouts to a filter campaign
(``forktrack place``'s selection step): layouts are distinct when their Hausdorff distance
(the farthest any anchor of one is from the nearest anchor of the other) is at least
``min_separation_m`` — shifting one anchor by a candidate step does not make a new layout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .bound import link_weights
from .links import trace_in_range
from .objective import link_terms, score
from .site import Site, tags_at

LINK_BUDGET = 3.0e7  #: traced links the CMA-ES phase may spend (budget = this / links per layout)
MIN_EVALS, MAX_EVALS = 120, 800
SIGMA0 = 0.2  #: initial CMA-ES step, as a fraction of the building's larger side


@dataclass
class PlacementProblem:
    site: Site
    eval_xy: np.ndarray  #: (M, 2) work-area points [m]
    fixed_xyz: np.ndarray  #: (F, 3) anchors that stay [m]
    fine: np.ndarray  #: (C, 3) candidate points [m]
    coarse: np.ndarray  #: indices into ``fine`` used by the greedy phase
    objective: str
    spacing_m: float
    evaluations: int = field(default=0)
    history: dict = field(default_factory=dict)  #: sorted index tuple → score of every layout scored

    def terms(self, anchors_xyz: np.ndarray) -> np.ndarray:
        """(10, M, A) link terms of the anchors ``anchors_xyz`` to the work-area points."""
        s = self.site
        links = trace_in_range(
            s.scene,
            tags_at(s, self.eval_xy),
            anchors_xyz,
            soft_max_thickness_m=s.soft_max_thickness_m,
            max_range_m=s.profile.max_range_m,
        )
        return link_terms(links, link_weights(links, s.profile))

    def score_of(self, new_idx: np.ndarray) -> float:
        """Objective of the fixed anchors plus the fine candidates ``new_idx``."""
        self.evaluations += 1
        anchors = np.concatenate([self.fixed_xyz, self.fine[new_idx]])
        value = float(score(self.objective, self.terms(anchors).sum(axis=2)))
        value += float(len(new_idx) - len(set(new_idx.tolist())))
        self.history[tuple(sorted(int(i) for i in new_idx))] = value
        return value


def greedy(problem: PlacementProblem, k: int) -> np.ndarray:
    """K indices into ``problem.fine`` chosen greedily from ``problem.coarse``."""
    cand = problem.terms(problem.fine[problem.coarse])  # (10, M, C)
    base = (
        problem.terms(problem.fixed_xyz).sum(axis=2)
        if problem.fixed_xyz.shape[0]
        else np.zeros(cand.shape[:2])
    )
    chosen: list[int] = []
    for _ in range(k):
        values = np.asarray(score(problem.objective, base[:, :, None] + cand))
        values[chosen] = np.inf
        best = int(np.argmin(values))  # ties: the first candidate in the set's order
        if len(chosen) == k - 1:  # the last round scored a complete layout per candidate
            for c in np.flatnonzero(np.isfinite(values)):
                key = tuple(sorted(int(problem.coarse[i]) for i in (*chosen, int(c))))
                problem.history.setdefault(key, float(values[c]))
        chosen.append(best)
        base = base + cand[:, :, best]
    return problem.coarse[np.array(chosen, dtype=np.int64)]


def cma_budget(problem: PlacementProblem, k: int) -> int:
    links = problem.eval_xy.shape[0] * (problem.fixed_xyz.shape[0] + k)
    return int(np.clip(LINK_BUDGET / max(links, 1), MIN_EVALS, MAX_EVALS))


def refine_cma(
    problem: PlacementProblem, start: np.ndarray, seed: int, max_evals: int
) -> tuple[np.ndarray, float]:
    """CMA-ES from the layout ``start`` (indices into fine); returns (best indices, best score)."""
    import cma

    tree = cKDTree(problem.fine[:, :2])
    xmin, ymin, xmax, ymax = problem.site.bounds
    scale = max(xmax - xmin, ymax - ymin)
    lo = np.tile([xmin, ymin], len(start))
    x0 = (problem.fine[start, :2].ravel() - lo) / scale  # normalised coordinates in [0, 1]

    def decode(x: np.ndarray) -> np.ndarray:
        return tree.query((lo + np.asarray(x) * scale).reshape(-1, 2))[1]

    best_idx, best = np.asarray(start), problem.score_of(np.asarray(start))
    sigma0 = SIGMA0
    opts = {"seed": int(seed), "maxfevals": max_evals, "bounds": [0.0, 1.0], "verbose": -9, "tolfun": 1e-7}
    es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
    while not es.stop():
        xs = es.ask()
        values = []
        for x in xs:
            idx = decode(x)
            v = problem.score_of(idx)
            values.append(v)
            if v < best:
                best, best_idx = v, idx
        es.tell(xs, values)
    return best_idx, best


def hausdorff_m(a_xy: np.ndarray, b_xy: np.ndarray) -> float:
    """Hausdorff distance [m] between two sets of anchor positions (P, 2) and (Q, 2)."""
    d = np.hypot(*(a_xy[:, None, :] - b_xy[None, :, :]).transpose(2, 0, 1))
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def diverse_top(
    problem: PlacementProblem, count: int, min_separation_m: float
) -> list[tuple[np.ndarray, float]]:
    """Up to ``count`` scored layouts (indices into ``fine``, score), best first, each at least
    ``min_separation_m`` (Hausdorff, module docstring) from every better one kept."""
    kept: list[tuple[np.ndarray, float]] = []
    for key, value in sorted(problem.history.items(), key=lambda kv: (kv[1], kv[0])):
        if len(kept) == count:
            break
        idx = np.array(key, dtype=np.int64)
        xy = problem.fine[idx, :2]
        if all(hausdorff_m(xy, problem.fine[k, :2]) >= min_separation_m for k, _ in kept):
            kept.append((idx, value))
    return kept
