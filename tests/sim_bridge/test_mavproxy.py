"""MAVProxy, as a newcomer would use it: change mode and arm by name; a monitor on a second link watches."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest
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


@pytest.mark.long
def test_mavproxy_signed_with_the_same_passphrase_arms_a_signing_bridge_and_unsigned_does_not(
    start_bridge: Callable[..., Bridge], tmp_path: Path
) -> None:
    """MAVProxy's own signing (`signing key PASSPHRASE`) against `sim-bridge --signing-key FILE` holding the
    same passphrase: the key derivation and the signatures agree with an implementation that is not ours."""
    key = tmp_path / "signing.key"
    key.write_text("offboard-test-passphrase\n")
    for signed in (False, True):
        b = start_bridge("--flavour", "px4", "--signing-key", str(key), links=["udpout", "udpin"])
        cmds = [("signing key offboard-test-passphrase", 1.0)] if signed else []
        out = run_mavproxy(b.ports[0], tmp_path, [*cmds, ("arm throttle", 2.0)], modules="param,arm,signing")
        monitor = gcs(b.ports[1], listen=False)  # unsigned telemetry is still readable
        hb = recv(monitor, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
        assert hb is not None, out
        assert bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == signed, out
        b.stop()
        refused = int(re.search(r"(\d+) refused for signing", b.log_text())[1])  # type: ignore[index]
        assert (refused == 0) == signed, b.log_text()
