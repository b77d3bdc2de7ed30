"""Live tuning over MAVLink, wired to the flight loop: the parameter server, the tuner, persistence.

A PARAM_SET addressed to the service arrives in the datagram callback, like the ATTITUDE samples, so
validation and the staging of the new controller happen between two control steps by construction; the
flight loop swaps it in at the start of the next sample (bumpless, :meth:`FlightLoop.stage`). Accepted
changes are written to the :class:`~offboard.service.param_store.TuneStore` by a background task, off
the control path.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable

from offboard.link.param_server import ParamServer
from offboard.link.session import AutopilotSession
from offboard.service.flight import FlightLoop
from offboard.service.param_store import NOT_PERSISTED, TuneStore
from offboard.service.telemetry import Telemetry
from offboard.service.tuning import PER_SAMPLE, POLE_NAMES, Applied, Tuner

__all__ = ["LiveParams"]

log = logging.getLogger(__name__)


class LiveParams:
    """Serves ``tuner``'s table as component ``compid`` and applies accepted changes to ``loop``."""

    def __init__(
        self,
        session: AutopilotSession,
        loop: FlightLoop,
        tuner: Tuner,
        *,
        compid: int,
        telemetry: Telemetry,
        store: TuneStore | None = None,
        on_applied: Callable[[Applied], None] | None = None,
    ) -> None:
        self.session = session
        self.loop = loop
        self.tuner = tuner
        self.telemetry = telemetry
        self.store = store
        self._on_applied = on_applied
        self.base = dict(tuner.flown)  # the file's values: what persistence compares against
        self.server = ParamServer(tuner.table, session.send, lambda: session.link.codec.sysid, compid)
        self.server.after_refusal = self._refused
        tuner.listener = self._changed
        self._unsub = [
            session.subscribe_any("PARAM_REQUEST_LIST", self.server.on_request_list),
            session.subscribe_any("PARAM_REQUEST_READ", self.server.on_request_read),
            session.subscribe_any("PARAM_SET", self.server.on_set),
        ]
        self._dirty = asyncio.Event()

    def close(self) -> None:
        for u in self._unsub:
            u()

    # -- a set accepted / refused ----------------------------------------------------------
    def _changed(self, name: str, value: float, applied: Applied | None, dependents: list[str]) -> None:
        for n in dependents:
            self.server.announce(n)
        if applied is None:
            return
        self.apply(applied)
        log.info("parameter %s = %g applied%s", name, value, f" (with {', '.join(dependents)})" if dependents else "")

    def apply(self, applied: Applied) -> None:
        loop = self.loop
        loop.stage(applied.setup, applied.recipe)
        loop.envelope = applied.envelope
        loop.vertical.hover_thrust = applied.hover_thrust
        loop.reference_offset = applied.reference_offset_rad
        self.telemetry.rate_hz = applied.telemetry_hz
        if self._on_applied is not None:
            self._on_applied(applied)
        self._dirty.set()

    def replace_tuner(self, tuner: Tuner) -> None:
        """The table carried to a new rate (same names and order): serve it, and tell the ground station
        every value (the per-sample ones changed)."""
        self.tuner = tuner
        self.server.table = tuner.table
        tuner.listener = self._changed
        for n in tuner.table.names:
            self.server.announce(n)

    def _refused(self) -> None:
        reverted, self.tuner.reverted = self.tuner.reverted, []
        for n in reverted:
            self.server.announce(n)

    # -- resume and persistence ------------------------------------------------------------
    def tuned(self) -> dict[str, float]:
        """What differs from the file's design (what persistence keeps)."""
        flown = self.tuner.flown
        return {n: v for n, v in flown.items() if n not in NOT_PERSISTED and v != self.base.get(n)}

    def resume(self, values: dict[str, float], stored_rate_hz: float | None) -> list[str]:
        """Apply stored tuned values at once (held, then released: all or nothing); lines to print."""
        table = self.tuner.table
        rate = 1.0 / self.tuner.ts_s
        design_names = PER_SAMPLE | POLE_NAMES
        lines = []
        if stored_rate_hz is not None and abs(stored_rate_hz / rate - 1.0) > 0.02:
            skipped = sorted(design_names & set(values))
            if skipped:
                lines.append(
                    f"tuned at {stored_rate_hz:.1f} Hz, flying at {rate:.1f} Hz: per-sample design values "
                    f"not resumed ({', '.join(skipped)})"
                )
            values = {k: v for k, v in values.items() if k not in design_names}
        unknown = sorted(k for k in values if k not in table)
        if unknown:
            lines.append(f"unknown tuned names ignored: {', '.join(unknown)}")
        values = {k: v for k, v in values.items() if k in table and k not in NOT_PERSISTED}
        if values:
            lines += [f"resumed {line}" for line in self.tuner.apply_all(values)]
        return lines

    async def persist_forever(self) -> None:
        """Write the tuned values after each accepted change (coalesced), off the control path."""
        if self.store is None:
            return
        while True:
            await self._dirty.wait()
            await asyncio.sleep(0.2)  # coalesce a burst of sets into one write
            self._dirty.clear()
            try:
                await asyncio.to_thread(self.store.save, self.tuned(), 1.0 / self.tuner.ts_s)
            except OSError as exc:
                log.error("could not save tuned values to %s: %s", self.store.path, exc)

    async def flush(self) -> None:
        if self.store is not None and self._dirty.is_set():
            self._dirty.clear()
            with contextlib.suppress(OSError):
                await asyncio.to_thread(self.store.save, self.tuned(), 1.0 / self.tuner.ts_s)
