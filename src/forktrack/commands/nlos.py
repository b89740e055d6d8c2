"""`forktrack nlos train | evaluate | fp-curve | transfer` (docs/nlos.md, "Link classifier")."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..io.atomic import atomic_write_text


def _atomic_json(doc: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def _need_sklearn(what: str) -> None:
    try:
        import sklearn  # noqa: F401
    except ImportError:  # pragma: no cover - only without the `fit` extra
        raise DataError(f"`nlos {what}` needs scikit-learn: pip install 'forktrack[fit]'") from None


def read_data(data: Sequence[str | Path]):
    from ..channel.datasets import read_all

    return read_all(list(data))


def train_to_file(
    data: Sequence[str | Path], out: Path, *, seed: int = 0, folds: int = 5, feature_set: str = "full"
) -> dict[str, Any]:
    """Read the data sets, choose and fit the classifier (grouped CV), save it; return a report
    with the chosen candidate's cross-validated statistics."""
    from ..nlos import classification_summary, save_model, train

    _need_sklearn("train")
    if out.suffix.lower() != ".json":
        raise DataError("the model file must end in .json", field="--out")
    table = read_data(data)
    model, rep = train(table, seed=seed, folds=folds, feature_set=feature_set)
    save_model(model, out)
    cv = classification_summary(rep["y"], rep["oof"])
    return {"model": str(out), "info": model.info, "cv": cv}


def evaluate_to_dir(
    model_path: str | Path, data: Sequence[str | Path], out: Path, *, seed: int = 0, folds: int = 5
) -> dict[str, Any]:
    """Statistics of a model on data sets: ``as_trained`` (the model as saved, applied to the
    data — in-sample if the data are its training data) and, with scikit-learn installed,
    ``cross_validated`` (the model's kind and hyper-parameters refitted in grouped CV folds on the
    data: the honest estimate). Writes summary.json and roc.png/svg (of the CV predictions when
    available)."""
    from ..nlos import classification_summary, load_model
    from ..nlos.evaluate import roc_figure
    from ..nlos.model import fit_candidate, group_folds
    from ..report.figures import save_figure

    model = load_model(model_path)
    table = read_data(data)
    from ..nlos.features import finite_rows, table_features

    X = table_features(table, model.features)
    ok = finite_rows(X)
    if not ok.any():
        raise DataError("no row has all the model's features")
    X, y, groups = X[ok], np.asarray(table.link_class, np.int64)[ok], np.asarray(table.group)[ok]
    summary: dict[str, Any] = {
        "model": str(model_path),
        "kind": model.kind,
        "features": list(model.features),
        "rows": len(y),
        "dropped_rows": int((~ok).sum()),
        "as_trained": classification_summary(y, model.predict_proba(X)),
    }
    proba_fig, label = summary["as_trained"], "as trained"
    oof = None
    try:
        import sklearn  # noqa: F401

        have_sk = True
    except ImportError:  # pragma: no cover
        have_sk = False
    if have_sk and len(np.unique(groups)) >= folds and len(np.unique(y)) == 3:
        hp = dict(model.info.get("chosen", {}).get("hyper", {}))
        if not hp:
            hp = (
                {"C": model.params.get("C", 1.0)}
                if model.kind == "logistic"
                else {k: model.params[k] for k in ("n_estimators", "max_depth", "learning_rate")}
            )
        oof = np.zeros((len(y), 3))
        for tr, te in group_folds(y, groups, folds, seed):
            oof[te] = fit_candidate(model.kind, hp, X[tr], y[tr], model.features, seed).predict_proba(X[te])
        summary["cross_validated"] = {
            "folds": folds,
            "seed": seed,
            "grouping": "set-up (data-set group)",
            **classification_summary(y, oof),
        }
        label = f"grouped {folds}-fold CV"
    del proba_fig
    fig = roc_figure(y, oof if oof is not None else model.predict_proba(X), f"NLOS classifier ROC ({label})")
    paths = save_figure(fig, out / "roc")
    summary["figures"] = [p.name for p in paths]
    _atomic_json(summary, out / "summary.json")
    return summary


def fp_curve_to_file(
    data: Sequence[str | Path], out: Path, *, bin_m: float = 2.0, min_rows: int = 100
) -> Any:
    from ..nlos import fit_fp_curve, save_fp_curve

    curve = fit_fp_curve(read_data(data), bin_m=bin_m, min_rows=min_rows)
    save_fp_curve(curve, out)
    return curve


def simulated_features(run) -> tuple[np.ndarray, np.ndarray]:
    """(features in ALL_FEATURES order, truth classes) of a simulated run's range rows."""
    from ..nlos import feature_matrix

    r = run.ranges
    return feature_matrix(r.rss_dbm, run.fp_dbm, r.range_m), np.asarray(r.link_class, np.int64)


def transfer_summary(
    scenarios: Sequence[str], *, runs: int, seed: int, model_path: str | None = None
) -> dict:
    """Accuracy of the classifier on simulated ranges against the truth ``link_class``, per
    scenario, on the campaign's replays (same seed tree as ``forktrack campaign``)."""
    from ..campaign import run_seed_sequence
    from ..nlos import ALL_FEATURES, classification_summary, default_model, load_model
    from ..scenario import load_scenario
    from ..simulation import simulate_run

    model = load_model(model_path) if model_path else default_model()
    cols = [ALL_FEATURES.index(f) for f in model.features]
    out: dict[str, Any] = {"model": model_path or "default", "runs": runs, "seed": seed, "scenarios": {}}
    for s in scenarios:
        loaded = load_scenario(s)
        Xs, ys = [], []
        for r in range(runs):
            run = simulate_run(loaded, run_seed_sequence(seed, loaded.name, r))
            X, y = simulated_features(run)
            Xs.append(X[:, cols])
            ys.append(y)
        X, y = np.concatenate(Xs), np.concatenate(ys)
        out["scenarios"][loaded.name] = classification_summary(y, model.predict_proba(X))
    return out
