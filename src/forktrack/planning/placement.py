"""``place`` as a library call: build the placement problem of a scenario and solve it.

Work area (``area``): ``route`` — the scenario's noise-free route sampled at the UWB rate (so
every point weighs as much time as the forklift spends there, as the campaign's MAE does);
``floor`` — every free floor cell of size ``cell_m``. Candidates come from
:mod:`.candidates`; the greedy phase uses at most :data:`MAX_GREEDY` of them (every k-th).
Besides the best layout, :func:`place` returns up to ``alternatives`` − 1 runners-up, each at
least :data:`ALTERNATIVE_SEPARATION_M` (Hausdorff) from every better one, for the filter
campaign of ``forktrack place`` to choose from (:func:`.optimize.diverse_top`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ForktrackError
from ..scenario import LoadedScenario
from ..sensors import sample_indices
from ..simulation import anchors_of, nominal_truth
from .candidates import MOUNTS, candidate_points, default_height
from .grid import check_cell, floor_grid
from .objective import OBJECTIVES, objective_parts
from .objective import score as score_fn
from .optimize import PlacementProblem, cma_budget, diverse_top, greedy, hausdorff_m, refine_cma
from .site import site_of

MAX_GREEDY = 400  #: candidates scored by the greedy phase
ALTERNATIVE_SEPARATION_M = 1.0  #: runners-up differ from better layouts by at least this [m]
AREAS = ("route", "floor")


@dataclass(frozen=True)
class PlacementRequest:
    anchors: int | None = None  #: replace the layout by N anchors
    add: int | None = None  #: keep the layout, add K anchors
    mount: str = "walls"
    height_m: float | None = None
    objective: str = "mean"
    seed: int = 0
    area: str = "route"
    cell_m: float = 0.5
    spacing_m: float = 0.25
    alternatives: int = 1  #: layouts returned: the best and up to this − 1 distinct runners-up

    def check(self) -> int:
        """Validate the options; return K, the number of anchors to place."""
        if (self.anchors is None) == (self.add is None):
            raise ForktrackError("give exactly one of --anchors N or --add K", field="--anchors")
        k, opt = (self.anchors, "--anchors") if self.add is None else (self.add, "--add")
        if not isinstance(k, int) or k < 1:
            raise ForktrackError(f"must be an integer >= 1, got {k!r}", field=opt)
        if self.objective not in OBJECTIVES:
            raise ForktrackError(
                f"must be one of {', '.join(OBJECTIVES)}, got {self.objective!r}", field="--objective"
            )
        if self.area not in AREAS:
            raise ForktrackError(f"must be one of {', '.join(AREAS)}, got {self.area!r}", field="--area")
        if self.height_m is not None and not (math.isfinite(self.height_m) and self.height_m > 0):
            raise ForktrackError(f"must be a finite height > 0 m, got {self.height_m!r}", field="--height")
        check_cell(self.cell_m)
        check_cell(self.spacing_m, "--spacing")
        if self.seed < 0:
            raise ForktrackError(f"must be >= 0, got {self.seed}", field="--seed")
        if not isinstance(self.alternatives, int) or self.alternatives < 1:
            raise ForktrackError(f"must be an integer >= 1, got {self.alternatives!r}", field="--select-top")
        return k


@dataclass(frozen=True)
class Placement:
    fixed_xyz: np.ndarray
    new_xyz: np.ndarray
    candidates: np.ndarray
    height_m: float | None
    greedy_score: float
    score: float  #: the objective of ``new_xyz``
    best_score: float  #: the lowest objective found (``score`` unless a campaign chose otherwise)
    original_score: float  #: the objective of the scenario's own layout
    original: dict  #: objective parts of the scenario's layout on the work area
    after: dict  #: the same for the proposed layout
    evaluations: int
    route_xy: np.ndarray
    #: the best layout and its distinct runners-up: dicts new_xyz (K, 3), score, parts; best first
    alternatives: list


def work_area(loaded: LoadedScenario, site, area: str, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(work-area points (M, 2), route points (R, 2)) [m]."""
    scn = loaded.scenario
    truth = nominal_truth(loaded)
    rows = sample_indices(len(truth), scn.simulation.step_hz, scn.sensors.uwb.rate_hz)
    route = np.column_stack([truth.x_m[rows], truth.y_m[rows]])
    if area == "route":
        return route, route
    return floor_grid(site.scene, site.bounds, cell_m).free_xy(), route


def cma_seed(seed: int) -> int:
    """A positive 31-bit seed for ``cma`` (which reads 0 as 'seed from the clock')."""
    return int(np.random.SeedSequence(seed).generate_state(1)[0] % (2**31 - 2)) + 1


def place(loaded: LoadedScenario, req: PlacementRequest) -> Placement:
    k = req.check()
    scn = loaded.scenario
    site = site_of(scn)
    existing = anchors_of(scn).positions()
    is_csv = req.mount not in MOUNTS
    height = None if is_csv else (req.height_m or default_height(req.mount, site.scene, existing[:, 2]))
    fine = candidate_points(req.mount, site.scene, site.bounds, height or 0.0, req.spacing_m)
    if fine.shape[0] < k:
        raise ForktrackError(
            f"{k} anchors asked for but the mount offers only {fine.shape[0]} candidate positions",
            field="--mount",
        )
    step = max(1, math.ceil(fine.shape[0] / MAX_GREEDY))
    fixed = existing if req.add is not None else np.zeros((0, 3))
    eval_xy, route = work_area(loaded, site, req.area, req.cell_m)
    prob = PlacementProblem(
        site, eval_xy, fixed, fine, np.arange(0, fine.shape[0], step), req.objective, req.spacing_m * step
    )
    start = greedy(prob, k)
    g_score = prob.score_of(start)
    best, score = refine_cma(prob, start, cma_seed(req.seed), cma_budget(prob, k))
    if g_score <= score:
        best, score = start, g_score
    runners = [
        (idx, v)
        for idx, v in diverse_top(prob, req.alternatives, ALTERNATIVE_SEPARATION_M)
        if hausdorff_m(fine[idx, :2], fine[best, :2]) >= ALTERNATIVE_SEPARATION_M
    ]
    alternatives = [
        {
            "new_xyz": fine[idx],
            "score": v,
            "parts": objective_parts(prob.terms(np.concatenate([fixed, fine[idx]])).sum(axis=2)),
        }
        for idx, v in [(best, score), *runners][: req.alternatives]
    ]
    after = alternatives[0]["parts"]
    orig_sums = prob.terms(existing).sum(axis=2)
    return Placement(
        fixed_xyz=fixed,
        new_xyz=fine[best],
        candidates=fine,
        height_m=height,
        greedy_score=g_score,
        score=score,
        best_score=score,
        original_score=float(score_fn(req.objective, orig_sums)),
        original=objective_parts(orig_sums),
        after=after,
        evaluations=prob.evaluations,
        route_xy=route,
        alternatives=alternatives,
    )
