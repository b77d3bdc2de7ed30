"""What an autopilot's routing carries from one link to another: PX4's forwarding buffer, emulated.

PX4 (mavlink_main.cpp, 2026-08 main) forwards a message into each other instance's ring buffer of
``2 * sizeof(mavlink_message_t) + 1`` = 583 bytes (``pass_message``: 12 non-payload bytes + the payload,
plus the VariableLengthRingbuffer's 4-byte header per entry) and drops it when it does not fit
(``_forwarding_error_perf``); each instance's main loop pops **one** message per iteration ("not to put
too much strain on a link from forwarded messages"). On PX4 SITL that loop runs on the 4 ms grid the
ATTITUDE stream shows (notes.md §2). So a burst of more than ~14 PARAM_VALUEs, or anything faster than
~250 messages a second in all, loses messages — as real PX4 did to our parameter list (18 of 36 arrived
when the server sent bursts of 10 every 5 ms).

ArduPilot's routing (MAVLink_routing) writes a forwarded message straight to the other channel when it
has room: the bridge forwards at once for that flavour.
"""

from __future__ import annotations

from collections import deque

__all__ = ["PX4_FORWARD_BUFFER_BYTES", "PX4_FORWARD_INTERVAL_S", "ForwardBuffer"]

PX4_FORWARD_BUFFER_BYTES = 2 * 291 + 1  # 2 * sizeof(mavlink_message_t) + 1
PX4_ENTRY_OVERHEAD_BYTES = 12 + 4  # MAVLINK_NUM_NON_PAYLOAD_BYTES + the ring buffer's length header
PX4_FORWARD_INTERVAL_S = 0.004  # one message per main-loop iteration, on SITL's 4 ms grid


class ForwardBuffer:
    """One outgoing link's forwarding buffer: ``push`` what arrives, ``pop`` one message per interval."""

    def __init__(self, capacity_bytes: int = PX4_FORWARD_BUFFER_BYTES) -> None:
        self.capacity_bytes = capacity_bytes
        self._queue: deque[tuple[bytes, int]] = deque()
        self.used_bytes = 0
        self.dropped = 0

    def push(self, frame: bytes, payload_len: int) -> bool:
        """Queue ``frame`` (its payload ``payload_len`` bytes long); False, and counted, when it does not fit."""
        cost = PX4_ENTRY_OVERHEAD_BYTES + payload_len
        if self.used_bytes + cost > self.capacity_bytes:
            self.dropped += 1
            return False
        self._queue.append((frame, cost))
        self.used_bytes += cost
        return True

    def pop(self) -> bytes | None:
        if not self._queue:
            return None
        frame, cost = self._queue.popleft()
        self.used_bytes -= cost
        return frame

    def __len__(self) -> int:
        return len(self._queue)
