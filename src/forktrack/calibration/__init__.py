"""Range calibration per anchor: the model and its files (model.py), estimation from a recording
with truth (fit.py). ``range_true = (range − offset_m) / scale``."""

from .fit import FitOptions, fit_calibration, huber_line
from .model import AnchorCalibration, RangeCalibration, read_calibration, write_calibration

__all__ = [
    "AnchorCalibration",
    "FitOptions",
    "RangeCalibration",
    "fit_calibration",
    "huber_line",
    "read_calibration",
    "write_calibration",
]
