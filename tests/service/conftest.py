"""`offboard run` as a user starts it (a subprocess on loopback ports), a sim-bridge, and a GCS peer.

The bridge gets two links: one to the service (PX4's offboard port, udp), one to a pymavlink ground
station, which watches modes and attitude and switches modes like a pilot would.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from offboard.experiments.fault_proxy import FaultProxy
from tests.conftest import Bridge, UdpRelay, free_port, start_bridge

__all__ = ["Bridge", "Service", "UdpRelay", "Vehicle", "free_port", "relay", "start_bridge", "vehicle"]

M = mavutil.mavlink


_EXEC_WITH_SIGINT_IGNORED = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])"
)


class Service:
    """A running `offboard run`; its output is collected line by line."""

    def __init__(self, args: list[str], *, ignore_sigint: bool = False, command: str = "run") -> None:
        cmd = [sys.executable, "-m", "offboard.cli", command, *args]
        if ignore_sigint:  # as a shell's background job: SIGINT ignored, and that survives exec
            cmd = [sys.executable, "-c", _EXEC_WITH_SIGINT_IGNORED, *cmd]
        # live-tuned values of shipped presets go to $XDG_STATE_HOME: never the user's home in a test
        state = os.environ.get("OFFBOARD_TEST_STATE_HOME") or tempfile.mkdtemp(prefix="offboard-state-")
        self.proc = subprocess.Popen(  # its own process group: kill() takes its children too (identify's pool)
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "XDG_STATE_HOME": state},
        )
        self.lines: list[str] = []
        assert self.proc.stdout is not None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in iter(self.proc.stdout.readline, ""):
            self.lines.append(line)

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def wait_for(self, pattern: str, timeout: float = 20.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if m := rx.search(line):
                    return m
            if self.proc.poll() is not None:
                time.sleep(0.2)
                for line in list(self.lines):
                    if m := rx.search(line):
                        return m
                raise AssertionError(f"offboard run exited {self.proc.returncode} before {pattern!r}:\n{self.output}")
            time.sleep(0.05)
        raise AssertionError(f"no {pattern!r} within {timeout} s:\n{self.output}")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> tuple[int, float]:
        """Send ``sig``; (exit code, seconds until the process ended)."""
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        code = self.proc.wait(timeout=timeout)
        self._reader.join(timeout=5)
        return code, time.monotonic() - t0

    def wait(self, timeout: float = 30.0) -> int:
        try:
            code = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:  # a failure that says what the service printed
            raise AssertionError(f"still running after {timeout:g} s:\n{self.output}") from None
        self._reader.join(timeout=5)
        return code

    def kill(self) -> None:
        """SIGKILL the service and every process of its group: a child left behind (identify's process pool)
        would hold the output pipe open, and the reader, and this, would wait on it for ever."""
        with contextlib.suppress(ProcessLookupError):  # the group gone: nothing left to hold the pipe
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()
        self._reader.join(timeout=5)
        if self.proc.stdout is not None and not self._reader.is_alive():
            self.proc.stdout.close()


class Vehicle:
    """sim-bridge with a service port and a GCS (pymavlink, listening on the bridge's second link)."""

    def __init__(self, bridge: Bridge, service_port: int, gcs: Any) -> None:
        self.bridge = bridge
        self.service_port = service_port
        self.gcs = gcs
        self.url = f"udpin:127.0.0.1:{service_port}"
        self.heartbeat: Any = None

    def recv(self, mtype: str | list[str], timeout: float = 3.0, cond: Callable[[Any], bool] | None = None) -> Any:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.gcs.recv_match(type=mtype, blocking=True, timeout=left)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.heartbeat = msg
            if cond is None or cond(msg):
                return msg
        return None

    def drain(self) -> None:
        """Forget what the GCS socket holds: what is read next is current."""
        while self.gcs.recv_match(blocking=False) is not None:
            pass

    def mode(self, timeout: float = 3.0) -> str:
        hb = self.recv("HEARTBEAT", timeout, lambda h: h.get_srcComponent() == 1)
        assert hb is not None, "no HEARTBEAT from the vehicle"
        return str(mavutil.mode_string_v10(hb))

    def wait_mode(self, name: str, timeout: float = 6.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hb = self.recv("HEARTBEAT", 1.5, lambda h: h.get_srcComponent() == 1)
            if hb is not None and mavutil.mode_string_v10(hb) == name:
                return hb
        last = self.heartbeat and mavutil.mode_string_v10(self.heartbeat)
        raise AssertionError(f"vehicle not in {name} within {timeout} s (last {last})")

    def command(self, cmd: int, *params: float, timeout: float = 3.0) -> int:
        p = [*params, *[0.0] * (7 - len(params))]
        for _ in range(3):
            self.gcs.mav.command_long_send(1, 1, cmd, 0, *p)
            ack = self.recv("COMMAND_ACK", timeout / 3, lambda a: a.command == cmd)
            if ack is not None:
                return int(ack.result)
        raise AssertionError(f"no COMMAND_ACK for {cmd}")

    def attitudes(self, seconds: float) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.gcs.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=left)
            if msg is not None:
                out.append(msg)
        return out

    def altitude_m(self, timeout: float = 3.0) -> float:
        lp = self.recv("LOCAL_POSITION_NED", timeout)
        assert lp is not None, "no LOCAL_POSITION_NED"
        return -float(lp.z)


@pytest.fixture
def vehicle(start_bridge: Callable[..., Bridge]) -> Iterator[Callable[..., Vehicle]]:
    opened: list[Any] = []

    def make(*bridge_args: str, relay: UdpRelay | FaultProxy | None = None, gcs_key: bytes | None = None) -> Vehicle:
        """``relay``: the service's link goes through it (the bridge sends to the relay); ``gcs_key``: the GCS
        signs with it (pymavlink's signing)."""
        service_port, gcs_port = free_port(), free_port()
        first = service_port
        if isinstance(relay, FaultProxy):
            first = relay.vehicle_port
        elif relay is not None:
            first = relay.bridge_port
        b = start_bridge(
            *bridge_args,
            connect_urls=[f"udpout:127.0.0.1:{first}", f"udpout:127.0.0.1:{gcs_port}"],
        )
        if relay is not None:
            service_port = relay.service_port
        gcs = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190, dialect="ardupilotmega"
        )
        opened.append(gcs)
        if gcs_key is not None:
            gcs.setup_signing(gcs_key, sign_outgoing=True)
        hb = gcs.wait_heartbeat(timeout=15)
        assert hb is not None, f"no HEARTBEAT from sim-bridge:\n{b.log_text()}"
        gcs.target_system, gcs.target_component = 1, 1
        # the GCS asks for its own streams on its own link
        for msgid, hz in ((M.MAVLINK_MSG_ID_ATTITUDE, 50), (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)):
            gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msgid, 1e6 / hz, 0, 0, 0, 0, 0)
        return Vehicle(b, service_port, gcs)

    yield make
    for g in opened:
        with contextlib.suppress(Exception):
            g.close()


@pytest.fixture
def service() -> Iterator[Callable[..., Service]]:
    running: list[Service] = []

    def start(*args: str, ignore_sigint: bool = False) -> Service:
        s = Service(list(args), ignore_sigint=ignore_sigint)
        running.append(s)
        return s

    yield start
    for s in running:
        s.kill()


@pytest.fixture
def relay() -> Iterator[Callable[..., UdpRelay]]:
    made: list[UdpRelay] = []

    def make(**kw: float) -> UdpRelay:
        r = UdpRelay(**kw)  # type: ignore[arg-type]
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
