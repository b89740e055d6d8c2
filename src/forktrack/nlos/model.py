"""The link classifier (LOS / NLOS-soft / NLOS-hard), its training and its file format.

Models (candidates, chosen by grouped cross-validation in :func:`train`):

* ``logistic`` — multinomial logistic regression on standardised features (``C`` ∈ {0.1, 1, 10});
* ``gbdt`` — gradient-boosted regression trees, softmax over three raw scores (scikit-learn
  ``GradientBoostingClassifier`` with ``init="zero"``: raw_k(x) = η Σ_stages tree_{s,k}(x)).

Selection: ``StratifiedGroupKFold`` over the data set's groups (one anchor–tag placement per
Kolakowski file, so the repeats of a placement are never on both sides of a fold), shuffled with the
seed; the candidate with the lowest pooled out-of-fold log loss wins (the probabilities feed the
filter, so calibration matters, not only accuracy); it is refitted on all rows.

File format (``format: forktrack-nlos-model``, ``version: 1``), JSON: the feature list, the
model kind and its parameters as plain numbers — scaler mean/scale and coefficients, or every
tree's arrays (feature, threshold, left, right, value) — and the training range of each feature
(``clip_low`` / ``clip_high``: inputs are clamped to it, so a model never extrapolates).
Prediction is re-implemented here in numpy
(:meth:`NlosModel.predict_proba`), so loading a model never unpickles code (joblib/pickle files
execute arbitrary code on load) and does not need scikit-learn; the file is diff-able and its
predictions are bit-stable across scikit-learn versions. The training provenance (data hash,
seed, CV scores) is stored with it.
"""

from __future__ import annotations

import functools
import json
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError
from ..io.atomic import atomic_write_text
from .features import FEATURE_SETS, finite_rows, table_features

FORMAT_TAG = "forktrack-nlos-model"
FORMAT_VERSION = 1
CLASSES = ("los", "nlos_soft", "nlos_hard")
KINDS = ("logistic", "gbdt")


def _softmax(z: np.ndarray) -> np.ndarray:
    z = z - np.max(z, axis=1, keepdims=True)
    e = np.exp(z)
    return e / np.sum(e, axis=1, keepdims=True)


