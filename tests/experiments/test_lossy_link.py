"""Lost datagrams do not change a lockstep flight: every sample is applied exactly once.

A seeded relay on 127.0.0.1 drops a fraction of the datagrams in both directions between
sim-bridge and `offboard loopback`. A lost setpoint is re-sent when the plant repeats its
unchanged state; a lost answer is replaced by the plant's repeat of its new state. The flight
must be the one flown over a perfect link.
"""

from __future__ import annotations

import contextlib
import json
import random
import select
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator

import pytest

from tests.conftest import Bridge, free_port


class LossyRelay:
    """bridge (udpout → ``bridge_port``) ⇄ relay ⇄ service (udpin on ``service_port``), dropping ``loss``."""

    def __init__(self, loss: float, seed: int) -> None:
        self.bridge_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_side.bind(("127.0.0.1", 0))
        self.service_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.service_side.bind(("127.0.0.1", 0))
        self.bridge_port = self.bridge_side.getsockname()[1]
        self.service_port = free_port()
        self.loss = loss
        self.rng = random.Random(seed)
        self.dropped = 0
        self.passed = 0
        self._bridge_addr: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        socks = [self.bridge_side, self.service_side]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.bridge_side:
                    self._bridge_addr = addr
                    dest: tuple[str, int] | None = ("127.0.0.1", self.service_port)
                    out = self.service_side
                else:
                    dest, out = self._bridge_addr, self.bridge_side
                if dest is None:
                    continue
                if self.rng.random() < self.loss:
                    self.dropped += 1
                    continue
                self.passed += 1
                with contextlib.suppress(OSError):  # the service may not listen yet
                    out.sendto(data, dest)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.bridge_side.close()
        self.service_side.close()


@pytest.fixture
def relay() -> Iterator[Callable[[float], LossyRelay]]:
    made: list[LossyRelay] = []

    def make(loss: float) -> LossyRelay:
        r = LossyRelay(loss, seed=1214 + len(made))
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def test_a_lossy_link_flies_the_same_flight(
    start_bridge: Callable[..., Bridge], relay: Callable[[float], LossyRelay]
) -> None:
    reports = {}
    for loss in (0.0, 0.01):
        r = relay(loss)
        bridge = start_bridge("--lockstep", "--flavour", "px4", connect_urls=[f"udpout:127.0.0.1:{r.bridge_port}"])
        out = subprocess.run(
            [sys.executable, "-m", "offboard.cli", "loopback", "--json", "--no-plots",
             "--connect", f"udpin:127.0.0.1:{r.service_port}", "--params", "flyable", "--ts", "0.01",
             "--duration", "8", "--variants", "ndo"],
            check=False, capture_output=True, text=True, timeout=300,
        )
        assert out.returncode == 0, out.stderr
        reports[loss] = (json.loads(out.stdout), r.dropped, r.passed)
        bridge.stop()
    clean, _, _ = reports[0.0]
    lossy, dropped, passed = reports[0.01]
    assert dropped > 5 and passed > 1000  # the relay really lost datagrams
    assert lossy["loopback"]["variants"]["ndo"]["resent"] > 0  # and some of them were our setpoints
    assert lossy["variants"] == clean["variants"]  # every figure of merit identical
