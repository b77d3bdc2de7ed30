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
import math
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink import mavutil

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


class Gcs:
    """A ground station on the autopilot's GCS link: heartbeats at 1 Hz, ATTITUDE at 50 Hz, position at 10 Hz."""

    def __init__(self, s: Sitl) -> None:
        self.sitl = s
        self.m = mavutil.mavlink_connection(s.gcs_url, source_system=255, source_component=190,
                                            dialect="ardupilotmega")
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeats, daemon=True)
        self._beat.start()
        hb = self.m.wait_heartbeat(timeout=30)
        assert hb is not None, f"no HEARTBEAT from {s.name} on {s.gcs_url}"
        self.sysid = hb.get_srcSystem()
        self.m.target_system, self.m.target_component = self.sysid, 1
        for msgid, us in ((30, 20000), (32, 100000)):
            self.m.mav.command_long_send(self.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, us, 0, 0, 0, 0, 0)

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            time.sleep(1.0)

    def close(self) -> None:
        self._stop.set()
        self.m.close()

    def drain(self) -> None:
        while self.m.recv_match(blocking=False) is not None:
            pass

    def heartbeat(self, timeout: float = 3.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hb = self.m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb is not None and hb.get_srcComponent() == 1 and hb.get_srcSystem() == self.sysid:
                return hb
        raise AssertionError("no HEARTBEAT from the autopilot")

    def wait_mode(self, name: str, timeout: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout
        seen = None
        while time.monotonic() < deadline:
            hb = self.heartbeat()
            seen = mavutil.mode_string_v10(hb)
            if seen == name:
                return hb
        raise AssertionError(f"{self.sitl.name} not in {name} within {timeout} s (in {seen})")

    def collect(self, seconds: float) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.m.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT", "STATUSTEXT"],
                                    blocking=True, timeout=left)
            if msg is not None and msg.get_srcComponent() == 1:
                out.append(msg)
        return out

    def land_and_disarm(self, timeout: float = 120.0) -> None:
        """Leave the vehicle as found: land (PX4: NAV_LAND; ArduPilot: LAND mode), wait for its own disarm."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.sitl.name == "px4":
                self.m.mav.command_long_send(self.sysid, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, math.nan, math.nan,
                                             math.nan, 0)
            else:
                self.m.mav.command_long_send(self.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 9, 0, 0, 0, 0, 0)
            hb = self.heartbeat()
            if not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                return
            time.sleep(2.0)
        raise AssertionError("the vehicle did not land and disarm")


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
