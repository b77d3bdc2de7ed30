"""The MAVLink parameter protocol, served for one component (the offboard service's, compid 191).

Wire facts followed (shared/design/notes.md §2, the MAVLink parameter protocol):

* PARAM_REQUEST_LIST streams every parameter as PARAM_VALUE with ``param_count`` / ``param_index``,
  paced to what an autopilot's routing carries (:data:`LIST_INTERVAL_S`); the set of names and their
  order never change while we run;
* PARAM_REQUEST_READ by name (``param_index`` = −1) or by index;
* every PARAM_SET is answered by a PARAM_VALUE — the new value, or the *unchanged* one when refused,
  with a STATUSTEXT that says why; a retried set of the value already held is answered the same way
  (idempotent: ground stations retry 3 times, 1 s apart, until the echo matches);
* integers travel in the float field as the autopilot flown with expects (PX4 byte-wise, ArduPilot
  by cast: :mod:`offboard.link.params`), since a ground station decodes every component of a vehicle
  with the vehicle's convention;
* only messages addressed to our system and component are answered (a broadcast PARAM_REQUEST_LIST,
  target component 0, too: QGroundControl sends those to discover components).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from offboard.link.mavlink import MAVLinkMessage, mavlink
from offboard.link.params import ParamError, ParamTable, param_id_str, shortest_float32
from offboard.link.throttle import Throttle

__all__ = ["ParamServer", "ParamServerStats"]

log = logging.getLogger(__name__)

Send = Callable[[MAVLinkMessage], None]
STATUSTEXT_LEN = 50
# A PARAM_REQUEST_LIST is answered one PARAM_VALUE per 10 ms (36 parameters in 0.36 s). The ground station
# is usually behind the autopilot's routing, not on our link: PX4 forwards through a 583-byte buffer per link
# and passes on one message per main-loop iteration (~4 ms on SITL; sim_bridge/forwarding.py), shared with our
# heartbeats and telemetry — bursts of 10 every 5 ms got 18 of 36 through real PX4. ArduPilot forwards when
# the other channel has room. 100 a second is well inside both; anything lost is re-read by index (QGC and
# MAVProxy do).
LIST_INTERVAL_S = 0.01


@dataclass(slots=True)
class ParamServerStats:
    lists: int = 0
    reads: int = 0
    sets: int = 0
    accepted: int = 0
    refused: int = 0
    unknown: int = 0


class ParamServer:
    """Answers the parameter protocol for ``table`` as component ``compid`` of system ``sysid()``."""

    def __init__(self, table: ParamTable, send: Send, sysid: Callable[[], int], compid: int) -> None:
        self.table = table
        self._send = send
        self._sysid = sysid
        self.compid = compid
        self.stats = ParamServerStats()
        self._list_task: asyncio.Task[None] | None = None
        self.after_refusal: Callable[[], None] | None = None  # e.g. re-announce values restored
        self._refusals = Throttle(per_s=5.0)  # STATUSTEXT / log lines about refused or unknown parameters
        self.list_interval_s = LIST_INTERVAL_S

    # -- what arrives -------------------------------------------------------------------------
    def _for_us(self, msg: MAVLinkMessage, *, broadcast_ok: bool) -> bool:
        tsys, tcomp = int(msg.target_system), int(msg.target_component)
        if tsys not in (self._sysid(), 0):
            return False
        return tcomp == self.compid or (broadcast_ok and tcomp == 0)

    def on_request_list(self, msg: MAVLinkMessage) -> None:
        if not self._for_us(msg, broadcast_ok=True):
            return
        self.stats.lists += 1
        if self._list_task is not None and not self._list_task.done():
            self._list_task.cancel()  # a new request restarts the stream
        self._list_task = asyncio.get_running_loop().create_task(self._stream_all())

    async def _stream_all(self) -> None:
        for name in self.table.names:
            self._send(self.table.param_value_msg(name))
            await asyncio.sleep(self.list_interval_s)

    def on_request_read(self, msg: MAVLinkMessage) -> None:
        if not self._for_us(msg, broadcast_ok=False):
            return
        self.stats.reads += 1
        index = int(msg.param_index)
        name = param_id_str(msg.param_id) if index < 0 else self.table.name_at(index)
        if name is None or name not in self.table:
            self.stats.unknown += 1
            if self._refusals.allow():
                self.statustext(f"param read: no parameter {param_id_str(msg.param_id) or index}")
            return
        self._send(self.table.param_value_msg(name))

    def on_set(self, msg: MAVLinkMessage) -> None:
        if not self._for_us(msg, broadcast_ok=False):
            return
        self.stats.sets += 1
        name = param_id_str(msg.param_id)
        if name not in self.table:
            self.stats.unknown += 1
            if self._refusals.allow():
                self.statustext(f"param set: no parameter {name}")
            return  # nothing to echo: the name is not ours
        try:
            value = self.table.decode_set(name, float(msg.param_value), int(msg.param_type))
            if self.table.spec(name).kind == "float":
                value = shortest_float32(value)  # the decimal the user typed, not its float32 (0.08, not 0.0799…)
            if not math.isfinite(value):
                raise ParamError(f"{name}: {value!r} is not a finite number")
            self.table.set(name, value)  # a retried set of the value held validates and echoes the same
            self.stats.accepted += 1
        except ParamError as exc:
            self.stats.refused += 1
            if self._refusals.allow():  # a storm of bad sets must not become a storm of STATUSTEXT and log lines
                more = self._refusals.take_suppressed()
                self.statustext(str(exc), severity=mavlink.MAV_SEVERITY_WARNING)
                log.warning("parameter set refused: %s%s", exc, f" ({more} more since the last)" if more else "")
            self._send(self.table.param_value_msg(name))  # the unchanged value
            if self.after_refusal is not None:
                self.after_refusal()
            return
        self._send(self.table.param_value_msg(name))  # the new value

    # -- what we send -------------------------------------------------------------------------
    def announce(self, name: str) -> None:
        """An unsolicited PARAM_VALUE (a value changed by something else: a dependent parameter)."""
        self._send(self.table.param_value_msg(name))

    def statustext(self, text: str, *, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        """STATUSTEXT, split into 50-character chunks sharing an id (MAVLink 2) when longer."""
        raw = text.encode("ascii", "replace")
        chunks = [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)] or [b""]
        ident = (hash(text) & 0x7FFF) + 1 if len(chunks) > 1 else 0
        for seq, chunk in enumerate(chunks):
            self._send(mavlink.MAVLink_statustext_message(severity, chunk, ident, seq))
