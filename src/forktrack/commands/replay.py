"""``forktrack replay``: one self-contained HTML file that plays a run back in a browser.

The input is told by its files: a **run directory** has ``meta.json`` (``forktrack simulate``), a
**campaign** has ``summary.json`` (``forktrack campaign``), a **locate output** has
``locate.json`` + ``estimate.csv`` (``forktrack locate``). What each gives is described in
:mod:`forktrack.commands.replay_sources`; the page in :mod:`forktrack.report.replay`.

Every check (input kind, configurations, run index, the output path) happens before anything is
written, and the page is written atomically: a bad input leaves no file behind.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import DataError, ForktrackError
from ..report.replay import write_replay_html
from . import replay_sources as src


@dataclass(frozen=True)
class ReplayRequest:
    """Options of ``forktrack replay`` (None = the input's default)."""

    configs: list[str] | None = None
    run: int | None = None
    scenario: str | None = None
    anchors: Path | None = None
    ranges: Path | None = None
    frame_hz: float = 25.0


def input_kind(path: Path) -> str:
    """``run``, ``campaign`` or ``locate``, from the files in ``path``."""
    if not path.is_dir():
        raise DataError("not a directory" if path.exists() else "no such directory", file=path)
    if (path / "meta.json").is_file():
        return "run"
    if (path / "summary.json").is_file():
        return "campaign"
    if (path / "locate.json").is_file() and (path / "estimate.csv").is_file():
        return "locate"
    raise DataError(
        "not a run directory (meta.json), a campaign (summary.json) or a locate output "
        "(locate.json + estimate.csv)",
        file=path,
    )


def _check_options(kind: str, req: ReplayRequest) -> None:
    if req.run is not None and kind != "campaign":
        raise ForktrackError(
            f"--run chooses a replay of a campaign; this is a {kind} directory", field="--run"
        )
    if (req.anchors is not None or req.ranges is not None) and kind != "locate":
        field = "--anchors" if req.anchors is not None else "--ranges"
        raise ForktrackError(
            f"{field} goes with a locate output; a {kind} directory has its own", field=field
        )
    if req.configs is not None and not req.configs:
        raise ForktrackError("no configuration given", field="--configs")
    if not 1.0 <= req.frame_hz <= 100.0:
        raise ForktrackError(f"must be in [1, 100] Hz, got {req.frame_hz}", field="--frame-hz")


def build_source(path: Path, req: ReplayRequest) -> src.ReplaySource:
    """The replay's content for the directory ``path`` (raises on bad input)."""
    kind = input_kind(path)
    _check_options(kind, req)
    if kind == "run":
        return src.from_run_dir(path, req.configs, req.scenario)
    if kind == "campaign":
        return src.from_campaign(path, req.configs, req.run or 0, req.scenario)
    return src.from_locate_dir(path, req.configs, req.scenario, req.anchors, req.ranges)


def replay_to_html(path: Path, out: Path, req: ReplayRequest | None = None) -> dict:
    """Write the replay of ``path`` to ``out``; returns what was written (size, configurations)."""
    req = req or ReplayRequest()
    if out.is_dir():
        raise ForktrackError("is a directory; give the HTML file to write", file=out, field="--out")
    source = build_source(path, req)
    size = write_replay_html(source, out, frame_hz=req.frame_hz)
    return {
        "out": str(out),
        "bytes": size,
        "configs": [t.name for t in source.estimates],
        "truth": source.truth is not None,
        "notes": list(source.notes),
    }
