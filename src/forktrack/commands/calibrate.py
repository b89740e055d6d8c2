"""``forktrack calibrate``: per-anchor range offset and scale from a recording with truth.

Reads a range log, its anchors and a truth trajectory (docs/logs.md), fits
:func:`forktrack.calibration.fit_calibration` and writes the calibration (YAML or CSV by the
output's extension) atomically; nothing is written when any anchor is refused.
"""

from __future__ import annotations

from pathlib import Path

from ..calibration import FitOptions, RangeCalibration, fit_calibration, write_calibration
from ..errors import ForktrackError
from ..io.run_dir import read_streams


def calibrate(
    ranges: Path, anchors: Path, truth: Path, out: Path, *, tag_z_m: float | None, min_rows: int = 30
) -> RangeCalibration:
    if tag_z_m is None:
        raise ForktrackError("give the tag height z̄ above the anchors' zero [m]", field="--tag-z")
    if min_rows < 3:
        raise ForktrackError(f"must be at least 3, got {min_rows}", field="--min-rows")
    inputs = read_streams(anchors, ranges, truth_path=truth)
    cal = fit_calibration(
        inputs.ranges, inputs.anchors, inputs.truth, FitOptions(tag_z_m, min_rows), source=str(ranges)
    )
    cal.fit["ranges"] = str(ranges)
    write_calibration(cal, out)
    return cal
