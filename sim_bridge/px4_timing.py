"""When PX4 SITL sends ATTITUDE: its 4 ms grid, emulated for sim-bridge's PX4 flavour (real time only).

Measured on PX4 SITL (SIH, main 0d4ae424d3fa, 2026-12-19; tests/data/sitl/px4_stream_*): asked 100 Hz, the
stream is 99.96 Hz as gaps of 4/8/12/16 ms (12/38/34/14 %; an earlier sitting counted 8/43/39/10); asked 250 Hz,
197 Hz as 4/8 ms (72/28 %); asked 50 Hz, 51 Hz as 16/20/24 ms. Read from PX4's source, what makes that:

* the attitude topic is published on SIH's 4 ms lockstep grid, but not every slot: at 250 asked only ~79 % of
  them reached the stream, and never two missing in a row (no 12 ms gaps at 250 Hz);
* each MAVLink instance's main loop runs on the same grid and sends a stream when
  ``dt > interval − 0.3 · main-loop delay`` (MavlinkStream::update; the delay is 1.5 ms on SITL's fast links),
  *and* the topic has a new sample (MavlinkStreamAttitude::send: no update, nothing sent, try next loop);
  the schedule then advances by exactly one interval (or restarts from now after 1.5 intervals);
* ATTITUDE's time_boot_ms is the sample's own timestamp.

Emulated so (this module), the three rates come out at 100.0 / 197 / 50.0 Hz with the gap mix above
(tests/sim_bridge/test_px4_timing.py holds the bridge to the recordings). Where it cannot follow: the 50 Hz
stream's 51 Hz (PX4 sends slightly early there) and the 20/24 ms gaps at 100 Hz (1 %).
"""

from __future__ import annotations

import random

__all__ = ["GRID_S", "SLOT_MISSED", "Px4StreamClock"]

GRID_S = 0.004  # SIH's lockstep step: the attitude topic's and the MAVLink loop's grid
SLOT_MISSED = 0.27  # fraction of grid slots without a fresh attitude sample (never two in a row)
_EARLY_S = 0.3 * 0.0015  # the 0.3 main-loop delays MavlinkStream::update sends ahead of the interval


class Px4StreamClock:
    """Says, per plant step, whether an ATTITUDE stream of one link is due (PX4's rule), and which sample."""

    def __init__(self, seed: int = 1) -> None:
        self._rng = random.Random(seed)
        self._slot = -1
        self._missed_last = False
        self.sample_id = 0  # the latest attitude sample (counts up)
        self._links: dict[int, tuple[float, int]] = {}  # link -> (last_sent_s, sample id sent)

    def tick(self, now_s: float) -> bool:
        """Advance to ``now_s``; True on a grid slot (the MAVLink loop runs). A slot publishes a new sample
        unless it misses (then the sample is the previous slot's)."""
        slot = int(round(now_s / GRID_S, 6))
        if slot == self._slot or abs(now_s - slot * GRID_S) > 1e-6:
            return False
        self._slot = slot
        missed = not self._missed_last and self._rng.random() < SLOT_MISSED
        self._missed_last = missed
        if not missed:
            self.sample_id += 1
        return True

    @property
    def fresh(self) -> bool:
        """This slot published a sample (the message built now carries this slot's time)."""
        return not self._missed_last

    def due(self, link: int, now_s: float, interval_s: float) -> bool:
        """PX4's MavlinkStream::update for one link's ATTITUDE at a grid slot: True when it sends now."""
        last, sent = self._links.get(link, (now_s - interval_s, 0))
        dt = now_s - last
        if dt <= interval_s - _EARLY_S or sent == self.sample_id:
            return False
        self._links[link] = ((last + interval_s) if 1.5 * interval_s > dt else now_s, self.sample_id)
        return True
