"""Frames a sender numbered but we never received, from MAVLink's 8-bit sequence numbers.

A sender numbers its frames per link (PX4 per MAVLink instance, whatever component it writes as; ArduPilot
per channel), so the count is kept per sending system. A step back or a repeat (a reordered or duplicated
frame) is no loss. A gap is no proof of a loss on the wire either: PX4 SITL skips ~6 % of its sequence
numbers (2164 in 36116 frames, gaps before 3.5 % of them) and sends nothing under them (its offboard link,
the kernel dropping nothing, 2026-12-19).
"""

from __future__ import annotations

__all__ = ["SequenceGaps"]


class SequenceGaps:
    def __init__(self) -> None:
        self._last: int | None = None
        self.missing = 0  # in all, since the first frame

    def feed(self, seq: int) -> int:
        """One frame's sequence number; returns how many frames were skipped before it (0 for a repeat or a
        frame that arrives late)."""
        last = self._last
        gap = 0 if last is None else (seq - last - 1) & 0xFF
        if gap >= 128:  # behind the last: reordered or repeated
            return 0
        self._last = seq
        self.missing += gap
        return gap
