"""Shared fixtures: the real `sim-bridge` command on loopback ports."""

from __future__ import annotations

import contextlib
import heapq
import os
import random
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from offboard.experiments.fault_proxy import FaultProxy, Faults

os.environ.setdefault("MAVLINK20", "1")


def pytest_configure(config: pytest.Config) -> None:
    """.ci/run's second pass runs the tests against the compiled build: make sure they really import it."""
    if os.environ.get("OFFBOARD_EXPECT_COMPILED") == "1":
        from offboard.buildinfo import compiled_modules

        if not compiled_modules():
            raise pytest.UsageError("OFFBOARD_EXPECT_COMPILED=1 but this interpreter imports pure-Python offboard")


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _proc_stat(pid: int) -> list[str] | None:
    """/proc/PID/stat's fields after the name (state, ppid, ...); None for a process that has ended (Linux)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] == "Z" else fields  # a zombie has ended, only not yet been reaped


def process_alive(pid: int) -> bool:
    return _proc_stat(pid) is not None


def children_of(pid: int) -> list[int]:
    """The live processes whose parent is ``pid``."""
    return [int(p.name) for p in Path("/proc").iterdir()
            if p.name.isdigit() and (f := _proc_stat(int(p.name))) is not None and int(f[1]) == pid]


class Bridge:
    def __init__(self, proc: subprocess.Popen[str], ports: list[int], log: Path, log_file: Any) -> None:
        self.proc = proc
        self.ports = ports
        self.log = log
        self._log_file = log_file

    @property
    def port(self) -> int:
        return self.ports[0]

    def stop(self, sig: int = signal.SIGTERM) -> int:
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
                try:
                    return self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
                    raise
            return int(self.proc.returncode)
        finally:
            self._log_file.close()

    def log_text(self) -> str:
        return self.log.read_text()


def _msgid(data: bytes) -> int | None:
    """The message id of a datagram's first MAVLink 2 (0xFD) or 1 (0xFE) frame."""
    if len(data) > 10 and data[0] == 0xFD:
        return int.from_bytes(data[7:10], "little")
    if len(data) > 6 and data[0] == 0xFE:
        return data[5]
    return None


