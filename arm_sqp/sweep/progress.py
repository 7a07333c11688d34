"""A text progress bar with rate and ETA (one line redrawn on a terminal, else a line now and
then, so that logs stay short)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):
        return "--:--"
    s = int(round(seconds))
    return (
        f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


class ProgressBar:
    """``[#####.....] 120/200 runs, 3 not converged, 2.1 runs/s, ETA 0:38``.

    Parameters
    ----------
    total : runs in the plan.
    done : runs already finished (a resumed sweep); the rate counts only new ones.
    stream : where to draw (default stderr); None draws nothing.
    width : characters of the bar.
    every : seconds between lines when ``stream`` is not a terminal.
    """

    def __init__(
        self,
        total: int,
        done: int = 0,
        stream: TextIO | None = sys.stderr,
        width: int = 30,
        every: float = 10.0,
    ) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.failed = 0
        self.stream, self.width, self.every = stream, width, every
        self.t0 = time.monotonic()
        self._last = -float("inf")
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def line(self) -> str:
        frac = self.done / self.total if self.total else 1.0
        fill = int(round(frac * self.width))
        elapsed = time.monotonic() - self.t0
        new = self.done - self.start_done
        rate = new / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        return (
            f"[{'#' * fill}{'.' * (self.width - fill)}] {self.done}/{self.total} runs, "
            f"{self.failed} not converged, {rate:.2f} runs/s, elapsed {_clock(elapsed)}, "
            f"ETA {_clock(eta) if self.done < self.total else '0:00'}"
        )

    def update(self, converged: bool) -> None:
        self.done += 1
        self.failed += 0 if converged else 1
        now = time.monotonic()
        if self.stream is None:
            return
        if self.tty:
            self.stream.write("\r" + self.line())
            self.stream.flush()
        elif now - self._last >= self.every or self.done == self.total:
            self.stream.write(self.line() + "\n")
            self.stream.flush()
            self._last = now

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()
