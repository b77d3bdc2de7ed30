"""Controller internals on the wire: NAMED_VALUE_FLOAT (any ground station graphs them) and one
DEBUG_FLOAT_ARRAY per tick, decimated to ``rate_hz`` by the vehicle's own clock (time_boot_ms).

Names (≤ 10 characters), per axis R/P/Y: ``REF_x``, ``ERR_x`` (deg), ``V_x`` (the pre-controller's
output, eq. 27), ``DHAT_x`` (d̂, rad/s², eq. 14 over T²), ``U_x`` (the command, in the output mode's
unit: rad/s, rad or N); ``SAT`` (bit 0/1/2 = roll/pitch/yaw saturated) and ``LAT_US`` (the loop's step
time, µs). DEBUG_FLOAT_ARRAY ``OFB_CTL`` (array_id 1) carries all 17 values in that order: ref×3,
err×3, v×3, d̂×3, u×3, sat, latency (88 bytes of payload: ~1 kB/s at 10 Hz). NAMED_VALUE_FLOAT goes
out only for the groups asked (default ``DHAT`` and ``ERR``: six 30-byte messages a tick), since all
17 at 10 Hz would fill a 57 600-baud telemetry radio on their own.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from offboard.link.mavlink import MAVLinkMessage, mavlink
from offboard.service.flight import StepRecord

__all__ = ["ARRAY_FIELDS", "NAMED_GROUPS", "Telemetry", "record_values"]

ARRAY_NAME = b"OFB_CTL"
ARRAY_ID = 1
_AX = ("R", "P", "Y")
ARRAY_FIELDS: tuple[str, ...] = (
    *(f"REF_{a}" for a in _AX),
    *(f"ERR_{a}" for a in _AX),
    *(f"V_{a}" for a in _AX),
    *(f"DHAT_{a}" for a in _AX),
    *(f"U_{a}" for a in _AX),
    "SAT",
    "LAT_US",
)


NAMED_GROUPS = ("REF", "ERR", "V", "DHAT", "U", "SAT", "LAT")


def record_values(rec: StepRecord) -> list[float]:
    """The 17 telemetry values of one step, in :data:`ARRAY_FIELDS` order (angles in degrees)."""
    deg = math.degrees
    sat = float(sum(1 << i for i, s in enumerate(rec.saturated) if s))
    return [
        *(deg(x) for x in rec.reference),
        *(deg(x) for x in rec.error),
        *rec.v,
        *rec.d_hat,
        *rec.u,
        sat,
        rec.latency_s * 1e6,
    ]


class Telemetry:
    """Decimates control steps to ``rate_hz`` and sends them; ``also`` gets each sent tick (MQTT)."""

    def __init__(
        self,
        send: Callable[[MAVLinkMessage], None],
        rate_hz: float = 10.0,
        *,
        named_groups: tuple[str, ...] = ("DHAT", "ERR"),
        also: Callable[[StepRecord, list[float]], None] | None = None,
    ) -> None:
        self._send = send
        self.rate_hz = rate_hz
        self.named = tuple(i for i, n in enumerate(ARRAY_FIELDS) if n.split("_")[0] in named_groups)
        self.also = also
        self._next_ms: int | None = None
        self.sent_ticks = 0

    def due(self, t_ms: int) -> bool:
        """Whether the step at ``t_ms`` (vehicle clock) is one to send; a clock gone back > 60 s restarts."""
        if not self.rate_hz > 0:
            return False
        nxt = self._next_ms
        return nxt is None or t_ms >= nxt or t_ms < nxt - 60_000

    def on_step(self, rec: StepRecord) -> None:
        """Send a step the flight loop found :meth:`due`."""
        self._next_ms = rec.t_ms + max(1, round(1000.0 / self.rate_hz))
        values = record_values(rec)
        clean = [x if math.isfinite(x) else 0.0 for x in values]
        padded = clean + [0.0] * (58 - len(clean))  # the message carries 58 floats
        self._send(mavlink.MAVLink_debug_float_array_message(rec.t_ms * 1000, ARRAY_NAME, ARRAY_ID, padded))
        for i in self.named:
            self._send(mavlink.MAVLink_named_value_float_message(rec.t_ms, ARRAY_FIELDS[i].encode(), clean[i]))
        self.sent_ticks += 1
        if self.also is not None:
            self.also(rec, values)
