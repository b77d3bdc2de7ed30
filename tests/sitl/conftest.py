"""Real SITLs for the `sitl` group: PX4 (PX4_SITL_URL, PX4_SITL_GCS_URL) and ArduPilot (ARDUPILOT_SITL_URL,
ARDUPILOT_SITL_GCS_URL) — the service's link and a ground station's. A test of an autopilot nobody named is
skipped, saying so. The SITL is yours: the tests only connect to it (one at a time: the two share ports).

Every test owns its processes (``services``): each `offboard` it starts is stopped (SIGINT, then SIGKILL) when
the test ends, failed or not, and its exit awaited, so the next test finds the offboard port free. A ground
station (pymavlink, sending heartbeats: PX4 routes nothing to a silent listener) watches and, at the end, lands
the vehicle and waits for the autopilot to disarm it: every test leaves it landed and disarmed.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest
from pymavlink import mavutil

from offboard.link.ground_station import GroundStation
from tests.service.conftest import Service

M = mavutil.mavlink


@dataclass(frozen=True)
class Sitl:
    name: str  # "px4" / "ardupilot"
    url: str  # the service's link
    gcs_url: str  # a ground station's link
    hold: str  # where a hand-back must leave the vehicle
    external: str  # where the service flies


def sitl(name: str) -> Sitl:
    env = "PX4" if name == "px4" else "ARDUPILOT"
    url = os.environ.get(f"{env}_SITL_URL")
    if not url:
        pytest.skip(f"no {name} SITL named: set {env}_SITL_URL (and {env}_SITL_GCS_URL), e.g. udpin:127.0.0.1:14540")
    gcs = os.environ.get(f"{env}_SITL_GCS_URL", "udpin:127.0.0.1:14550")
    if name == "px4":
        return Sitl(name, url, gcs, "LOITER", "OFFBOARD")
    return Sitl(name, url, gcs, "BRAKE", "GUIDED_NOGPS")


class Gcs(GroundStation):
    """A ground station on the SITL's GCS link (:class:`offboard.link.ground_station.GroundStation`): ATTITUDE at
    50 Hz, position at 10 Hz; knows which SITL it watches."""

    def __init__(self, s: Sitl) -> None:
        self.sitl = s
        super().__init__(s.gcs_url, streams={M.MAVLINK_MSG_ID_ATTITUDE: 50.0,
                                              M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0})
        assert self.flavour == s.name, f"{s.gcs_url} is a {self.flavour} autopilot, not {s.name}"


@pytest.fixture
def services() -> Iterator[Callable[..., Service]]:
    """Start `offboard` subcommands that this test owns: stopped and awaited at its end, pass or fail."""
    running: list[Service] = []

    def start(*args: str, command: str = "run") -> Service:
        s = Service(list(args), command=command)
        running.append(s)
        return s

    yield start
    for s in running:
        if s.proc.poll() is None:
            s.proc.send_signal(signal.SIGINT)  # a hand-back, as a user's Ctrl-C
            with contextlib.suppress(subprocess.TimeoutExpired):
                s.proc.wait(timeout=8)
        s.kill()  # SIGKILL if still running; its exit awaited, its output closed


def ground_station(name: str) -> Iterator[Gcs]:
    g = Gcs(sitl(name))
    try:
        yield g
    finally:
        try:
            g.land_and_disarm()
        finally:
            g.close()


@pytest.fixture
def px4() -> Iterator[Gcs]:
    yield from ground_station("px4")


@pytest.fixture
def ardupilot() -> Iterator[Gcs]:
    yield from ground_station("ardupilot")
