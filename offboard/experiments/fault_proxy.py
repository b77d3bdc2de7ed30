"""A UDP proxy that makes a link bad on purpose: loss, delay, jitter, duplication, reordering, corruption, cuts.

    vehicle (udpout → ``vehicle_port``) ⇄ proxy ⇄ service (udpin on ``service_port``)

Each direction has its own :class:`Faults` (seeded: a run is reproducible). A datagram is dropped with
probability ``loss``; otherwise it leaves after ``delay_s`` plus a uniform 0..``jitter_s`` (so with jitter
some overtake others: reordering), doubled with probability ``dup``, and with probability ``corrupt`` one
random bit of it is flipped (the receiver's CRC check must catch it). :meth:`FaultProxy.cut` drops
everything both ways for a while: a link that dies and comes back. Counts per direction are kept.

Test tooling and a benchmark aid (``benchmarks/bench_faults.py``); it never touches anything but 127.0.0.1.
"""

from __future__ import annotations

import contextlib
import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from offboard.experiments.loop_bench import free_port

__all__ = ["FaultProxy", "Faults"]


@dataclass(frozen=True, slots=True)
class Faults:
    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    dup: float = 0.0
    corrupt: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "corrupt"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} is a probability in [0, 1], got {getattr(self, name)!r}")
        if self.delay_s < 0 or self.jitter_s < 0:
            raise ValueError("delay and jitter are >= 0 s")


@dataclass(slots=True)
class Counts:
    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    corrupted: int = 0
    sent: int = 0
    cut: int = 0


@dataclass(slots=True)
class _Direction:
    faults: Faults
    counts: Counts = field(default_factory=Counts)


class FaultProxy(threading.Thread):
    def __init__(self, down: Faults = Faults(), up: Faults | None = None, *, seed: int = 1) -> None:
        """``down``: vehicle → service (ATTITUDE); ``up``: service → vehicle (setpoints), default the same."""
        super().__init__(daemon=True)
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.service_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.service_side.bind(("127.0.0.1", 0))
        self.vehicle_port = int(self.vehicle_side.getsockname()[1])
        self.service_port = free_port()
        self.down = _Direction(down)
        self.up = _Direction(up if up is not None else down)
        self._rng = random.Random(seed)
        self._queue: list[tuple[float, int, bool, bytes]] = []  # (due, n, towards the service?, datagram)
        self._n = 0
        self._vehicle_addr: tuple[str, int] | None = None
        self._cut_until = 0.0
        self._halt = threading.Event()

    # -- control -------------------------------------------------------------------------------
    def cut(self, seconds: float) -> None:
        """Drop everything both ways for ``seconds`` from now."""
        self._cut_until = time.monotonic() + seconds

    @property
    def is_cut(self) -> bool:
        return time.monotonic() < self._cut_until

    def close(self) -> None:
        self._halt.set()
        if self.is_alive():
            self.join(timeout=2)

    # -- the relay -----------------------------------------------------------------------------
    def _admit(self, data: bytes, towards_service: bool, now: float) -> None:
        d = self.down if towards_service else self.up
        d.counts.received += 1
        if now < self._cut_until:
            d.counts.cut += 1
            return
        f = d.faults
        rng = self._rng
        if f.loss and rng.random() < f.loss:
            d.counts.dropped += 1
            return
        copies = 2 if f.dup and rng.random() < f.dup else 1
        d.counts.duplicated += copies - 1
        for _ in range(copies):
            out = data
            if f.corrupt and rng.random() < f.corrupt:
                b = bytearray(data)
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                out = bytes(b)
                d.counts.corrupted += 1
            due = now + f.delay_s + (rng.uniform(0.0, f.jitter_s) if f.jitter_s else 0.0)
            self._n += 1
            heapq.heappush(self._queue, (due, self._n, towards_service, out))

    def _deliver(self, now: float) -> None:
        while self._queue and self._queue[0][0] <= now:
            _, _, towards_service, data = heapq.heappop(self._queue)
            with contextlib.suppress(OSError):
                if towards_service:
                    self.service_side.sendto(data, ("127.0.0.1", self.service_port))
                    self.down.counts.sent += 1
                elif self._vehicle_addr is not None:
                    self.vehicle_side.sendto(data, self._vehicle_addr)
                    self.up.counts.sent += 1

    def run(self) -> None:
        socks = [self.vehicle_side, self.service_side]
        try:
            while not self._halt.is_set():
                now = time.monotonic()
                self._deliver(now)
                wait = min(0.01, max(0.0, self._queue[0][0] - now)) if self._queue else 0.01
                ready, _, _ = select.select(socks, [], [], wait)
                now = time.monotonic()
                for s in ready:
                    try:
                        data, addr = s.recvfrom(65536)
                    except OSError:
                        continue
                    if s is self.vehicle_side:
                        self._vehicle_addr = addr
                        self._admit(data, True, now)
                    else:
                        self._admit(data, False, now)
                self._deliver(now)
        finally:
            self.vehicle_side.close()
            self.service_side.close()
