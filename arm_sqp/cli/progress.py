"""A one-line progress display on a terminal, for solves and loops that take a while.

The line is drawn on stderr only when stderr is a terminal (never into a pipe, a log file or
``--json`` output), only after :data:`DELAY_S` seconds (quick runs stay quiet), and is erased
when the work ends.  ``ARM_SQP_PROGRESS=1`` forces it on (``0`` off) whatever stderr is.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

DELAY_S = 1.0
"""Seconds of silence before the progress line appears."""
ENV = "ARM_SQP_PROGRESS"


class Progress:
    """Overwrite one status line on ``stream`` (see the module docstring)."""

    def __init__(self, stream: TextIO | None = None, *, delay: float | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        forced = os.environ.get(ENV, "")
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = forced == "1" or (tty and forced != "0")
        self.delay = DELAY_S if delay is None else delay
        self._t0 = time.perf_counter()
        self._width = 0

    def update(self, text: str) -> None:
        """Show ``text`` (after the delay), replacing the previous line."""
        if not self.enabled or time.perf_counter() - self._t0 < self.delay:
            return
        pad = max(self._width - len(text), 0)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)

    def done(self) -> None:
        """Erase the line (if one was drawn)."""
        if self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0
