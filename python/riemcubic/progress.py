"""A progress bar on stderr for long jobs, drawn only when stderr is a terminal."""

from __future__ import annotations

import sys
import time
from typing import IO


class ProgressBar:
    """Shows ``label [#####.....] 42%`` on a terminal once a job has run for ``delay`` seconds.

    Nothing is written when the stream is not a terminal (pipes, files, CI logs), nor for jobs
    that end before ``delay``, so short commands stay quiet.
    """

    WIDTH = 30

    def __init__(self, total: int, label: str, stream: IO[str] | None = None, delay: float = 1.0):
        self._stream = sys.stderr if stream is None else stream
        self._enabled = total > 0 and self._stream.isatty()
        self._total = total
        self._label = label
        self._done = 0
        self._start = time.monotonic()
        self._delay = delay
        self._last_draw = -1.0
        self._drawn = False

    def advance(self, count: int) -> None:
        """Count ``count`` more units of work done; redraw at most ten times a second."""
        self._done += count
        if not self._enabled:
            return
        now = time.monotonic()
        if now - self._start >= self._delay and now - self._last_draw >= 0.1:
            self._draw()
            self._last_draw = now

    def _draw(self) -> None:
        fraction = min(self._done / self._total, 1.0)
        filled = int(fraction * self.WIDTH)
        bar = "#" * filled + "." * (self.WIDTH - filled)
        self._stream.write(f"\r{self._label} [{bar}] {fraction:4.0%} ({self._done}/{self._total})")
        self._stream.flush()
        self._drawn = True

    def close(self) -> None:
        """Draw the final state and end the line, if anything was drawn."""
        if self._drawn:
            self._draw()
            self._stream.write("\n")
            self._stream.flush()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
