"""The `sim-bridge` command as a user runs it: signals, bad options, TCP, sysid."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable

import pytest
from pymavlink import mavutil

from .conftest import Bridge, gcs, recv

M = mavutil.mavlink


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_runs_until_signal_and_exits_0(start_bridge: Callable[..., Bridge], sig: int) -> None:
    b = start_bridge()
    gcs(b.port)  # it is up and talking
    assert b.stop(sig) == 0
    assert "Traceback" not in b.log_text()


def test_console_script_is_installed() -> None:
    exe = shutil.which("sim-bridge")
    assert exe is not None
    out = subprocess.run([exe, "--help"], check=False, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "--flavour" in out.stdout and "--lockstep" in out.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--connect", "udpout:127.0.0.1"], "expected one of"),
        (["--connect", "ftp:127.0.0.1:57600"], "unknown scheme"),
        (["--sysid", "0"], "sysid and compid must be in 1..255"),
        (["--params", "/nonexistent/plant.toml"], "error"),
    ],
)
def test_bad_options_exit_2_with_a_clear_error(args: list[str], message: str) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", *args], check=False, capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 2, out.stderr
    assert message in out.stderr and "Traceback" not in out.stderr


def test_flavour_must_be_known() -> None:
    out = subprocess.run([sys.executable, "-m", "sim_bridge.cli", "--flavour", "betaflight"],
                         check=False, capture_output=True, text=True, timeout=30)
    assert out.returncode == 2 and "invalid choice" in out.stderr


def test_port_in_use_is_an_error_not_a_traceback() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "sim_bridge.cli", "--connect", f"udpin:127.0.0.1:{port}"],
                             check=False, capture_output=True, text=True, timeout=30)
    assert out.returncode == 1 and "sim-bridge: error:" in out.stderr and "Traceback" not in out.stderr


def test_tcp_server_with_sysid(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "ardupilot", "--sysid", "7", links=["tcpin"])
    m = None
    deadline = time.monotonic() + 10
    while m is None and time.monotonic() < deadline:
        try:
            m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{b.port}", source_system=255, dialect="ardupilotmega",
                                           autoreconnect=False)
        except OSError:  # pymavlink raises while the server is still starting
            time.sleep(0.2)
    assert m is not None
    try:
        hb = m.wait_heartbeat(timeout=5)
        assert hb is not None and hb.get_srcSystem() == 7 and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
        m.mav.param_request_read_send(7, 1, b"GUID_TIMEOUT", -1)
        pv = recv(m, "PARAM_VALUE", 3.0)
        assert pv is not None and pv.param_id == "GUID_TIMEOUT" and pv.param_value == pytest.approx(3.0)
    finally:
        m.close()

