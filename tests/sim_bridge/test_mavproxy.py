"""MAVProxy, as a newcomer would use it: change mode and arm by name; a monitor on a second link watches."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from pymavlink import mavutil

from .conftest import Bridge, gcs, recv, run_mavproxy

M = mavutil.mavlink


def test_mavproxy_modes_and_arming_ardupilot(start_bridge: Callable[..., Bridge], tmp_path: Path) -> None:
    b = start_bridge("--flavour", "ardupilot", links=["udpout", "udpin"])
    out = run_mavproxy(b.ports[0], tmp_path, [("mode GUIDED", 1.5), ("arm throttle", 1.5)], modules="param,mode,arm")
    monitor = gcs(b.ports[1], listen=False)
    hb = recv(monitor, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert hb is not None, out
    assert mavutil.mode_string_v10(hb) == "GUIDED", out
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, out
    assert "ARMED" in out and "GUIDED" in out


def test_mavproxy_arms_px4(start_bridge: Callable[..., Bridge], tmp_path: Path) -> None:
    """MAVProxy's `mode NAME` is broken for PX4 in MAVProxy itself (it passes pymavlink's px4_map tuple
    as param1: "required argument is not a float"), against real PX4 too; QGC is the PX4 mode switcher."""
    b = start_bridge("--flavour", "px4", links=["udpout", "udpin"])
    out = run_mavproxy(b.ports[0], tmp_path, [("arm throttle", 1.5)], modules="param,mode,arm")
    monitor = gcs(b.ports[1], listen=False)
    hb = recv(monitor, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert hb is not None, out
    assert mavutil.mode_string_v10(hb) == "POSCTL", out
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, out
    assert "COMPONENT_ARM_DISARM: ACCEPTED" in out
