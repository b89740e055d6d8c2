"""The results table is pinned: a fixed campaign must reproduce its stored cells.

``tests/data/campaign-regression.json`` holds every cell (pooled MAE and its 95 % CI, per scenario
and configuration) of a small fixed campaign: the paper's scenarios A and B × its three sensor
configurations × :data:`RUNS` replays of the reporting seed 2019 (the README's campaign, fewer
replays). Each recomputed MAE must lie within half its stored CI half-width of the stored value:
a change of a model or a default that moves a cell by a statistically visible amount fails here,
and changing a model means regenerating the file in the same commit, with the reason:

    FORKTRACK_UPDATE_REGRESSION=1 uv run pytest tests/test_results_table.py

The slow variant does the same for the full ``forktrack paper`` campaign (100 replays;
``tests/data/paper-table.json``, the numbers the README's table shows).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from forktrack.campaign import run_campaign
from forktrack.commands.campaign import PAPER_CONFIGS, PAPER_SCENARIOS

DATA = Path(__file__).parent / "data"
RUNS = 6
SEED = 2019
UPDATE = os.environ.get("FORKTRACK_UPDATE_REGRESSION") == "1"


def _cells(runs: int, workers: int) -> dict:
    res = run_campaign(PAPER_SCENARIOS, runs=runs, configs=PAPER_CONFIGS, seed=SEED, workers=workers)
    out = {}
    for name, sr in res.scenarios.items():
        out[name] = {}
        for c in PAPER_CONFIGS:
            s = sr.config_summary(c)
            out[name][c] = {"mae_m": s["mae_m"], "mae_ci95_m": list(s["mae_ci95_m"])}
    return {"seed": SEED, "runs": runs, "configs": list(PAPER_CONFIGS), "scenarios": out}


def _check(path: Path, runs: int, workers: int) -> None:
    got = _cells(runs, workers)
    if UPDATE:
        path.write_text(json.dumps(got, indent=2) + "\n")
        pytest.skip(f"regenerated {path.name}")
    stored = json.loads(path.read_text())
    assert (stored["seed"], stored["runs"], stored["configs"]) == (SEED, runs, list(PAPER_CONFIGS))
    assert set(stored["scenarios"]) == set(got["scenarios"])
    bad = []
    for name, row in stored["scenarios"].items():
        for c, cell in row.items():
            lo, hi = cell["mae_ci95_m"]
            tol = max(0.25 * (hi - lo), 1e-6)  # half the CI half-width
            new = got["scenarios"][name][c]["mae_m"]
            if abs(new - cell["mae_m"]) > tol:
                bad.append(f"{name} {c}: {new:.4f} m, stored {cell['mae_m']:.4f} ± {tol:.4f} m")
    assert not bad, "results table moved (regenerate with the reason if intended): " + "; ".join(bad)


def test_small_campaign_reproduces_stored_cells():
    _check(DATA / "campaign-regression.json", RUNS, workers=2)


@pytest.mark.slow
def test_paper_campaign_reproduces_stored_table():
    _check(DATA / "paper-table.json", 100, workers=2)
