"""Fuzz both endpoints: `offboard run` flies sim-bridge at 100 Hz while 100 000 hostile datagrams
(offboard.experiments.fuzz: random bytes, broken frames, well-formed frames of every message id with random
payloads, a PARAM_SET storm of invalid values, spoofed ATTITUDE / SET_ATTITUDE_TARGET) go to the service's
port; then 100 000 go to a sim-bridge on its own (random well-formed frames may legitimately command a
vehicle, so not during a flight). Counted, not timed: neither crashes, every setpoint that left the service
is finite and inside its limits, no parameter of either changed, every ATTITUDE the vehicle sent the
service was answered, and the vehicle kept real time."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from offboard.experiments.fuzz import hostile_datagrams
from offboard.experiments.loop_bench import TimingRelay
from offboard.link.params import decode_param_value
from offboard.link.socket_drops import drops_at_port
from tests.conftest import Bridge, free_port
from tests.service.conftest import Service

M = mavutil.mavlink
FRAMES_PER_ENDPOINT = 100_000


def fetch_params(gcs: Any, compid: int, timeout: float = 8.0) -> dict[str, float]:
    """Every parameter of (1, compid), by list then by index for what the stream lost."""
    while gcs.recv_match(blocking=False) is not None:
        pass
    gcs.mav.param_request_list_send(1, compid)
    got: dict[int, Any] = {}
    count = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and (count is None or len(got) < count):
        m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.3)
        if m is None:
            for i in set(range(count or 0)) - set(got):
                gcs.mav.param_request_read_send(1, compid, b"", i)
            continue
        if m.get_srcSystem() == 1 and m.get_srcComponent() == compid:
            got[int(m.param_index)] = m
            count = int(m.param_count)
    assert count is not None and len(got) == count, f"{len(got)} of {count} parameters of component {compid}"
    return {m.param_id: decode_param_value("px4", float(m.param_value), int(m.param_type)) for m in got.values()}


class SetpointCheck:
    """Every datagram the service sent towards the vehicle, decoded independently (pymavlink) and checked."""

    def __init__(self) -> None:
        self.parser = mav.MAVLink(None)
        self.parser.robust_parsing = True
        self.setpoints = 0
        self.bad: list[str] = []
        self.rate_limit = math.inf

    def __call__(self, data: bytes) -> None:
        for m in self.parser.parse_buffer(data) or []:
            if m.get_type() != "SET_ATTITUDE_TARGET":
                continue
            self.setpoints += 1
            rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)
            values = (*m.q, *rates, m.thrust)
            if not all(math.isfinite(x) for x in values):
                self.bad.append(f"non-finite {m}")
            elif abs(math.fsum(x * x for x in m.q) - 1.0) > 1e-3 or not 0.0 <= m.thrust <= 1.0:
                self.bad.append(f"bad quaternion or thrust {m}")
            elif max(abs(r) for r in rates) > self.rate_limit * (1 + 1e-6):
                self.bad.append(f"rate beyond {self.rate_limit} rad/s: {m}")


def _fuzz(port: int, seed: int, target: tuple[int, int], names: list[str], spoof: tuple[int, int]) -> None:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]  # four stranger addresses
    try:
        for i, d in enumerate(hostile_datagrams(FRAMES_PER_ENDPOINT, seed=seed, target=target, param_names=names,
                                                spoof=spoof)):
            socks[i % 4].sendto(d, ("127.0.0.1", port))
            if i % 50 == 49:
                time.sleep(0.004)  # ≈ 10 000 a second: the content is the point, not the kernel's buffer
    finally:
        for s in socks:
            s.close()


@pytest.mark.long
def test_the_service_survives_100k_hostile_frames_in_flight(start_bridge: Callable[..., Bridge]) -> None:
    check = SetpointCheck()
    relay = TimingRelay(on_setpoint=check)
    relay.start()
    gcs_port = free_port()
    start_bridge("--flavour", "px4", connect_urls=[
        f"udpout:127.0.0.1:{relay.bridge_port}", f"udpout:127.0.0.1:{gcs_port}"])
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190,
                                     dialect="ardupilotmega")
    service = Service(["--connect", f"udpin:127.0.0.1:{relay.peer_port}", "--engage", "--arm", "--configure",
                       "--rate", "100", "--no-persist"])
    try:
        assert gcs.wait_heartbeat(timeout=15) is not None
        service.wait_for(r"in control", 25)
        service.wait_for(r"parameter server", 5)
        ours = fetch_params(gcs, 191)
        check.rate_limit = ours["RATE_LIM"]
        relay.measuring = True
        kernel_before = drops_at_port(relay.peer_port) or 0
        t0 = time.monotonic()
        _fuzz(relay.peer_port, 1, (1, 191), list(ours), (1, 1))
        fuzz_s = time.monotonic() - t0
        relay.measuring = False
        time.sleep(0.5)
        kernel = (drops_at_port(relay.peer_port) or 0) - kernel_before

        assert service.proc.poll() is None, service.output
        assert check.bad == [], check.bad[:5]
        assert relay.attitudes > 50 * fuzz_s, (relay.attitudes, fuzz_s)  # the vehicle kept streaming
        # an ATTITUDE the kernel dropped at our socket (its buffer full of hostile frames, the machine busy) never
        # reached the service: only what it read and did not answer is a failure of ours
        missed = relay.attitudes - relay.answered
        assert missed <= kernel, (f"{missed} of {relay.attitudes} ATTITUDE not answered in {fuzz_s:.1f} s, {kernel} "
                                  f"datagrams dropped unread by the kernel\n{service.output}")
        assert fetch_params(gcs, 191) == ours  # no invalid set changed anything
        assert "handing back" not in service.output and "released" not in service.output, service.output
        code, _ = service.stop()
        assert code == 0, service.output
        assert "Traceback" not in service.output
        print(f"fuzz: {FRAMES_PER_ENDPOINT} frames in {fuzz_s:.1f} s; {relay.attitudes} ATTITUDE, {missed} "
              f"not answered ({kernel} dropped by the kernel); "
              f"{check.setpoints} setpoints checked; {service.output.strip().splitlines()[-1]}")
    finally:
        relay.close()
        service.kill()
        gcs.close()


def _plant_attitude(gcs: Any, timeout: float = 3.0) -> Any:
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        m = gcs.recv_match(type="ATTITUDE", blocking=True, timeout=left)
        if m is not None and m.get_srcComponent() == 1:
            return m
    return None


@pytest.mark.long
def test_the_vehicle_survives_100k_hostile_frames(start_bridge: Callable[..., Bridge]) -> None:
    """The plant endpoint on its own: random well-formed frames may legitimately command it (a broadcast
    SET_MODE is a SET_MODE), so no flight here: it must not crash, must keep its clock's pace, keep answering,
    and keep every parameter the storm of invalid values aimed at."""
    gcs_port, fuzz_port = free_port(), free_port()
    bridge = start_bridge("--flavour", "px4", connect_urls=[f"udpout:127.0.0.1:{gcs_port}",
                                                            f"udpin:127.0.0.1:{fuzz_port}"])
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190,
                                     dialect="ardupilotmega")
    try:
        assert gcs.wait_heartbeat(timeout=15) is not None
        theirs = fetch_params(gcs, 1)
        a0 = _plant_attitude(gcs)
        t0 = time.monotonic()
        # SIM_SEED is the one unbounded parameter (any integer is a seed): a storm cannot be invalid for it
        _fuzz(fuzz_port, 2, (1, 1), [n for n in theirs if n != "SIM_SEED"], (1, 191))
        assert bridge.proc.poll() is None, bridge.log_text()[-3000:]
        while gcs.recv_match(blocking=False) is not None:
            pass
        # the plant's own ATTITUDE: the storm spoofs component 191, and the PX4-like routing still passes on what
        # it queued of it (one frame per 4 ms, as PX4 forwards)
        a1 = _plant_attitude(gcs)
        wall = time.monotonic() - t0
        assert a0 is not None and a1 is not None
        sim = (a1.time_boot_ms - a0.time_boot_ms) / 1000.0
        assert abs(sim - wall) < 0.15 * wall + 0.1, (sim, wall)  # it kept real time through the fuzz
        after = fetch_params(gcs, 1)
        changed = {n: (theirs[n], after[n]) for n in theirs if n != "SIM_SEED" and after[n] != theirs[n]}
        assert changed == {}
    finally:
        gcs.close()
        bridge.stop()
    log = bridge.log_text()
    assert "Traceback" not in log
    print("vehicle:", log.strip().splitlines()[-1])
