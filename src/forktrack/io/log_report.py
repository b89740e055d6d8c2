"""What the log readers skipped or noticed: counts per reason, notes, rows read and kept."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LogReport:
    """What the readers skipped or noticed. Keys of the dicts are prefixed by the stream kind
    (``ranges``, ``imu``, ``flow``, ``truth``, ``anchors``): ``skipped["ranges: range_m <= 0"]``."""

    skipped: dict[str, int] = field(default_factory=dict)  #: "<kind>: <reason>" -> rows dropped
    notes: list[str] = field(default_factory=list)  #: one-line human-readable remarks
    rows_read: dict[str, int] = field(default_factory=dict)  #: kind -> data rows in the file
    rows_kept: dict[str, int] = field(default_factory=dict)  #: kind -> rows returned
    out_of_order: dict[str, int] = field(default_factory=dict)  #: kind -> rows stamped before a row above
    largest_gap_s: dict[str, float] = field(default_factory=dict)  #: kind -> largest stamp gap [s]

    def skip(self, kind: str, reason: str, n: int | np.integer) -> None:
        if n:
            key = f"{kind}: {reason}"
            self.skipped[key] = self.skipped.get(key, 0) + int(n)

    def merge(self, other: LogReport) -> LogReport:
        """Add ``other``'s counts and notes into this report (in place); returns ``self``."""
        for name in ("skipped", "rows_read", "rows_kept", "out_of_order"):
            mine = getattr(self, name)
            for k, n in getattr(other, name).items():
                mine[k] = mine.get(k, 0) + n
        self.notes.extend(other.notes)
        for k, g in other.largest_gap_s.items():
            self.largest_gap_s[k] = max(g, self.largest_gap_s.get(k, g))
        return self

    def summary(self) -> str:
        """Multi-line text for the CLI: rows per stream, then skip reasons, then notes."""
        lines = []
        for kind, n in self.rows_read.items():
            text = f"{kind}: {n} rows read, {self.rows_kept.get(kind, 0)} kept"
            if self.out_of_order.get(kind):
                text += f", {self.out_of_order[kind]} out of order (sorted)"
            if kind in self.largest_gap_s:
                text += f", largest gap {self.largest_gap_s[kind]:.3g} s"
            lines.append(text)
        if self.skipped:
            lines.append("skipped:")
            lines += [f"  {key}: {n}" for key, n in self.skipped.items()]
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines) if lines else "nothing read"
