"""Lost datagrams do not change a lockstep flight: every sample is applied exactly once.

A seeded relay on 127.0.0.1 drops a fraction of the datagrams in both directions between
sim-bridge and `offboard loopback`. A lost setpoint is re-sent when the plant repeats its
unchanged state; a lost answer is replaced by the plant's repeat of its new state. The flight
must be the one flown over a perfect link. So must a flight in which setpoints arrive late, after
the plant has repeated its state and the service has re-sent them (the plant must not step twice).
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable, Iterator

import pytest
from pymavlink import mavutil

from tests.conftest import Bridge, UdpRelay


@pytest.fixture
def relay() -> Iterator[Callable[[float], UdpRelay]]:
    made: list[UdpRelay] = []

    def make(loss: float) -> UdpRelay:
        r = UdpRelay(loss=loss, loss_up=loss, seed=1214 + len(made))
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def _fly(start_bridge: Callable[..., Bridge], r: UdpRelay) -> dict:
    bridge = start_bridge("--lockstep", "--flavour", "px4", connect_urls=[f"udpout:127.0.0.1:{r.bridge_port}"])
    out = subprocess.run(
        [sys.executable, "-m", "offboard.cli", "loopback", "--json", "--no-plots",
         "--connect", f"udpin:127.0.0.1:{r.service_port}", "--params", "flyable", "--ts", "0.01",
         "--duration", "8", "--variants", "ndo"],
        check=False, capture_output=True, text=True, timeout=300,
    )
    bridge.stop()
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.long
def test_a_lossy_link_flies_the_same_flight(
    start_bridge: Callable[..., Bridge], relay: Callable[[float], UdpRelay]
) -> None:
    reports = {}
    for loss in (0.0, 0.01):
        r = relay(loss)
        reports[loss] = (_fly(start_bridge, r), r.counts["dropped"], r.counts["passed"])
    clean, _, _ = reports[0.0]
    lossy, dropped, passed = reports[0.01]
    assert dropped > 5 and passed > 1000  # the relay really lost datagrams
    assert lossy["loopback"]["variants"]["ndo"]["resent"] > 0  # and some of them were our setpoints
    assert lossy["variants"] == clean["variants"]  # every figure of merit identical


@pytest.mark.long
def test_late_setpoints_and_a_lost_reset_fly_the_same_flight(
    start_bridge: Callable[..., Bridge], relay: Callable[[float], UdpRelay]
) -> None:
    """A stall longer than the plant's 0.2 s repeat makes a late setpoint look lost: the service re-sends
    it, and the original and its re-send both reach the plant. Found in CI (12-22): the flight shifted by
    a sample. The re-send carries the state it answers, and the plant answers it without stepping.
    And a lost SIM_RESET (CI, 12-22: the flight started level instead of tilted) is sent again."""
    clean = _fly(start_bridge, relay(0.0))
    r = relay(0.0)
    r.late_up_ids = {mavutil.mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET}  # loopback's output
    r.late_up, r.late_up_s = {8, 150, 420}, 0.5  # one at the first samples, two in flight
    r.drop_up_once = {b"SIM_RESET"}
    late = _fly(start_bridge, r)
    assert r.counts.get("late") == 3 and not r.drop_up_once and r.counts["dropped"] == 1
    assert late["loopback"]["variants"]["ndo"]["resent"] >= 3  # each looked lost and was re-sent
    assert late["variants"] == clean["variants"]
