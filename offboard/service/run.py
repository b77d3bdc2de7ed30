"""`offboard run`: the flight service's process — one supervisor per vehicle, signals handled here.

SIGINT and SIGTERM are taken over explicitly (a service started in the background by a script may
inherit SIGINT ignored): the first asks for a clean hand-back; the process ends within
``EXIT_DEADLINE_S`` of it whatever the vehicle does, since the autopilot's own failsafe covers a
silent companion. Before the watch phase (handshake, configuration, engaging) a signal cancels
at once: the service was not in control.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal

from offboard.control.params import ParamSet
from offboard.service.supervisor import RunConfig, Supervisor

__all__ = ["EXIT_DEADLINE_S", "run_service", "serve"]

log = logging.getLogger(__name__)
EXIT_DEADLINE_S = 4.8


async def _serve(sup: Supervisor) -> int:
    loop = asyncio.get_running_loop()
    task = asyncio.create_task(sup.run())
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    try:
        waiter = asyncio.create_task(stop.wait())
        done, _ = await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
        if task in done:
            waiter.cancel()
            return task.result()
        print("stop requested", flush=True)
        sup.request_stop()
        if not sup.watching:
            task.cancel()
        try:
            return await asyncio.wait_for(task, EXIT_DEADLINE_S)
        except asyncio.CancelledError:
            return 0  # stopped before taking control
        except TimeoutError:
            log.error("hand-back not finished within %.1f s: leaving it to the autopilot's failsafe", EXIT_DEADLINE_S)
            return 10
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(Exception):
                loop.remove_signal_handler(sig)
        if not task.done():
            task.cancel()
            with contextlib.suppress(BaseException):
                await task


def serve(sup: Supervisor) -> int:
    """Run ``sup`` in its own event loop with the signals handled here; its exit code."""
    return asyncio.run(_serve(sup))


def run_service(pset: ParamSet, config: RunConfig) -> int:
    """Run until SIGINT/SIGTERM; the exit code (0 after a clean hand-back or if never in control)."""
    return serve(Supervisor(pset, config))