@dataclass(frozen=True, eq=False)
class NlosModel:
    """A trained link classifier. ``params`` holds plain lists (see the module docstring)."""

    kind: str
    features: tuple[str, ...]
    params: dict[str, Any]
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise DataError(f"unknown model kind {self.kind!r}; known: {', '.join(KINDS)}", field="kind")
        object.__setattr__(self, "features", tuple(self.features))
        try:
            self._check()
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise DataError(f"invalid {self.kind} parameters: {e}", field="params") from None

    def _check(self) -> None:
        nf = len(self.features)
        p = self.params
        if self.kind == "logistic":
            coef = np.asarray(p["coef"], float)
            ok = (
                coef.shape == (3, nf)
                and np.asarray(p["intercept"], float).shape == (3,)
                and np.asarray(p["mean"], float).shape == (nf,)
                and np.asarray(p["scale"], float).shape == (nf,)
            )
            if not ok:
                raise ValueError("shapes do not match the feature list")
            if not np.all(np.asarray(p["scale"], float) > 0):
                raise ValueError("scale must be > 0")
        else:
            if not float(p["learning_rate"]) > 0:
                raise ValueError("learning_rate must be > 0")
            for stage in p["trees"]:
                if len(stage) != 3:
                    raise ValueError("each stage needs 3 trees (one per class)")
                for t in stage:
                    n = len(t["value"])
                    for k in ("feature", "threshold", "left", "right"):
                        if len(t[k]) != n:
                            raise ValueError(f"tree array {k} has {len(t[k])} nodes, value {n}")
                    f = np.asarray(t["feature"], int)
                    if np.any(f >= nf):
                        raise ValueError("tree uses a feature index beyond the feature list")
        if "clip_low" in p and not (len(p["clip_low"]) == len(p["clip_high"]) == nf):
            raise ValueError("clip bounds do not match the feature list")

    # ------------------------------------------------------------ prediction
    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """(n, 3) class probabilities (LOS, NLOS-soft, NLOS-hard); rows with a non-finite feature
        get NaN (the locator then treats the range as unclassified)."""
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != len(self.features):
            raise DataError(f"features have shape {X.shape}, model expects (n, {len(self.features)})")
        out = np.full((X.shape[0], 3), np.nan)
        ok = finite_rows(X)
        Xo = X[ok]
        if "clip_low" in self.params:
            Xo = np.clip(
                Xo, np.asarray(self.params["clip_low"], float), np.asarray(self.params["clip_high"], float)
            )
        if self.kind == "logistic":
            p = self.params
            z = (Xo - np.asarray(p["mean"])) / np.asarray(p["scale"])
            raw = z @ np.asarray(p["coef"]).T + np.asarray(p["intercept"])
        else:
            raw = np.zeros((Xo.shape[0], 3))
            lr = float(self.params["learning_rate"])
            for stage in self.params["trees"]:
                for k, t in enumerate(stage):
                    raw[:, k] += lr * _tree_predict(t, Xo)
        out[ok] = _softmax(raw)
        return out

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Most probable class code (0 LOS, 1 NLOS-soft, 2 NLOS-hard); −1 where unclassified."""
        p = self.predict_proba(X)
        ok = np.all(np.isfinite(p), axis=1)
        out = np.full(p.shape[0], -1, dtype=np.int64)
        out[ok] = np.argmax(p[ok], axis=1)
        return out

    # ------------------------------------------------------------ file format
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT_TAG,
            "version": FORMAT_VERSION,
            "classes": list(CLASSES),
            "features": list(self.features),
            "kind": self.kind,
            "params": self.params,
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, doc: Any, *, file: str | None = None) -> NlosModel:
        if not isinstance(doc, dict) or doc.get("format") != FORMAT_TAG:
            raise DataError(f"not a {FORMAT_TAG} file", file=file)
        if doc.get("version") != FORMAT_VERSION:
            raise DataError(
                f"unsupported version {doc.get('version')!r} (expected {FORMAT_VERSION})", file=file
            )
        if list(doc.get("classes", [])) != list(CLASSES):
            raise DataError(f"classes must be {list(CLASSES)}", file=file, field="classes")
        try:
            return cls(
                str(doc["kind"]), tuple(doc["features"]), dict(doc["params"]), dict(doc.get("info", {}))
            )
        except KeyError as e:
            raise DataError(f"missing key {e}", file=file) from None
        except DataError as e:
            raise DataError(e.reason, file=file, field=e.field) from None


def _tree_predict(t: dict[str, Any], X: np.ndarray) -> np.ndarray:
    feat = np.asarray(t["feature"], np.int64)
    thr = np.asarray(t["threshold"], float)
    left = np.asarray(t["left"], np.int64)
    right = np.asarray(t["right"], np.int64)
    val = np.asarray(t["value"], float)
    node = np.zeros(X.shape[0], np.int64)
    rows = np.arange(X.shape[0])
    for _ in range(len(val)):
        inner = left[node] >= 0
        if not inner.any():
            break
        f = np.where(inner, feat[node], 0)
        go_left = X[rows, f] <= thr[node]
        node = np.where(inner, np.where(go_left, left[node], right[node]), node)
    return val[node]


def save_model(model: NlosModel, path: str | os.PathLike) -> None:
    """Write the model JSON atomically."""
    atomic_write_text(path, json.dumps(model.to_dict(), indent=1, allow_nan=False) + "\n")


def load_model(path: str | os.PathLike) -> NlosModel:
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError("model file not found", file=p) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read model JSON: {e}", file=p) from None
    return NlosModel.from_dict(doc, file=str(p))


DEFAULT_MODEL_FILE = "kolakowski-2018-apartment-nlos-model.json"


def shipped_json(filename: str) -> tuple[Any, str]:
    """A JSON document shipped in ``forktrack/data/nlos/`` and its resource path (for messages)."""
    res = resources.files("forktrack") / "data" / "nlos" / filename
    return json.loads(res.read_text(encoding="utf-8")), str(res)


@functools.cache
def default_model() -> NlosModel:
    """The shipped model (trained on the whole Kolakowski apartment set, seed 0; data/nlos/README.md)."""
    doc, where = shipped_json(DEFAULT_MODEL_FILE)
    return NlosModel.from_dict(doc, file=where)


# ---------------------------------------------------------------- training

#: candidate grid: (kind, hyper-parameters)
CANDIDATES: tuple[tuple[str, dict[str, Any]], ...] = (
    ("logistic", {"C": 0.01}),
    ("logistic", {"C": 0.1}),
    ("logistic", {"C": 1.0}),
    ("logistic", {"C": 10.0}),
    ("gbdt", {"n_estimators": 60, "max_depth": 2, "learning_rate": 0.1}),
    ("gbdt", {"n_estimators": 100, "max_depth": 3, "learning_rate": 0.1}),
)


def _sk_estimator(kind: str, hp: dict[str, Any], seed: int):
    if kind == "logistic":
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        return make_pipeline(StandardScaler(), LogisticRegression(C=hp["C"], max_iter=2000))
    from sklearn.ensemble import GradientBoostingClassifier

    return GradientBoostingClassifier(init="zero", random_state=seed, subsample=1.0, **hp)


def _export(kind: str, est, features: tuple[str, ...]) -> dict[str, Any]:
    if kind == "logistic":
        sc, lr = est.steps[0][1], est.steps[1][1]
        if list(lr.classes_) != [0, 1, 2]:
            raise DataError("training data must contain all three classes")
        return {
            "mean": sc.mean_.tolist(),
            "scale": sc.scale_.tolist(),
            "coef": lr.coef_.tolist(),
            "intercept": lr.intercept_.tolist(),
            "C": lr.C,
        }
    if list(est.classes_) != [0, 1, 2]:
        raise DataError("training data must contain all three classes")
    trees = []
    for stage in est.estimators_:
        trees.append(
            [
                {
                    "feature": [int(v) for v in t.tree_.feature],
                    "threshold": [float(v) for v in t.tree_.threshold],
                    "left": [int(v) for v in t.tree_.children_left],
                    "right": [int(v) for v in t.tree_.children_right],
                    "value": [float(v) for v in t.tree_.value[:, 0, 0]],
                }
                for t in stage
            ]
        )
    return {
        "learning_rate": float(est.learning_rate),
        "n_estimators": int(est.n_estimators),
        "max_depth": int(est.max_depth),
        "trees": trees,
    }


def fit_candidate(
    kind: str, hp: dict[str, Any], X: np.ndarray, y: np.ndarray, features, seed: int
) -> NlosModel:
    est = _sk_estimator(kind, hp, seed).fit(X, y)
    params = _export(kind, est, tuple(features))
    params["clip_low"] = np.min(X, axis=0).tolist()  # inputs are clamped to the training range
    params["clip_high"] = np.max(X, axis=0).tolist()
    return NlosModel(kind, tuple(features), params)


def group_folds(
    y: np.ndarray, groups: np.ndarray, folds: int, seed: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(train, test) index pairs of a stratified, grouped, shuffled K-fold: no group on both sides."""
    from sklearn.model_selection import StratifiedGroupKFold

    n_groups = len(np.unique(groups))
    if n_groups < folds:
        raise DataError(f"{n_groups} set-ups (groups) are fewer than the {folds} CV folds")
    cv = StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed)
    return list(cv.split(np.zeros(len(y)), y, groups))


