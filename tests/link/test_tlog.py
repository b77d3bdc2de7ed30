"""The flight record on disk while the service still runs: a kill -9 (or a power cut) loses at most the last
second of it (offboard.link.tlog flushes at least once a second, not only every 64 kB)."""

from __future__ import annotations

import time
from pathlib import Path

from pymavlink import mavutil

from offboard.link.mavlink import Codec, mavlink
from offboard.link.tlog import FLUSH_EVERY_S, TlogWriter


def test_frames_older_than_the_flush_interval_are_on_disk_before_close(tmp_path: Path) -> None:
    path = tmp_path / "flight.tlog"
    writer = TlogWriter(path)
    codec = Codec(255, 190)
    frame = codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    t0 = time.time()
    while time.time() - t0 < FLUSH_EVERY_S + 0.2:  # a few kB: far below the 64 kB buffer
        writer.record(frame, sent=True)
        time.sleep(0.01)
    log = mavutil.mavlink_connection(str(path))  # read as a crash would leave it: writer not closed
    try:
        stamps = [m._timestamp for m in iter(log.recv_match, None) if m.get_type() == "HEARTBEAT"]
    finally:
        log.close()
    assert stamps and stamps[0] - t0 < 0.05 and time.time() - stamps[-1] < FLUSH_EVERY_S + 0.1, len(stamps)
    writer.close()
