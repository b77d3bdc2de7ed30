"""Whatever arrives — garbage, broken frames, other systems' traffic, NaN/inf, absurd setpoints — the bridge
logs it, ignores it, keeps its pace and keeps answering."""

from __future__ import annotations

import math
import random
import socket
import struct
import time
from collections.abc import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from .conftest import Bridge, command, gcs, recv

M = mavutil.mavlink
NAN, INF = float("nan"), float("inf")


def hostile_datagrams(rng: random.Random) -> list[bytes]:
    enc = mav2.MAVLink(None, srcSystem=250, srcComponent=1)
    good = enc.set_attitude_target_encode(0, 1, 1, 7, (1, 0, 0, 0), 0, 0, 0, 0.5).pack(enc)
    out: list[bytes] = []
    out += [rng.randbytes(rng.randint(1, 300)) for _ in range(200)]  # random bytes
    out += [good[: rng.randint(1, len(good) - 1)] for _ in range(50)]  # truncated frames
    for _ in range(50):  # one flipped byte after the magic: CRC (or header) mismatch
        b = bytearray(good)
        i = rng.randint(1, len(b) - 1)
        b[i] ^= 1 << rng.randint(0, 7)
        out.append(bytes(b))
    # a well-formed MAVLink 2 frame of an unknown message id (0x7FFFF0), CRC over garbage
    payload = rng.randbytes(12)
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 250, 1, 0xFFF0, 0x7F)
    out.append(hdr + payload + b"\x00\x00")
    out.append(b"\xfd" * 1000)  # a storm of start markers
    out.append(good * 20)  # many good frames in one datagram still parse
    return out


def test_garbage_is_dropped_and_the_bridge_keeps_pace(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", links=["udpin"])
    m = gcs(b.port, listen=False)
    assert command(m, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 10_000) == 0  # 100 Hz
    a0 = recv(m, "ATTITUDE", 3.0)
    assert a0 is not None
    t0 = time.monotonic()

    rng = random.Random(20261214)
    # paced: the point is the content; an unpaced burst overflows the kernel's UDP receive buffer
    # (≈200 kB) and drops datagrams, which is UDP, not the bridge
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        for i, dgram in enumerate(hostile_datagrams(rng)):
            raw.sendto(dgram, ("127.0.0.1", b.port))
            if i % 20 == 19:
                time.sleep(0.005)
        # and garbage on the GCS's own socket, between its frames: its parser resynchronizes
        for i, dgram in enumerate(hostile_datagrams(rng)[:100]):
            m.write(dgram)
            if i % 20 == 19:
                time.sleep(0.005)

    assert b.proc.poll() is None, b.log_text()
    # still answering commands and parameters
    assert command(m, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    m.mav.param_request_read_send(1, 1, b"SIM_MASS", -1)
    pv = recv(m, "PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_MASS")
    assert pv is not None and pv.param_value > 0
    # the clock kept its pace: simulated time advanced like the wall clock (within 15 %)
    time.sleep(1.0)
    while m.recv_match(blocking=False) is not None:
        pass
    a1 = recv(m, "ATTITUDE", 3.0)
    wall = time.monotonic() - t0
    sim = (a1.time_boot_ms - a0.time_boot_ms) / 1000.0
    assert abs(sim - wall) < 0.15 * wall + 0.05, (sim, wall)
    assert all(math.isfinite(x) for x in (a1.roll, a1.pitch, a1.yaw, a1.rollspeed))


def test_other_systems_traffic_is_ignored(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", links=["udpin"])
    m = gcs(b.port, listen=False)
    m.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    m.mav.param_set_send(7, 1, b"SIM_MASS", 9.0, M.MAV_PARAM_TYPE_REAL32)
    assert recv(m, "COMMAND_ACK", 1.0) is None  # not ours: no answer
    m.mav.param_request_read_send(1, 1, b"SIM_MASS", -1)
    pv = recv(m, "PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_MASS")
    assert pv is not None and pv.param_value != 9.0
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_non_finite_and_absurd_inputs_are_refused_in_flight(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", "--lockstep", links=["udpin"])
    m = gcs(b.port, listen=False)
    assert command(m, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    for _ in range(20):
        m.mav.set_attitude_target_send(0, 1, 1, 7, (1, 0, 0, 0), 0, 0, 0, 0.5)
        recv(m, "ATTITUDE", 2.0)
    assert command(m, M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == 0

    # NaN / inf in every field family; absurd but finite values get clamped, not followed
    for q, rates, thrust in [
        ((NAN, 0, 0, 0), (0, 0, 0), 0.5),
        ((1, 0, 0, 0), (0, 0, 0), INF),
        ((1e30, 0, 0, 0), (0, 0, 0), 0.5),
        ((0, 0, 0, 0), (0, 0, 0), 0.5),
    ]:
        m.mav.set_attitude_target_send(0, 1, 1, 7, q, *rates, thrust)
        recv(m, "ATTITUDE", 2.0)
    for _ in range(200):  # body rates NaN then 1e30 rad/s: the rate setpoint is clamped to SIM_RATE_MAX
        # each setpoint is one lockstep step answered by one ATTITUDE: wait for it (an unpaced burst
        # would overflow the bridge's UDP receive buffer and drop what follows — that is UDP)
        m.mav.set_attitude_target_send(0, 1, 1, 128, (1, 0, 0, 0), NAN, 0, 0, 0.5)
        recv(m, "ATTITUDE", 2.0)
        m.mav.set_attitude_target_send(0, 1, 1, 128, (1, 0, 0, 0), 1e30, -1e30, 1e30, 1e30)
        att = recv(m, "ATTITUDE", 2.0)
    assert att is not None
    assert abs(att.rollspeed) <= 3.5 * 1.3 and abs(att.pitchspeed) <= 3.5 * 1.3
    m.mav.set_actuator_control_target_send(0, 0, 1, 1, (NAN, 0, 0, 0.5, 0, 0, 0, 0))
    m.mav.set_actuator_control_target_send(0, 0, 1, 1, (1e30, -1e30, INF, 0.5, 0, 0, 0, 0))
    m.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, NAN, NAN, 0, 0, 0, 0, 0)
    m.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, INF, 0, 0, 0, 0, 0)
    m.mav.command_long_send(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)  # a command nobody implements
    acks = [recv(m, "COMMAND_ACK", 2.0) for _ in range(3)]
    assert [a.result for a in acks if a is not None] == [M.MAV_RESULT_DENIED, M.MAV_RESULT_DENIED,
                                                      M.MAV_RESULT_UNSUPPORTED]
    # a NaN parameter is refused: the answer carries the unchanged value
    m.mav.param_request_read_send(1, 1, b"SIM_IXX", -1)
    before = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_IXX").param_value
    m.mav.param_set_send(1, 1, b"SIM_IXX", NAN, M.MAV_PARAM_TYPE_REAL32)
    pv = recv(m, "PARAM_VALUE", 2.0, lambda p: p.param_id == "SIM_IXX")
    assert pv is not None and math.isfinite(pv.param_value) and pv.param_value == before

    assert b.proc.poll() is None, b.log_text()
    for _ in range(50):
        m.mav.set_attitude_target_send(0, 1, 1, 7, (1, 0, 0, 0), 0, 0, 0, 0.5)
        att = recv(m, "ATTITUDE", 2.0)
    assert all(math.isfinite(x) for x in (att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed))
    hb = recv(m, "HEARTBEAT", 3.0, lambda h: h.get_srcComponent() == 1)
    assert mavutil.mode_string_v10(hb) == "OFFBOARD" and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert "Attitude target rejected" in b.log_text()
