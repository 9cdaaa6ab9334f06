"""Progress of the commands that take seconds (calibrate, plan): one line on stderr, redrawn in
place, naming the stage and how far it is (a bar when the stage's total is known). Drawn only on
a terminal and only once the command has run :data:`SHOWN_AFTER_S`; a pipe or a log file gets
nothing, so scripts read the same output as before. Cleared when the command ends.
"""

from __future__ import annotations

import sys
import time
import weakref
from typing import TextIO

SHOWN_AFTER_S = 1.0
"""Seconds before the line first appears (quick runs print nothing)."""
REDRAW_S = 0.1
BAR_WIDTH = 24
_LIVE: "weakref.WeakSet[StageBar]" = weakref.WeakSet()  # bars that may have a line drawn


def clear_progress() -> None:
    """Clear every drawn progress line (before an error message, which must start a clean line)."""
    for bar in list(_LIVE):
        bar.close()


class StageBar:
    """``update(stage, done, total)``: the bar ``command: stage [#####-----] done/total``, or
    ``command: stage: detail`` without a total."""

    def __init__(self, command: str, stream: TextIO | None = None, clock=time.monotonic):
        self.command, self.stream, self.clock = command, stream if stream is not None else sys.stderr, clock
        self.start = clock()
        self._drawn_at = -1.0
        self._width = 0
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(isatty and isatty())

    def line(self, stage: str, done: float | None = None, total: float | None = None, detail: str = "") -> str:
        """The text of the line (without drawing it)."""
        text = f"{self.command}: {stage}"
        if total:
            fraction = min(max(float(done or 0) / float(total), 0.0), 1.0)
            filled = int(round(fraction * BAR_WIDTH))
            text += f" [{'#' * filled}{'-' * (BAR_WIDTH - filled)}] {done:g}/{total:g}"
        if detail:
            text += f" ({detail})" if total else f": {detail}"
        return text

    def update(self, stage: str, done: float | None = None, total: float | None = None, detail: str = "") -> None:
        if not self.enabled:
            return
        now = self.clock()
        if now - self.start < SHOWN_AFTER_S or now - self._drawn_at < REDRAW_S:
            return
        self._drawn_at = now
        text = self.line(stage, done, total, detail)
        self.stream.write("\r" + text + " " * max(0, self._width - len(text)))
        self.stream.flush()
        self._width = len(text)
        _LIVE.add(self)

    def close(self) -> None:
        """Clear the line (if one was drawn)."""
        if self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0
