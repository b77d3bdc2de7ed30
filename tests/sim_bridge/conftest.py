"""Talk to the real `sim-bridge` (started by the root conftest's ``start_bridge``) with pymavlink."""

from __future__ import annotations

import contextlib
import os
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from tests.conftest import Bridge, free_port, start_bridge

__all__ = ["Bridge", "free_port", "start_bridge"]

os.environ.setdefault("MAVLINK20", "1")


_OPEN: list[Any] = []


@pytest.fixture(autouse=True)
def _close_peers() -> Iterator[None]:
    yield
    while _OPEN:
        with contextlib.suppress(Exception):
            _OPEN.pop().close()


def gcs(port: int, *, listen: bool = True, sysid: int = 255, compid: int = 190) -> Any:
    """A pymavlink peer: listening (for udpout bridges) or sending to the bridge (udpin/tcpin)."""
    url = f"udpin:127.0.0.1:{port}" if listen else f"udpout:127.0.0.1:{port}"
    m = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid, dialect="ardupilotmega")
    _OPEN.append(m)
    hb = None
    deadline = time.monotonic() + 10.0
    while hb is None and time.monotonic() < deadline:
        if not listen:  # announce ourselves until the bridge (still starting, perhaps) answers
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.wait_heartbeat(timeout=0.5 if not listen else 10.0)
    assert hb is not None, "no HEARTBEAT from sim-bridge"
    m.target_system, m.target_component = 1, 1
    return m


def recv(m: Any, mtype: str | list[str], timeout: float = 3.0, cond: Callable[[Any], bool] | None = None) -> Any:
    """The next message of ``mtype`` (satisfying ``cond``) within ``timeout`` s, else None."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = m.recv_match(type=mtype, blocking=True, timeout=left)
        if msg is not None and (cond is None or cond(msg)):
            return msg
    return None


def command(m: Any, cmd: int, *params: float, timeout: float = 3.0) -> int:
    p = [*params, *[0.0] * (7 - len(params))]
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    ack = recv(m, "COMMAND_ACK", timeout, lambda a: a.command == cmd)
    assert ack is not None, f"no COMMAND_ACK for {cmd}"
    return int(ack.result)


def recv_until(m: Any, types: list[str], done: Callable[[list[Any]], bool], timeout: float = 3.0) -> list[Any]:
    """Collect messages of ``types`` until ``done(collected)`` or the timeout."""
    out: list[Any] = []
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0 and not done(out):
        msg = m.recv_match(type=types, blocking=True, timeout=left)
        if msg is not None:
            out.append(msg)
    return out


def set_param(m: Any, name: str, value: float) -> None:
    m.param_set_send(name, value)
    pv = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == name)
    assert pv is not None and pv.param_value == pytest.approx(value)


def set_px4_int_param(m: Any, name: str, value: int) -> None:
    """PX4 carries INT32 parameters byte-wise in the float field (as QGC and MAVSDK send them)."""
    wire = struct.unpack("<f", struct.pack("<i", value))[0]
    m.mav.param_set_send(1, 1, name.encode(), wire, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    pv = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == name)
    assert pv is not None and pv.param_type == mavutil.mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == value


def run_mavproxy(port: int, workdir: Path, commands: list[tuple[str, float]], modules: str = "param",
                 master: str | None = None) -> str:
    """Run MAVProxy headless on ``udpin:127.0.0.1:port`` (or ``master``); once it has seen the vehicle, type
    ``commands`` (each then waiting its seconds) and return everything it printed."""
    proc = subprocess.Popen(
        ["mavproxy.py", f"--master={master or f'udpin:127.0.0.1:{port}'}", f"--default-modules={modules}",
         f"--state-basedir={workdir}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=workdir,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},  # line by line, so we can see when it is ready
    )
    assert proc.stdin is not None and proc.stdout is not None
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)  # type: ignore[union-attr]
    reader.start()
    try:
        deadline = time.monotonic() + 60.0
        while not any("Detected vehicle" in ln for ln in lines):
            seen = "".join(lines)
            assert time.monotonic() < deadline and proc.poll() is None, f"MAVProxy did not see the vehicle:\n{seen}"
            time.sleep(0.1)
        for cmd, wait in [("set param_ftp 0", 0.2), *commands, ("exit", 0.0)]:
            proc.stdin.write(cmd + "\n")
            proc.stdin.flush()
            time.sleep(wait)
        proc.stdin.close()  # EOF: MAVProxy's input thread ends and it exits
        proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(timeout=5)
        if not proc.stdin.closed:
            proc.stdin.close()
        proc.stdout.close()
    return "".join(lines)
