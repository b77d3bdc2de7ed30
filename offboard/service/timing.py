"""Time from the vehicle: each ATTITUDE's ``time_boot_ms`` decides what the sample is.

Real autopilots do not deliver the rate asked for (shared/design/notes.md §2: PX4 SITL gives
99 Hz for 100 with 8/12 ms gaps on its 4 ms grid, 124 Hz for 200), so the service never
counts messages to tell time. Per sample, :meth:`SampleClock.classify` says:

* ``"first"``     the first sample (or the first after a reset);
* ``"step"``      a new sample about one period after the last: step the controller;
* ``"gap"``       a new sample after one or more missing ones (dt > ``gap_factor`` periods, up to
                  ``stale_s``): step, but the NDO must not compare this outcome with a one-period
                  prediction;
* ``"early"``     a new sample less than half a period after the last (the stream runs faster
                  than the design): answer it from the last command, without stepping;
* ``"duplicate"`` the same time_boot_ms again (a doubled or re-sent message): ignore;
* ``"late"``      older than the last one, by less than a reboot: out of order, ignore;
* ``"reboot"``    time_boot_ms went back by more than ``reboot_jump_s`` (the autopilot rebooted)
                  or forward after a silence longer than ``stale_s``: reset, start over.

The measured rate (:attr:`rate_hz`) is the mean gap of time_boot_ms over a sliding window, leaving out
the gaps in which the link lost a frame (MAVLink sequence numbers): the rate streamed, not the rate
received — and not a guess from gap lengths (PX4's 100 Hz is 4/8/12/16 ms gaps; dropping the long ones
as "lost" read 140 Hz on the real stream).
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from typing import Literal

__all__ = ["SampleClock", "SampleKind"]

SampleKind = Literal["first", "step", "gap", "early", "duplicate", "late", "reboot"]


class SampleClock:
    def __init__(
        self,
        period_s: float,
        *,
        gap_factor: float = 1.75,  # PX4's 100 Hz has 16 ms gaps: jitter, not a loss
        stale_s: float = 0.5,
        reboot_jump_s: float = 1.0,
        window: int = 1024,  # ≥ 1 s of samples up to 1 kHz
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period must be a finite number > 0 s, got {period_s!r}")
        self.period_s = period_s
        self.gap_factor = gap_factor
        self.stale_s = stale_s
        self.reboot_jump_s = reboot_jump_s
        self._times_ms: deque[int] = deque(maxlen=window)
        self._clean_gaps_ms: deque[int] = deque(maxlen=window)  # gaps with no frame lost inside them
        self._stream_ms: int | None = None
        self._pending_lost = 0
        self.last_ms: int | None = None
        self.dt_s: float = 0.0
        self.counts: dict[SampleKind, int] = dict.fromkeys(
            ("first", "step", "gap", "early", "duplicate", "late", "reboot"), 0
        )

    def reset(self) -> None:
        """Forget the last sample (the next one is ``first``); the rate window is kept."""
        self.last_ms = None
        self.dt_s = 0.0

    def restart_window(self) -> None:
        """Measure the rate afresh (the stream was asked for another rate)."""
        self._times_ms.clear()
        self._clean_gaps_ms.clear()
        self._stream_ms = None

    def classify(self, time_boot_ms: int, lost: int = 0) -> SampleKind:
        """What the sample stamped ``time_boot_ms`` is; updates the clock for every new sample.

        ``lost``: how many frames of the autopilot's the link saw go missing (MAVLink sequence gaps) since
        the last sample. A sample after a loss is a ``"gap"`` whatever its dt, and its gap is left out of
        the rate (:attr:`rate_hz`)."""
        kind = self._kind(time_boot_ms)
        lost += self._pending_lost  # losses told with a duplicate or late sample count for the next new one
        self._pending_lost = 0
        if lost > 0 and kind == "step":
            kind = "gap"
        self.counts[kind] += 1
        if kind == "reboot":
            self._times_ms.clear()
            self._clean_gaps_ms.clear()
            self._stream_ms = None
        if kind in ("first", "step", "gap", "reboot", "early"):
            self._times_ms.append(time_boot_ms)  # the rate is that of the stream, early samples included
            prev = self._stream_ms
            if prev is not None and lost <= 0 and time_boot_ms > prev:
                self._clean_gaps_ms.append(time_boot_ms - prev)
            self._stream_ms = time_boot_ms
        else:
            self._pending_lost = lost
        if kind in ("first", "step", "gap", "reboot"):
            self.last_ms = time_boot_ms
        return kind

    def _kind(self, t_ms: int) -> SampleKind:
        last = self.last_ms
        if last is None:
            self.dt_s = 0.0
            return "first"
        dt = (t_ms - last) / 1000.0
        if dt == 0:
            return "duplicate"
        if dt < 0:
            if -dt > self.reboot_jump_s:
                self.dt_s = 0.0
                return "reboot"
            return "late"
        if dt > self.stale_s:
            self.dt_s = 0.0
            return "reboot"  # a silence longer than stale: nothing of the old state is valid
        if dt < 0.5 * self.period_s:
            return "early"
        self.dt_s = dt
        return "gap" if dt > self.gap_factor * self.period_s else "step"

    @property
    def rate_hz(self) -> float | None:
        """The rate the vehicle streams at, from time_boot_ms over the window; None before two samples.

        The mean of the gaps with no frame lost inside them (the link's MAVLink sequence numbers say which:
        ``classify(..., lost=)``): the rate *streamed*. Neither the rate received (a 100 Hz stream through 20 %
        loss arrives at 81 Hz, and the design would be carried to a period the vehicle does not sample at) nor
        a guess from gap lengths: on PX4's grid a long gap is no evidence of a loss — PX4 delivers 100 Hz as
        4/8/12/16 ms gaps and 200 Hz as 4/8 ms (notes.md §2). The estimator before this one dropped gaps of
        1.5 median gaps or more as "lost" and read PX4 SIH's real 99.9 Hz as 139-145 Hz. When every gap of
        the window held a loss, the old guess is all there is: the mean of the gaps under 1.5 medians.
        """
        clean = self._clean_gaps_ms
        if clean:
            return 1000.0 * len(clean) / sum(clean)
        t = self._times_ms
        if len(t) < 2 or t[-1] <= t[0]:
            return None
        gaps = [b - a for a, b in zip(t, list(t)[1:], strict=False) if b > a]
        if not gaps:
            return None
        cut = 1.5 * statistics.median(gaps)
        kept = [g for g in gaps if g < cut] or gaps
        return 1000.0 * len(kept) / sum(kept)
    @property
    def window_s(self) -> float:
        t = self._times_ms
        return (t[-1] - t[0]) / 1000.0 if len(t) >= 2 else 0.0
