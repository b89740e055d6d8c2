"""A self-contained HTML replay of a run: one file, scripts, styles and data inline.

The page (template, style and script: package data ``forktrack/data/replay/``) draws the data of
:func:`forktrack.report.replay_data.replay_payload` with plain JavaScript on a canvas. Its
Content-Security-Policy (``default-src 'none'; script-src 'unsafe-inline'; style-src
'unsafe-inline'; img-src data:``) forbids every request: a page that tried one would fail and log
it, so a replay works offline and leaks nothing.

The data travels as JSON in ``<script type="application/json">``; ``</`` is written ``<\\/`` so no
string in it (a title, a note) can close the element.
"""

from __future__ import annotations

import html
import json
import re
from importlib import resources
from pathlib import Path

from ..io.atomic import atomic_write_text
from .replay_data import ReplaySource, replay_payload

CSP = "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data:"


def _asset(name: str) -> str:
    return resources.files("forktrack").joinpath("data", "replay", name).read_text(encoding="utf-8")


def replay_html(payload: dict) -> str:
    """The replay page of a payload, as one HTML string."""
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    page = _asset("replay.html")
    parts = {
        "__TITLE__": html.escape(payload.get("title", "forktrack replay")),
        "__CSS__": _asset("replay.css"),
        "__DATA__": data,
        "__JS__": _asset("replay.js"),
    }
    # one pass: text put in (a title, the data) is never scanned for placeholders again
    return re.sub(r"__(TITLE|CSS|DATA|JS)__", lambda m: parts[m.group(0)], page)


def write_replay_html(source: ReplaySource, out: str | Path, *, frame_hz: float = 25.0) -> int:
    """Write the replay of ``source`` to ``out`` atomically; returns its size [bytes]."""
    text = replay_html(replay_payload(source, frame_hz))
    atomic_write_text(out, text)
    return len(text.encode("utf-8"))
