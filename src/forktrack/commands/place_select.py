"""``forktrack place``'s selection step: the filter chooses among the optimiser's best layouts.

The objective (docs/planning.md) is a first-order, per-point model of the filter's error: it sees
the NLOS-hard bounce bias and the detection probability, but not the filter's dynamics (the lag
with which a bias that ends keeps pulling the estimate, coasting through a spin, nonlinearity of
a metres-large bounce excess). Near the optimum, layouts that the objective cannot tell apart can
differ in MAE. So the optimiser hands over its best layout and up to ``top − 1`` distinct
runners-up (:func:`forktrack.planning.optimize.diverse_top`), each is replayed ``runs`` times
(configuration ``uwb``, the campaign seed tree, seed ``seed``, the scenario's own name so that
replay r of every layout shares its actuation noise: the comparison is paired), and the layout
with the lowest mean MAE wins; a tie keeps the better objective, and a campaign whose MAE is not
finite (a diverged filter) never wins.

The selection seed defaults to the scenario's campaign seed + 2: not the validation seed (+1),
so the validation judges the winner on replays it was not chosen on (no winner's curse), and
never the campaign seed that reported figures use.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import yaml

from ..campaign import run_campaign


def _campaign(path: str, runs: int, seed: int) -> tuple[dict, list[float]]:
    sr = next(iter(run_campaign([path], runs=runs, configs=["uwb"], seed=seed).scenarios.values()))
    return sr.config_summary("uwb"), [r.configs["uwb"].metrics.mae_m for r in sr.runs]


def campaign_maes(loaded, data: dict | None, runs: int, seed: int) -> tuple[dict, list[float]]:
    """(``uwb`` summary, per-run MAEs [m]) of the scenario ``data`` replayed under the name of
    ``loaded`` (the same seed tree per replay as the original scenario); ``None``: the original."""
    if data is None:
        return _campaign(str(loaded.path), runs, seed)
    copy = dict(data, name=loaded.scenario.name)
    if loaded.scenario.route.log is not None:
        copy["route"] = dict(copy["route"], log=str(loaded.resolve(loaded.scenario.route.log).resolve()))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "layout.yaml"
        path.write_text(yaml.safe_dump(copy, sort_keys=False), encoding="utf-8")
        return _campaign(str(path), runs, seed)


def select_layout(loaded, pl, data_of, runs: int, seed: int):
    """(placement with the chosen layout first, selection report). ``data_of(placement)`` gives
    the scenario data of a placement's layout."""
    rows, best = [], None
    for rank, alt in enumerate(pl.alternatives):
        cand = dataclasses.replace(pl, new_xyz=alt["new_xyz"], score=alt["score"], after=alt["parts"])
        summary, _ = campaign_maes(loaded, data_of(cand), runs, seed)
        mae = float(summary["mae_m"]) if math.isfinite(summary["mae_m"]) else math.inf
        rows.append(
            {
                "rank": rank,
                "objective": round(alt["score"], 6),
                "mae_m": round(mae, 6) if math.isfinite(mae) else None,
                "new_anchors": [[round(float(v), 4) for v in p] for p in alt["new_xyz"]],
            }
        )
        if best is None or mae < best[0]:
            best = (mae, rank, cand)
    chosen = best[2]
    others = [a for i, a in enumerate(pl.alternatives) if i != best[1]]
    chosen = dataclasses.replace(chosen, alternatives=[pl.alternatives[best[1]], *others])
    return chosen, {"config": "uwb", "runs": runs, "seed": seed, "chosen_rank": best[1], "layouts": rows}
