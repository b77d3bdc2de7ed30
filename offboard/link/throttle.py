"""At most ``burst`` events at once and ``per_s`` a second after that (a token bucket: a log line, a
STATUSTEXT): a person's few bad inputs are each answered in words, a storm of them does not become a storm of
output. What was held back is counted and said with the next event let through."""

from __future__ import annotations

import time

__all__ = ["Throttle"]


class Throttle:
    def __init__(self, per_s: float = 2.0, burst: int = 10) -> None:
        if per_s <= 0 or burst < 1:
            raise ValueError("a throttle needs per_s > 0 and burst >= 1")
        self.per_s = per_s
        self.burst = float(burst)
        self._tokens = float(burst)
        self._last: float | None = None
        self.suppressed = 0  # since the last event let through

    def allow(self, now: float | None = None) -> bool:
        t = time.monotonic() if now is None else now
        if self._last is not None:
            self._tokens = min(self.burst, self._tokens + (t - self._last) * self.per_s)
        self._last = t
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        self.suppressed += 1
        return False

    def take_suppressed(self) -> int:
        n, self.suppressed = self.suppressed, 0
        return n
