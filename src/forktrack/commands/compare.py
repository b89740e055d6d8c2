"""``forktrack compare``: result files side by side (as evo_res does for evo's results).

A RESULT is a file, or a directory holding one, of one of the kinds forktrack writes:

- a campaign ``summary.json`` (``kind: forktrack-campaign``): one row per scenario × configuration,
  pooled statistics over the runs;
- a ``locate.json`` (``kind: forktrack-locate``) of a run located with truth: one row;
- a ``score.json`` (``kind: forktrack-score``, from ``forktrack score``): one row.

Each row gives the evaluation rule, n (scored instants), coverage, planar RMSE / MAE / p50 / p95 /
max [m] and the heading MAE [rad] where there is one. Rows scored under different rules are
flagged: their numbers do not measure the same thing. Anything else — a missing file, a file that
is not JSON, a JSON document of another kind, a locate.json without metrics — is a
:class:`~forktrack.errors.DataError` naming the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import DataError
from ..evaluation import SCORE_KIND
from .locate import LOCATE_KIND

CAMPAIGN_KIND = "forktrack-campaign"
#: file names looked for, in order, when a RESULT is a directory
RESULT_FILES = ("summary.json", "locate.json", "score.json")
COLUMNS = (
    "result",
    "config",
    "rule",
    "n",
    "coverage",
    "RMSE [m]",
    "MAE [m]",
    "p50 [m]",
    "p95 [m]",
    "max [m]",
    "heading MAE [rad]",
)


@dataclass(frozen=True)
class Row:
    """One line of the comparison (None: not available)."""

    result: str
    config: str
    rule: str | None
    n: int
    coverage: float | None
    rmse_m: float
    mae_m: float
    p50_m: float
    p95_m: float
    max_m: float
    heading_mae_rad: float | None


def _result_file(arg: str) -> Path:
    p = Path(arg)
    if p.is_dir():
        for name in RESULT_FILES:
            if (p / name).is_file():
                return p / name
        raise DataError(f"no result file in the directory (looked for {', '.join(RESULT_FILES)})", file=p)
    if not p.is_file():
        raise DataError("no such file", file=p)
    return p


def _read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"cannot read file: {getattr(exc, 'strerror', None) or exc}", file=path) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"not JSON: {exc.msg}", file=path, field=f"line {exc.lineno}") from None
    return doc if isinstance(doc, dict) else {}


def _number(value, path: Path, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise DataError(f"expected a finite number, got {value!r}", file=path, field=field)
    return float(value)


def _optional(value, path: Path, field: str) -> float | None:
    return None if value is None else _number(value, path, field)


def _campaign_rows(doc: dict, path: Path, label: str) -> list[Row]:
    rows = []
    scenarios = doc.get("scenarios")
    if not isinstance(scenarios, dict) or not scenarios:
        raise DataError(
            "a campaign summary needs a non-empty 'scenarios' mapping", file=path, field="scenarios"
        )
    for name, sc in scenarios.items():
        configs = sc.get("configs") if isinstance(sc, dict) else None
        if not isinstance(configs, dict):
            raise DataError(
                "expected a mapping of configurations", file=path, field=f"scenarios.{name}.configs"
            )
        for config, m in configs.items():
            f = f"scenarios.{name}.configs.{config}"
            if not isinstance(m, dict):
                raise DataError("expected a mapping of statistics", file=path, field=f)
            get = {
                k: _number(m.get(k), path, f"{f}.{k}") for k in ("rmse_m", "mae_m", "p50_m", "p95_m", "max_m")
            }
            rows.append(
                Row(
                    f"{label} {name}",
                    config,
                    doc.get("evaluation_rule"),
                    int(_number(m.get("samples"), path, f"{f}.samples")),
                    _optional(m.get("coverage"), path, f"{f}.coverage"),
                    get["rmse_m"],
                    get["mae_m"],
                    get["p50_m"],
                    get["p95_m"],
                    get["max_m"],
                    _optional(m.get("heading_mae_rad"), path, f"{f}.heading_mae_rad"),
                )
            )
    return rows


def _single_row(doc: dict, path: Path, label: str) -> Row:
    m = doc.get("metrics")
    if m is None:
        raise DataError(
            "no metrics: the run was located without a truth trajectory", file=path, field="metrics"
        )
    pos = m.get("position") if isinstance(m, dict) else None
    if not isinstance(pos, dict):
        raise DataError(
            "no scored instant (the estimate and the truth do not overlap)",
            file=path,
            field="metrics.position",
        )
    get = {
        k: _number(pos.get(k), path, f"metrics.position.{k}")
        for k in ("rmse_m", "mae_m", "p50_m", "p95_m", "max_m", "n")
    }
    cov = m.get("coverage") or {}
    heading = m.get("heading") or {}
    return Row(
        label,
        str(doc.get("config") or "—"),
        m.get("rule"),
        int(get["n"]),
        _optional(cov.get("fraction"), path, "metrics.coverage.fraction"),
        get["rmse_m"],
        get["mae_m"],
        get["p50_m"],
        get["p95_m"],
        get["max_m"],
        _optional(heading.get("mae_rad"), path, "metrics.heading.mae_rad"),
    )


def read_result(arg: str) -> list[Row]:
    """The rows of one RESULT argument (file or directory)."""
    path = _result_file(arg)
    doc = _read_json(path)
    kind = doc.get("kind")
    if kind == CAMPAIGN_KIND:
        return _campaign_rows(doc, path, arg)
    if kind in (LOCATE_KIND, SCORE_KIND):
        return [_single_row(doc, path, arg)]
    raise DataError(
        f"not a forktrack result (kind {kind!r}): expected a campaign summary.json ({CAMPAIGN_KIND}), "
        f"a locate.json ({LOCATE_KIND}) or a score.json ({SCORE_KIND})",
        file=path,
        field="kind",
    )


def _cells(r: Row) -> list[str]:
    def f(v: float | None, fmt: str = ".3f") -> str:
        return "—" if v is None else format(v, fmt)

    return [
        r.result,
        r.config,
        r.rule or "—",
        str(r.n),
        "—" if r.coverage is None else f"{r.coverage:.1%}",
        f(r.rmse_m),
        f(r.mae_m),
        f(r.p50_m),
        f(r.p95_m),
        f(r.max_m),
        f(r.heading_mae_rad),
    ]


def compare_text(rows: list[Row], *, markdown: bool = False) -> str:
    """The rows as an aligned text table, or a Markdown table; plus a note if rules differ."""
    cells = [_cells(r) for r in rows]
    if markdown:
        lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
        lines += ["| " + " | ".join(c) + " |" for c in cells]
    else:
        w = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(COLUMNS)]
        fmt = lambda c: "  ".join(v.ljust(w[i]) if i < 3 else v.rjust(w[i]) for i, v in enumerate(c))  # noqa: E731
        lines = [fmt(COLUMNS).rstrip(), *(fmt(c).rstrip() for c in cells)]
    rules = sorted({r.rule or "—" for r in rows})
    if len(rules) > 1:
        lines += [
            "",
            f"note: the rows are scored under different rules ({', '.join(rules)}): "
            "their numbers are not directly comparable (docs/evaluation.md)",
        ]
    return "\n".join(lines)


def compare(results: list[str], *, markdown: bool = False) -> str:
    """Read every RESULT and return the comparison table."""
    if not results:
        raise DataError("give one or more result files", field="RESULT")
    rows = [row for arg in results for row in read_result(arg)]
    return compare_text(rows, markdown=markdown)


def metrics_line(m: dict) -> str:
    """One line of a metrics block (what ``locate`` and ``score`` print)."""
    cov = m["coverage"]
    head = f"coverage {cov['fraction']:.1%} of {cov['truth_in_span']} truth stamps in the range log's span"
    p = m["position"]
    if p is None:
        return f"no instant to score ({m['rule']}); {head}"
    h = m.get("heading")
    heading = f", heading MAE {h['mae_rad']:.3f} rad" if h else ""
    return (
        f"position error ({m['rule']}, n {p['n']}): RMSE {p['rmse_m']:.3f} m, MAE {p['mae_m']:.3f} m, "
        f"p95 {p['p95_m']:.3f} m, max {p['max_m']:.3f} m{heading}; {head}"
    )
