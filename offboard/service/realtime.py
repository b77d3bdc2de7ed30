"""Real-time scheduling of the flight service's process (Linux): SCHED_FIFO and CPU affinity.

On a companion computer the control loop shares its cores with everything else (a camera pipeline, ROS, the
ground link): under the default time-sharing policy a sample that arrives while the core is busy waits for
the scheduler's next turn, and at the tail of the latency that wait is all there is. ``--rt-priority N``
puts the service under ``SCHED_FIFO`` at priority N (1–99): a sample then preempts every time-shared task at
once. The loop is event-driven (it sleeps in ``epoll_wait`` between datagrams), so it cannot starve the
machine; the kernel's RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``) bounds it anyway. Set on the
main thread before the event loop starts, so the threads it starts later (file writes) inherit it.
``--cpu LIST`` pins the process to those cores (e.g. one kept free of other work with ``isolcpus``).

Both need privilege: root, ``CAP_SYS_NICE`` or an ``rtprio`` limit (``ulimit -r``; /etc/security/limits.conf)
for the priority. A refusal is a start-up error that says so — a service asked to run real-time does not
quietly run without it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from offboard.errors import UsageError

__all__ = ["MAX_PRIORITY", "Realtime", "apply_realtime", "check_priority", "parse_cpus"]

MAX_PRIORITY = 99  # Linux SCHED_FIFO: 1..99


@dataclass(frozen=True, slots=True)
class Realtime:
    """``priority``: SCHED_FIFO priority (None: the default policy); ``cpus``: the cores to run on (None: all)."""

    priority: int | None = None
    cpus: frozenset[int] | None = None


def check_priority(priority: int) -> int:
    """``priority`` if it is a SCHED_FIFO priority (1..99), else UsageError."""
    if not 1 <= priority <= MAX_PRIORITY:
        raise UsageError(f"--rt-priority must be 1..{MAX_PRIORITY}, got {priority}")
    return priority


def parse_cpus(text: str) -> frozenset[int]:
    """``"0"``, ``"0,2"``, ``"1-3"``, ``"0,2-3"``: a set of core numbers (UsageError if malformed or empty)."""
    cpus: set[int] = set()
    try:
        for part in (p.strip() for p in text.split(",")):
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if lo > hi:
                    raise ValueError
                cpus.update(range(lo, hi + 1))
            else:
                cpus.add(int(part))
    except ValueError:
        raise UsageError(f"--cpu: not a list of cores (e.g. 0, 0,2 or 1-3): {text!r}") from None
    if not cpus or min(cpus) < 0:
        raise UsageError(f"--cpu: not a list of cores (e.g. 0, 0,2 or 1-3): {text!r}")
    return frozenset(cpus)


def apply_realtime(rt: Realtime) -> list[str]:
    """Put this thread (and so the threads it starts) under ``rt``; the lines saying what was done.

    UsageError, before anything flies, if the system refuses (privilege) or the cores do not exist."""
    done: list[str] = []
    if rt.priority is not None:
        check_priority(rt.priority)  # before anything changes
    if rt.cpus is not None:
        if not hasattr(os, "sched_setaffinity"):
            raise UsageError("--cpu: CPU affinity is not available on this system (Linux only)")
        allowed = os.sched_getaffinity(0)
        missing = sorted(rt.cpus - allowed)
        if missing:
            raise UsageError(f"--cpu: core(s) {', '.join(map(str, missing))} not available to this process "
                             f"(allowed: {', '.join(map(str, sorted(allowed)))})")
        os.sched_setaffinity(0, rt.cpus)
        done.append(f"pinned to core(s) {', '.join(map(str, sorted(rt.cpus)))}")
    if rt.priority is not None:
        if not hasattr(os, "sched_setscheduler"):
            raise UsageError("--rt-priority: SCHED_FIFO is not available on this system (Linux only)")
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt.priority))
        except PermissionError:
            raise UsageError(
                f"--rt-priority {rt.priority}: SCHED_FIFO not permitted — run as root, give the interpreter "
                f"CAP_SYS_NICE, or allow it with an rtprio limit (`ulimit -r {rt.priority}`, "
                "/etc/security/limits.conf); or leave the option out"
            ) from None
        done.append(f"SCHED_FIFO priority {rt.priority}")
    return done
