"""Progress of long work on stderr: a bar redrawn in place on a terminal, one line per
stage otherwise (a log, a pipe, CI).

``StageProgress`` is the callable the long work (the diagnosis) is handed; it calls
``progress(stage, fraction)`` with the name of what it is doing and how far it has got
through the whole (0 to 1), or ``progress(stage)`` when it cannot say.
"""
from __future__ import annotations

import sys
import time

BAR = 24                  # characters of the bar
REDRAW_S = 0.1            # a terminal's bar is redrawn at most this often


class StageProgress:
    """``progress(stage, fraction=None)``: on a terminal, one line redrawn in place,
    ``  stage [#####.......]  42%  12.3 s``; elsewhere one line per new stage, with the time
    since the start. ``close()`` ends the terminal's line."""

    def __init__(self, stream=None, tty: bool | None = None, prefix: str = "  "):
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty() if tty is None else tty
        self.prefix = prefix
        self.t0 = time.monotonic()
        self.stage, self.drawn, self.width = None, 0.0, 0

    def __call__(self, stage: str, fraction: float | None = None) -> None:
        now = time.monotonic()
        new = stage != self.stage
        self.stage = stage
        if not self.tty:
            if new:
                self.stream.write(f"{self.prefix}{stage} ({now - self.t0:.1f} s)\n")
                self.stream.flush()
            return
        if not new and now - self.drawn < REDRAW_S and (fraction is None or fraction < 1):
            return
        self.drawn = now
        if fraction is None:
            line = f"{self.prefix}{stage}  {now - self.t0:5.1f} s"
        else:
            f = min(max(float(fraction), 0.0), 1.0)
            line = f"{self.prefix}{stage} [{'#' * round(BAR * f):<{BAR}}] {100 * f:3.0f}%  {now - self.t0:5.1f} s"
        self.stream.write("\r" + line.ljust(self.width))
        self.width = len(line)
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.width:
            self.stream.write("\r" + " " * self.width + "\r")
            self.stream.flush()
            self.width = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
