"""Who may talk to `offboard run` and to sim-bridge, as a user sets it up: the same signing key file on both
(and in the ground station: pymavlink's signing), an unsigned or wrongly signed sender refused and counted, a
sysid allowlist, and setpoints that go to the autopilot only, never to a stranger that sent us a datagram."""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink import mavutil

from offboard.link.params import decode_param_value
from offboard.link.security import key_from_text
from tests.service.conftest import Service, Vehicle

M = mavutil.mavlink
COMPID = 191
PASSPHRASE = "offboard-test-passphrase"


def read_param(v: Vehicle, name: str) -> float:
    v.drain()
    for _ in range(3):
        v.gcs.mav.param_request_read_send(1, COMPID, name.encode(), -1)
        pv = v.recv("PARAM_VALUE", 1.0, lambda m: m.get_srcComponent() == COMPID and m.param_id == name)
        if pv is not None:
            return decode_param_value("px4", float(pv.param_value), int(pv.param_type))
    raise AssertionError(f"no PARAM_VALUE for {name}")


def set_param(v: Vehicle, name: str, value: float) -> float:
    v.drain()
    for _ in range(3):
        v.gcs.mav.param_set_send(1, COMPID, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        pv = v.recv("PARAM_VALUE", 1.0, lambda m: m.get_srcComponent() == COMPID and m.param_id == name)
        if pv is not None:
            return float(pv.param_value)
    raise AssertionError(f"no PARAM_VALUE for {name}")


class Stranger:
    """A pymavlink sender on its own socket that writes straight at a port, and keeps what comes back."""

    def __init__(self, port: int, sysid: int, key: bytes | None = None) -> None:
        self.c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=190,
                                            dialect="ardupilotmega")
        if key is not None:
            self.c.setup_signing(key, sign_outgoing=True)

    def received_types(self, seconds: float) -> set[str]:
        seen: set[str] = set()
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            m = self.c.recv_match(blocking=True, timeout=left)
            if m is not None:
                seen.add(m.get_type())
        return seen


def _refused(output: str) -> tuple[int, int, int]:
    m = re.search(r"frames refused: (\d+) malformed, (\d+) unsigned or wrongly signed, (\d+) from systems", output)
    assert m is not None, output
    return int(m[1]), int(m[2]), int(m[3])


def test_signed_service_and_vehicle_refuse_unsigned_and_wrongly_signed_senders(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    keyfile = tmp_path / "signing.key"
    keyfile.write_text(PASSPHRASE + "\n")
    key = key_from_text(PASSPHRASE)
    v = vehicle("--flavour", "px4", "--signing-key", str(keyfile), gcs_key=key)
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--signing-key", str(keyfile))
    s.wait_for(r"in control", 20)  # every command and setpoint it sent was signed: the vehicle took them
    s.wait_for(r"parameter server: \d+ parameters at component 191", 5)
    assert set_param(v, "NDO_L", 0.25) == 0.25  # the signed ground station, routed by the vehicle

    unsigned = Stranger(v.service_port, 255)  # the GCS's own sysid, but no key
    wrong = Stranger(v.service_port, 255, key_from_text("not the key"))
    for who in (unsigned, wrong):
        for _ in range(3):
            who.c.mav.param_set_send(1, COMPID, b"NDO_L", 0.9, M.MAV_PARAM_TYPE_REAL32)
    # and at the vehicle: an unsigned disarm from the ground station's address on its link
    vehicle_addr = next(iter(v.gcs.clients))  # the vehicle's end of the GCS link
    spoof = mavutil.mavlink_connection(f"udpout:{vehicle_addr[0]}:{vehicle_addr[1]}", source_system=255,
                                       source_component=190, dialect="ardupilotmega")
    for _ in range(3):
        spoof.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
    got_back = unsigned.received_types(1.5)
    assert "SET_ATTITUDE_TARGET" not in got_back  # setpoints go to the autopilot only

    assert read_param(v, "NDO_L") == 0.25  # no refused set changed anything
    try:
        hb = v.wait_mode("OFFBOARD")
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{s.output}") from None
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # still armed and flown
    assert s.proc.poll() is None
    code, _ = s.stop()
    assert code == 0, s.output
    malformed, signing, sysid = _refused(s.output)
    assert signing >= 6 and malformed == 0 and sysid == 0
    v.bridge.stop()
    assert "Traceback" not in v.bridge.log_text()
    m = re.search(r"(\d+) refused for signing", v.bridge.log_text())
    assert m is not None and int(m[1]) >= 3, v.bridge.log_text()
    for c in (unsigned.c, wrong.c, spoof):
        c.close()


def test_the_allowlist_lets_only_the_named_systems_set_parameters(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--allow-sysid", "1,255")
    s.wait_for(r"in control", 20)
    s.wait_for(r"parameter server: \d+ parameters at component 191", 5)
    other = Stranger(v.service_port, 77)
    for _ in range(3):
        other.c.mav.param_set_send(1, COMPID, b"NDO_L", 0.9, M.MAV_PARAM_TYPE_REAL32)
    other.received_types(0.5)
    assert read_param(v, "NDO_L") != 0.9
    assert set_param(v, "NDO_L", 0.25) == 0.25  # sysid 255, allowed
    code, _ = s.stop()
    assert code == 0
    assert _refused(s.output)[2] == 3
    other.c.close()
