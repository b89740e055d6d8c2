"""Classification statistics of the link classifier: accuracy, confusion matrix, per-class
precision / recall, one-vs-rest ROC curves and AUC (computed here in numpy, checked against
scikit-learn in the tests), and the ROC figure."""

from __future__ import annotations

from typing import Any

import numpy as np

from .model import CLASSES


def confusion(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """3×3 counts, rows = true class, columns = predicted class (rows with pred < 0 skipped)."""
    m = np.zeros((3, 3), np.int64)
    ok = (pred >= 0) & (y >= 0) & (y < 3)
    np.add.at(m, (y[ok], pred[ok]), 1)
    return m


def roc_curve(pos: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(FPR, TPR, AUC) of a binary problem; ties handled as one threshold (trapezoid AUC)."""
    order = np.argsort(-score, kind="mergesort")
    s, p = score[order], pos[order].astype(float)
    distinct = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]
    tp = np.cumsum(p)[distinct]
    fp = (distinct + 1) - tp
    P, N = p.sum(), len(p) - p.sum()
    tpr = np.r_[0.0, tp / P] if P else np.full(len(tp) + 1, np.nan)
    fpr = np.r_[0.0, fp / N] if N else np.full(len(fp) + 1, np.nan)
    auc = float(np.trapezoid(tpr, fpr)) if P and N else float("nan")
    return fpr, tpr, auc


def classification_summary(y: np.ndarray, proba: np.ndarray) -> dict[str, Any]:
    """Statistics of probabilities ``proba`` (n, 3) against true classes ``y``; rows with NaN
    probabilities count as unclassified (in ``unclassified``, not in the statistics)."""
    y = np.asarray(y, np.int64)
    proba = np.asarray(proba, float)
    ok = np.all(np.isfinite(proba), axis=1)
    y, proba = y[ok], proba[ok]
    pred = np.argmax(proba, axis=1) if len(y) else np.zeros(0, np.int64)
    cm = confusion(y, pred)
    out: dict[str, Any] = {
        "rows": len(y),
        "unclassified": int((~ok).sum()),
        "accuracy": float(np.mean(pred == y)) if len(y) else None,
        "balanced_accuracy": None,
        "classes": list(CLASSES),
        "confusion_matrix": cm.tolist(),
        "per_class": {},
        "roc_auc_ovr": {},
    }
    recalls = []
    for c, name in enumerate(CLASSES):
        tp = cm[c, c]
        prec = tp / cm[:, c].sum() if cm[:, c].sum() else None
        rec = tp / cm[c].sum() if cm[c].sum() else None
        if rec is not None:
            recalls.append(rec)
        _, _, auc = roc_curve(y == c, proba[:, c])
        out["per_class"][name] = {
            "support": int(cm[c].sum()),
            "precision": None if prec is None else float(prec),
            "recall": None if rec is None else float(rec),
        }
        out["roc_auc_ovr"][name] = None if np.isnan(auc) else auc
    aucs = [v for v in out["roc_auc_ovr"].values() if v is not None]
    out["roc_auc_ovr"]["macro"] = float(np.mean(aucs)) if aucs else None
    out["balanced_accuracy"] = float(np.mean(recalls)) if recalls else None
    return out


def roc_figure(y: np.ndarray, proba: np.ndarray, title: str):
    """One-vs-rest ROC curves of the three classes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = np.all(np.isfinite(proba), axis=1)
    fig, ax = plt.subplots(figsize=(4.5, 4.2))
    for c, name in enumerate(CLASSES):
        fpr, tpr, auc = roc_curve(y[ok] == c, proba[ok, c])
        ax.plot(fpr, tpr, label=f"{name} vs rest (AUC {auc:.3f})")
    ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("false-positive rate")
    ax.set_ylabel("true-positive rate")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.01)
    fig.tight_layout()
    return fig
