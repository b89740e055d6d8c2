"""``forktrack score``: score any trajectory file against truth by the real-log rule.

The estimate is a CSV trajectory ``t_s,x_m,y_m[,yaw_rad]`` (extra columns are ignored: a
``locate`` estimate.csv, or another system's output such as the Hanyang authors' estimates);
the truth likewise. The reference span is the range log's span when ``--ranges`` is given (else
the truth's span). Rule ``truth-stamps`` (:mod:`forktrack.evaluation`): the estimate
interpolated at every truth stamp in the overlap; heading only when both files carry yaw.
The result is written as ``score.json`` (``kind: forktrack-score``), which ``forktrack compare``
reads beside campaign summaries and locate.json files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..evaluation import SCORE_KIND, TRUTH_STAMPS, EvaluationResult, Track, score
from ..io.atomic import atomic_write_text
from ..io.log_readers import LogReport, read_ranges_csv, read_truth_csv


def score_files(estimate: Path, truth: Path, ranges: Path | None = None, *, label: str | None = None) -> dict:
    """Score the trajectory file ``estimate`` against ``truth``; returns the score.json document."""
    est = read_truth_csv(estimate, report=LogReport())
    tru = read_truth_csv(truth, report=LogReport())
    span = None
    if ranges is not None:
        r, _ = read_ranges_csv(ranges)
        span = (float(np.min(r.t_s)), float(np.max(r.t_s)))
    yaw = est.yaw_rad if np.all(np.isfinite(est.yaw_rad)) else None
    scored = score(Track(est.t_s, est.x_m, est.y_m, yaw), tru, rule=TRUTH_STAMPS, span_s=span)
    result = EvaluationResult.of(scored, config=label)
    inputs = {
        "estimate": str(estimate),
        "truth": str(truth),
        "ranges": None if ranges is None else str(ranges),
    }
    return result.as_document(SCORE_KIND, inputs=inputs)


def score_to_file(
    estimate: Path, truth: Path, ranges: Path | None, out: Path | None, *, label: str | None
) -> dict:
    """:func:`score_files`, written atomically to ``out`` when given."""
    doc = score_files(estimate, truth, ranges, label=label)
    if out is not None:
        atomic_write_text(out, json.dumps(doc, indent=2) + "\n")
    return doc
