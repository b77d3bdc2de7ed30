"""MQTT telemetry (and, when enabled, reference input) with aiomqtt, off the control path.

Topics, per vehicle system id ``S``:

* ``offboard/S/telemetry`` — JSON per telemetry tick: ``t_ms`` (vehicle clock), ``ref_deg``, ``err_deg``,
  ``v``, ``d_hat`` (rad/s²), ``u`` (the output mode's unit), ``saturated`` (three booleans), ``latency_us``;
* ``offboard/S/status`` — JSON once a second: ``in_control``, ``mode``, ``published``, ``dropped``,
  ``reconnects``, ``references``, ``references_refused``;
* ``offboard/S/reference`` (subscribed only with ``--mqtt-reference``) — JSON ``{"roll_deg", "pitch_deg",
  "yaw_deg"}``: the reference offset, applied like a ``REF_*`` PARAM_SET (so bounded by the envelope:
  beyond 80 % of the tilt envelope it is refused and counted).

The control loop only ever calls :meth:`MqttLink.publish`, which puts the message in a bounded queue
(``put_nowait``; when full the message is dropped and counted) — it never waits for the broker. A task
drains the queue to the broker and reconnects (0.5 s, doubling to 5 s) after a broker restart; what is
published while disconnected is dropped and counted, not buffered without bound.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from offboard.errors import UsageError
from offboard.service.flight import StepRecord

__all__ = ["MqttLink", "MqttStats", "parse_mqtt_url"]

log = logging.getLogger(__name__)

QUEUE_SIZE = 256


def parse_mqtt_url(url: str) -> tuple[str, int]:
    """``mqtt://HOST[:PORT]`` → (host, port); port 1883 by default."""
    parts = urlsplit(url)
    if parts.scheme != "mqtt" or not parts.hostname:
        raise UsageError(f"--mqtt {url!r}: give mqtt://HOST[:PORT] (e.g. mqtt://127.0.0.1:1883)")
    try:
        port = parts.port or 1883
    except ValueError:
        raise UsageError(f"--mqtt {url!r}: bad port") from None
    return parts.hostname, port


@dataclass(slots=True)
class MqttStats:
    published: int = 0
    dropped: int = 0
    reconnects: int = 0
    connected: bool = False
    references: int = 0
    references_refused: int = 0


class MqttLink:
    """One broker connection for one vehicle; ``apply_reference`` returns None or why it was refused."""

    def __init__(
        self,
        url: str,
        sysid: Callable[[], int],
        *,
        reference: Callable[[float, float, float], str | None] | None = None,
        status: Callable[[], dict[str, Any]] | None = None,
        queue_size: int = QUEUE_SIZE,
    ) -> None:
        self.host, self.port = parse_mqtt_url(url)
        self._sysid = sysid
        self._reference = reference
        self._status = status
        self.queue: asyncio.Queue[tuple[str, bytes]] = asyncio.Queue(maxsize=queue_size)
        self.stats = MqttStats()

    def topic(self, leaf: str) -> str:
        return f"offboard/{self._sysid()}/{leaf}"

    # -- from the control loop: never blocks ---------------------------------------------------
    def publish_step(self, rec: StepRecord, values: list[float]) -> None:
        def fin(xs: list[float]) -> list[float | None]:
            return [x if math.isfinite(x) else None for x in xs]

        payload = {
            "t_ms": rec.t_ms,
            "ref_deg": fin(values[0:3]),
            "err_deg": fin(values[3:6]),
            "v": fin(values[6:9]),
            "d_hat": fin(values[9:12]),
            "u": fin(values[12:15]),
            "saturated": list(rec.saturated),
            "latency_us": values[16],
        }
        self.publish("telemetry", payload)

    def publish(self, leaf: str, payload: dict[str, Any]) -> None:
        if not self.stats.connected:
            self.stats.dropped += 1
            return
        try:
            self.queue.put_nowait((self.topic(leaf), json.dumps(payload).encode()))
        except asyncio.QueueFull:
            self.stats.dropped += 1

    # -- the connection task ------------------------------------------------------------------
    async def run(self) -> None:
        """Connect, publish, listen; reconnect forever (cancel to stop)."""
        import aiomqtt

        delay = 0.5
        while True:
            try:
                async with aiomqtt.Client(self.host, self.port, identifier=f"offboard-{self._sysid()}",
                                          timeout=3.0) as client:
                    self.stats.connected = True
                    delay = 0.5
                    log.info("MQTT: connected to %s:%d", self.host, self.port)
                    if self._reference is not None:
                        await client.subscribe(self.topic("reference"))
                    async with asyncio.TaskGroup() as tg:
                        tg.create_task(self._send(client))
                        tg.create_task(self._status_loop())
                        if self._reference is not None:
                            tg.create_task(self._listen(client))
            except* (aiomqtt.MqttError, OSError) as eg:
                log.warning("MQTT: %s; reconnecting in %.1f s", eg.exceptions[0], delay)
            finally:
                if self.stats.connected:
                    self.stats.reconnects += 1
                self.stats.connected = False
                while not self.queue.empty():  # what was queued for a dead connection is dropped
                    self.queue.get_nowait()
                    self.stats.dropped += 1
            await asyncio.sleep(delay)
            delay = min(5.0, delay * 2.0)

    async def _send(self, client: Any) -> None:
        while True:
            topic, payload = await self.queue.get()
            await client.publish(topic, payload, qos=0)
            self.stats.published += 1

    async def _status_loop(self) -> None:
        while True:
            status = self._status() if self._status is not None else {}
            s = self.stats
            self.publish("status", status | {
                "published": s.published, "dropped": s.dropped, "reconnects": s.reconnects,
                "references": s.references, "references_refused": s.references_refused,
            })
            await asyncio.sleep(1.0)

    async def _listen(self, client: Any) -> None:
        assert self._reference is not None
        async for message in client.messages:
            why = None
            try:
                data = json.loads(message.payload)
                ref = tuple(float(data.get(k, 0.0)) for k in ("roll_deg", "pitch_deg", "yaw_deg"))
                finite = all(math.isfinite(x) for x in ref)
                why = self._reference(*ref) if finite else "non-finite reference"
            except (ValueError, TypeError, AttributeError) as exc:
                why = f"not a JSON reference: {exc}"
            if why:
                self.stats.references_refused += 1
                log.warning("MQTT reference refused: %s", why)
            else:
                self.stats.references += 1

    async def close(self, task: asyncio.Task[None]) -> None:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task
