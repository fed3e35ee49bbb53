"""A one-line progress bar on a terminal, for work that takes long enough to wonder about
(reading and detecting a long video): redrawn in place, at most once a percent, and only
when the stream is a terminal, so that logs and pipes never fill with it."""

from __future__ import annotations

import sys
from typing import TextIO

MIN_ITEMS = 300  # fewer frames than this finish before a bar would help
WIDTH = 30


class ProgressBar:
    def __init__(self, label: str, stream: TextIO | None = None, force: bool = False,
                 min_items: int = MIN_ITEMS):
        self.label = label
        self.min_items = min_items  # a study of slow items wants a bar for a few
        self.stream = stream or sys.stderr
        self.enabled = force or self.stream.isatty()
        self._shown = -1
        self._drawn = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total < self.min_items:
            return
        percent = min(100, int(100 * done / total))
        if percent == self._shown:
            return
        self._shown = percent
        filled = WIDTH * percent // 100
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (WIDTH - filled)}] "
                          f"{percent:3d}% ({done}/{total})")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the bar's line, so that what follows starts on its own."""
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
