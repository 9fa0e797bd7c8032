"""Progress of long work, for a person at a terminal and for a CI log alike.

:class:`Progress` writes to a stream (stderr): on a terminal, one live line rewritten in place
(``\\r``), throttled; anywhere else (a CI log, a file), one line per stage with the time since
the work began, so a log shows where the time went and a no-output timeout never kills a healthy
run. ``Progress(None)`` says nothing.
"""

from __future__ import annotations

import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """``stage(text)`` when a new stage begins, ``update(text)`` for a live figure within a
    stage (shown on a terminal only, at most five times a second; in a log every
    ``log_every`` seconds), ``end()`` when the work is done."""

    def __init__(self, stream: TextIO | None, prefix: str, *, log_every: float = 30.0):
        self.stream, self.prefix, self.log_every = stream, prefix, log_every
        try:
            self.live = bool(stream is not None and stream.isatty())
        except (AttributeError, ValueError):
            self.live = False
        self.t0 = time.perf_counter()
        self.last = self.logged = -1e9
        self.dirty = False

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed or full stream: the work matters, not its log
            self.stream = None

    def stage(self, text: str) -> None:
        if self.stream is None:
            return
        if self.live:
            self._write(f"\r{self.prefix}: {text:<68} [{self.elapsed():6.1f} s]")
            self.dirty = True
        else:
            self._write(f"{self.prefix}: [{self.elapsed():7.1f} s] {text}\n")
            self.logged = time.perf_counter()
        self.last = time.perf_counter()

    def update(self, text: str, *, force: bool = False) -> None:
        if self.stream is None:
            return
        now = time.perf_counter()
        if self.live:
            if force or now - self.last >= 0.2:
                self.last = now
                self._write(f"\r{self.prefix}: {text:<68} [{self.elapsed():6.1f} s]")
                self.dirty = True
        elif force or now - self.logged >= self.log_every:
            self.logged = now
            self._write(f"{self.prefix}: [{self.elapsed():7.1f} s] {text}\n")

    def end(self, text: str | None = None) -> None:
        if self.stream is None:
            return
        if text is not None:
            self.stage(text)
        if self.live and self.dirty:
            self._write("\n")
            self.dirty = False