def _log_loss(y: np.ndarray, p: np.ndarray) -> float:
    return float(-np.mean(np.log(np.clip(p[np.arange(len(y)), y], 1e-15, 1.0))))


def prepare(table, feature_set: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...], int]:
    """(X, y, groups, features, dropped rows) of a measurement table; rows with a NaN feature dropped."""
    if feature_set not in FEATURE_SETS:
        raise DataError(
            f"unknown feature set {feature_set!r}; known: {', '.join(FEATURE_SETS)}", field="features"
        )
    features = FEATURE_SETS[feature_set]
    X = table_features(table, features)
    ok = finite_rows(X)
    if not ok.any():
        raise DataError("no row has all features (RSS and first-path power are needed)")
    y = np.asarray(table.link_class, np.int64)[ok]
    missing = [CLASSES[c] for c in range(3) if not np.any(y == c)]
    if missing:
        raise DataError(f"training data has no rows of class(es) {', '.join(missing)}")
    return X[ok], y, np.asarray(table.group)[ok], features, int((~ok).sum())


def cross_validate(X, y, groups, features, folds: int, seed: int, candidates=CANDIDATES) -> dict[str, Any]:
    """Out-of-fold probabilities of every candidate; returns the scores and the best's predictions."""
    splits = group_folds(y, groups, folds, seed)
    results = []
    for kind, hp in candidates:
        oof = np.zeros((len(y), 3))
        for tr, te in splits:
            oof[te] = fit_candidate(kind, hp, X[tr], y[tr], features, seed).predict_proba(X[te])
        results.append(
            {
                "kind": kind,
                "hyper": hp,
                "cv_log_loss": _log_loss(y, oof),
                "cv_accuracy": float(np.mean(np.argmax(oof, 1) == y)),
                "oof": oof,
            }
        )
    best = min(range(len(results)), key=lambda i: (results[i]["cv_log_loss"], i))
    return {"splits": splits, "results": results, "best": best}


def train(
    table, *, seed: int = 0, folds: int = 5, feature_set: str = "full", candidates=CANDIDATES
) -> tuple[NlosModel, dict[str, Any]]:
    """Choose a candidate by grouped CV, refit it on all rows. Returns (model, CV report) where the
    report has the out-of-fold probabilities ``oof`` and labels ``y`` of the chosen candidate."""
    X, y, groups, features, dropped = prepare(table, feature_set)
    cv = cross_validate(X, y, groups, features, folds, seed, candidates)
    b = cv["results"][cv["best"]]
    model = fit_candidate(b["kind"], b["hyper"], X, y, features, seed)
    prov = [dict(p) for p in getattr(table, "provenance", ())]
    info = {
        "seed": seed,
        "folds": folds,
        "feature_set": feature_set,
        "rows": len(y),
        "dropped_rows": dropped,
        "groups": len(np.unique(groups)),
        "selection": "pooled out-of-fold log loss, StratifiedGroupKFold",
        "chosen": {"kind": b["kind"], "hyper": b["hyper"]},
        "candidates": [
            {k: r[k] for k in ("kind", "hyper", "cv_log_loss", "cv_accuracy")} for r in cv["results"]
        ],
        "data": [{k: p.get(k) for k in ("source", "sha256", "rows", "range_column")} for p in prov],
        "licence": "trained on data under CC BY 4.0 (see data/nlos/README.md for attribution)",
    }
    model = NlosModel(model.kind, model.features, model.params, info)
    report = {"oof": b["oof"], "y": y, "groups": groups, "splits": cv["splits"], "info": info}
    return model, report