class UdpRelay:
    """vehicle (udpout → ``bridge_port``) ⇄ relay ⇄ service (udpin on ``service_port``), seeded: towards the
    service it drops ``loss``, duplicates ``dup`` and delays datagrams by a random 0..``jitter_s`` (so some
    arrive out of order); towards the vehicle it drops ``loss_up`` and holds the datagrams numbered in
    ``late_up`` (counted among those carrying a message id in ``late_up_ids``) for ``late_up_s``, and
    drops the first datagram holding each byte string in ``drop_up_once``. ``block`` withholds message ids
    from the service, ``thin`` passes one in n of a message id (a slower stream). ``counts`` covers both
    directions."""

    def __init__(
        self, *, loss: float, dup: float = 0.0, jitter_s: float = 0.0, loss_up: float = 0.0, seed: int = 7
    ) -> None:
        self.bridge_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_side.bind(("127.0.0.1", 0))
        self.service_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.service_side.bind(("127.0.0.1", 0))
        self.bridge_port = int(self.bridge_side.getsockname()[1])
        self.service_port = free_port()
        self.loss, self.dup, self.jitter_s, self.loss_up = loss, dup, jitter_s, loss_up
        self.late_up: set[int] = set()
        self.late_up_ids: set[int] = set()
        self.late_up_s = 0.0
        self.drop_up_once: set[bytes] = set()
        self._up_seen = 0
        self._up_queue: list[tuple[float, int, bytes]] = []
        self.rng = random.Random(seed)
        self.counts = {"dropped": 0, "duplicated": 0, "passed": 0, "from_service": 0, "to_service": 0}
        self.block: set[int] = set()  # MAVLink 2 message ids withheld from the service (changeable at run time)
        self.thin: dict[int, int] = {}  # message id -> n: only one in n of them passed to the service
        self._thin_seen: dict[int, int] = {}
        self._queue: list[tuple[float, int, bytes]] = []
        self.to_service_log: list[tuple[float, bytes]] = []  # (monotonic time, datagram) passed to the service
        self._n = 0
        self._bridge_addr: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        socks = [self.bridge_side, self.service_side]
        while not self._stop.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, data = heapq.heappop(self._queue)
                with contextlib.suppress(OSError):
                    self.service_side.sendto(data, ("127.0.0.1", self.service_port))
                    self.counts["to_service"] += 1
                    self.to_service_log.append((time.monotonic(), data))
            while self._up_queue and self._up_queue[0][0] <= now and self._bridge_addr is not None:
                _, _, data = heapq.heappop(self._up_queue)
                with contextlib.suppress(OSError):
                    self.bridge_side.sendto(data, self._bridge_addr)
            due = [q[0][0] for q in (self._queue, self._up_queue) if q]
            wait = max(0.0, min(0.01, min(due) - now)) if due else 0.01
            ready, _, _ = select.select(socks, [], [], wait)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.bridge_side:
                    self._bridge_addr = addr
                    if self.block and len(data) > 10 and int.from_bytes(data[7:10], "little") in self.block:
                        continue
                    if self.thin and (mid := _msgid(data)) in self.thin:
                        self._thin_seen[mid] = seen = self._thin_seen.get(mid, 0) + 1
                        if seen % self.thin[mid]:
                            continue
                    if self.rng.random() < self.loss:
                        self.counts["dropped"] += 1
                        continue
                    copies = 2 if self.rng.random() < self.dup else 1
                    self.counts["duplicated"] += copies - 1
                    for _ in range(copies):
                        self._n += 1
                        t = time.monotonic() + self.rng.uniform(0.0, self.jitter_s)
                        heapq.heappush(self._queue, (t, self._n, data))
                    self.counts["passed"] += 1
                elif s is self.service_side:
                    self.counts["from_service"] += 1
                    if self._bridge_addr is None:
                        continue
                    if self.rng.random() < self.loss_up:
                        self.counts["dropped"] += 1
                        continue
                    hit = next((b for b in self.drop_up_once if b in data), None)
                    if hit is not None:
                        self.drop_up_once.discard(hit)
                        self.counts["dropped"] += 1
                        continue
                    self.counts["passed"] += 1
                    if _msgid(data) in self.late_up_ids:
                        self._up_seen += 1
                        if self._up_seen in self.late_up:
                            self._n += 1
                            heapq.heappush(self._up_queue, (time.monotonic() + self.late_up_s, self._n, data))
                            self.counts["late"] = self.counts.get("late", 0) + 1
                            continue
                    with contextlib.suppress(OSError):
                        self.bridge_side.sendto(data, self._bridge_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.bridge_side.close()
        self.service_side.close()


@pytest.fixture
def start_bridge(tmp_path: Path) -> Iterator[Callable[..., Bridge]]:
    bridges: list[Bridge] = []

    def start(*args: str, links: list[str] | None = None, connect_urls: list[str] | None = None) -> Bridge:
        """``links``: schemes, each on a fresh loopback port; ``connect_urls``: exact URLs instead."""
        ports: list[int] = []
        connect: list[str] = []
        if connect_urls is not None:
            for url in connect_urls:
                ports.append(int(url.rsplit(":", 1)[1]))
                connect += ["--connect", url]
        for spec in ([] if connect_urls is not None else links or ["udpout"]):
            port = free_port(socket.SOCK_STREAM if spec.startswith("tcp") else socket.SOCK_DGRAM)
            ports.append(port)
            connect += ["--connect", f"{spec}:127.0.0.1:{port}"]
        log = tmp_path / f"bridge{len(bridges)}.log"
        log_file = log.open("w")
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_bridge.cli", *connect, *args, "--log-level", "INFO"],
            stdout=subprocess.DEVNULL, stderr=log_file, text=True,
        )
        b = Bridge(proc, ports, log, log_file)
        bridges.append(b)
        return b

    yield start
    for b in bridges:
        with contextlib.suppress(Exception):
            b.stop()


@pytest.fixture
def proxy() -> Iterator[Callable[..., FaultProxy]]:
    """Fault-injection proxies (offboard.experiments.fault_proxy), started, and closed after the test."""
    made: list[FaultProxy] = []

    def make(down: Faults, up: Faults | None = None, seed: int = 3) -> FaultProxy:
        p = FaultProxy(down, up, seed=seed)
        p.start()
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()
