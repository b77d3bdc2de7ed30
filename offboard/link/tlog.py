"""A flight record in the ``.tlog`` format of QGroundControl and MAVProxy: every MAVLink frame sent or
received, each after an 8-byte big-endian timestamp (µs since the Unix epoch). pymavlink reads it
(``mavutil.mavlink_connection("x.tlog")``, ``mavlogdump.py``, MAVExplorer).

Frames are written to a buffered file from the datagram path (no syscall per frame; the buffer goes
to disk every 64 kB, at least once a second, and at :meth:`close`), so recording costs the control loop a
memory copy — and a service killed outright (kill -9, a companion computer's power cut) loses at most the
last second of its record. (With the 64 kB buffer alone, the kill -9 of the ArduCopter SITL test of
2026-12-21 lost its last 4.3 s, the ones a record is kept for.)
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import BinaryIO

__all__ = ["TlogWriter"]

_STAMP = struct.Struct(">Q")
FLUSH_EVERY_S = 1.0  # the most of a record a kill -9 can lose


class TlogWriter:
    """Appends frames to ``path`` (created or truncated); counts what it wrote in each direction."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._f: BinaryIO | None = open(path, "wb", buffering=1 << 16)  # noqa: SIM115 (closed in close())
        self.sent = 0
        self.received = 0
        self._flushed_s = time.monotonic()

    def record(self, frame: bytes, sent: bool) -> None:
        f = self._f
        if f is None:
            return
        f.write(_STAMP.pack(int(time.time() * 1e6)))
        f.write(frame)
        now = time.monotonic()
        if now - self._flushed_s >= FLUSH_EVERY_S:
            f.flush()
            self._flushed_s = now
        if sent:
            self.sent += 1
        else:
            self.received += 1

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None
