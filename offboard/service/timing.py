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
the gaps that held a lost sample (a MAVLink sequence gap inside a gap of over 1.75 periods): the rate
streamed, not the rate received — and not a guess from gap lengths alone (PX4's 100 Hz is 4/8/12/16 ms
gaps; dropping the long ones as "lost" read 140 Hz on the real stream).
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
        self._gaps_ms: deque[int] = deque(maxlen=window)  # between stream samples; < 0: a frame lost inside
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
        self._gaps_ms.clear()
        self._stream_ms = None

    def classify(self, time_boot_ms: int, lost: int = 0) -> SampleKind:
        """What the sample stamped ``time_boot_ms`` is; updates the clock for every new sample.

        ``lost``: how many of the autopilot's frames went missing since the last sample (MAVLink sequence
        gaps, as the link counts them); only the rate estimate uses it (:attr:`rate_hz`). It is no proof that
        a *sample* was lost: PX4 SITL leaves sequence gaps before ~3.5 % of its frames with nothing lost on
        the wire (it numbers frames it then does not send), so the kind is decided from dt alone."""
        kind = self._kind(time_boot_ms)
        lost += self._pending_lost  # losses told with a duplicate or late sample count for the next new one
        self._pending_lost = 0
        self.counts[kind] += 1
        if kind == "reboot":
            self._times_ms.clear()
            self._gaps_ms.clear()
            self._stream_ms = None
        if kind in ("first", "step", "gap", "reboot", "early"):
            self._times_ms.append(time_boot_ms)  # the rate is that of the stream, early samples included
            prev = self._stream_ms
            if prev is not None and time_boot_ms > prev:
                gap = time_boot_ms - prev
                self._gaps_ms.append(-gap if lost > 0 else gap)  # negative: a frame was lost inside it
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

        The mean gap, leaving out the gaps that held a lost sample: those with a frame lost inside them (the
        link's sequence numbers, ``classify(..., lost=)``) *and* longer than 1.75 periods. The rate streamed,
        not the rate received (a 100 Hz stream through 20 % loss arrives at 81 Hz, and the design would be
        carried to a period the vehicle does not sample at). Neither test alone will do: on PX4's 4 ms grid
        a long gap is jitter (100 Hz arrives as 4/8/12/16 ms gaps, 200 Hz as 4/8 ms: notes.md §2) — the
        estimator that dropped gaps over 1.5 medians read PX4 SIH's real 99.9 Hz as 139-145 Hz — and PX4
        SITL leaves sequence gaps with nothing lost, more often inside long gaps (dropping every gap with one
        read 102 Hz for 100.0). The period the 1.75 is taken of is the mean of the gaps with no sequence gap.
        """
        gaps = self._gaps_ms
        if not gaps:
            return None
        clean = [g for g in gaps if g > 0]
        period = sum(clean) / len(clean) if clean else statistics.median(-g for g in gaps)
        cut = 1.75 * period
        kept = [abs(g) for g in gaps if g > 0 or -g < cut]
        return 1000.0 * len(kept) / sum(kept)
    @property
    def window_s(self) -> float:
        t = self._times_ms
        return (t[-1] - t[0]) / 1000.0 if len(t) >= 2 else 0.0
