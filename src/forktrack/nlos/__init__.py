"""Link-level NLOS identification (issue 6, part 1): per-range features from what a device reports
(RSS, first-path power, their difference, the range), a LOS / NLOS-soft / NLOS-hard classifier
trained on real data with grouped cross-validation, its safe JSON file format, the simulator's
first-path power curve, and the classifier evidence of the locator's ``cls`` strategy
(docs/nlos.md, "Link classifier")."""

from .evaluate import classification_summary, confusion, roc_curve
from .features import ALL_FEATURES, FEATURE_SETS, feature_matrix, table_features
from .fpcurve import FirstPathCurve, default_fp_curve, fit_fp_curve, load_fp_curve, save_fp_curve
from .model import CLASSES, NlosModel, default_model, load_model, save_model, train

__all__ = [
    "ALL_FEATURES",
    "CLASSES",
    "FEATURE_SETS",
    "FirstPathCurve",
    "NlosModel",
    "classification_summary",
    "confusion",
    "default_fp_curve",
    "default_model",
    "feature_matrix",
    "fit_fp_curve",
    "load_fp_curve",
    "load_model",
    "roc_curve",
    "save_fp_curve",
    "save_model",
    "table_features",
    "train",
]
