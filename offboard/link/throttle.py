"""At most ``per_s`` events a second (a log line, a STATUSTEXT): a storm of bad input must not become a storm
of output. What was held back is counted and said with the next event let through."""

from __future__ import annotations

import time

__all__ = ["Throttle"]


class Throttle:
    def __init__(self, per_s: float = 2.0) -> None:
        self.interval_s = 1.0 / per_s
        self._next = 0.0
        self.suppressed = 0  # since the last event let through

    def allow(self, now: float | None = None) -> bool:
        t = time.monotonic() if now is None else now
        if t >= self._next:
            self._next = t + self.interval_s
            return True
        self.suppressed += 1
        return False

    def take_suppressed(self) -> int:
        n, self.suppressed = self.suppressed, 0
        return n
