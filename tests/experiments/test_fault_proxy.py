"""The fault-injection proxy does what it says, counted on raw sockets (the flights through it: tests/service/
test_faults.py)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

from offboard.experiments.fault_proxy import FaultProxy, Faults


def test_the_proxy_drops_delays_duplicates_and_corrupts_at_the_rates_set(proxy: Callable[..., FaultProxy]) -> None:
    p = proxy(Faults(loss=0.2, delay_s=0.02, jitter_s=0.01, dup=0.1, corrupt=0.1))
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    service = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    service.bind(("127.0.0.1", p.service_port))
    service.settimeout(0.5)
    n, got = 2000, []

    def receive() -> None:  # as it arrives: a full socket buffer would drop datagrams the proxy sent
        while True:
            try:
                got.append(service.recv(64))
            except TimeoutError:
                return

    reader = threading.Thread(target=receive)
    reader.start()
    try:
        for i in range(n):
            vehicle.sendto(i.to_bytes(4, "little") + bytes(28), ("127.0.0.1", p.vehicle_port))
            if i % 100 == 99:
                time.sleep(0.01)
        reader.join(timeout=10)
    finally:
        vehicle.close()
        service.close()
    c = p.down.counts
    assert c.received == n and abs(c.dropped / n - 0.2) < 0.03
    assert abs(c.duplicated / (n - c.dropped) - 0.1) < 0.03 and c.corrupted > 0
    assert len(got) == n - c.dropped + c.duplicated
    clean = [d for d in got if d[4:] == bytes(28) and int.from_bytes(d[:4], "little") < n]
    flipped = [d for d in got if d not in clean]
    assert all(sum(bin(b).count("1") for b in d[4:]) <= 1 for d in flipped)  # one bit, or one in the counter
    order = [int.from_bytes(d[:4], "little") for d in clean]
    assert order != sorted(order)  # jitter reordered some
