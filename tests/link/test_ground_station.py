"""The ground station that the disturbance benchmark and the sitl group use, against the bundled sim-bridge over
real UDP: flavour and system id from the HEARTBEAT, parameters in the autopilot's own encoding (checked on the
wire by hand, not with our decoder), ATTITUDE at the rate asked and timed by the vehicle's clock."""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np
import pytest
from pymavlink import mavutil

from offboard.link.ground_station import GroundStation, GroundStationError
from tests.conftest import Bridge, free_port

M = mavutil.mavlink


def station(start_bridge: Callable[..., Bridge], flavour: str) -> GroundStation:
    port = free_port()
    start_bridge("--flavour", flavour, "--sysid", "3", connect_urls=[f"udpout:127.0.0.1:{port}"])
    return GroundStation(f"udpin:127.0.0.1:{port}", streams={M.MAVLINK_MSG_ID_ATTITUDE: 40.0}, timeout_s=15.0)


def wire_value(g: GroundStation, name: str) -> tuple[float, int]:
    """PARAM_VALUE's raw float and type for ``name``, read by hand."""
    g.drain()
    g.m.mav.param_request_read_send(g.sysid, 1, name.encode(), -1)
    for _ in range(50):
        p = g.m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
        if p is not None and p.param_id == name:
            return float(p.param_value), int(p.param_type)
    raise AssertionError(f"no PARAM_VALUE for {name}")


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_parameters_travel_in_the_autopilots_encoding(start_bridge: Callable[..., Bridge], flavour: str) -> None:
    g = station(start_bridge, flavour)
    try:
        assert (g.flavour, g.sysid) == (flavour, 3)
        assert g.param("SIM_SEED", 123456) == 123456.0
        wire, ptype = wire_value(g, "SIM_SEED")
        assert ptype == M.MAV_PARAM_TYPE_INT32
        if flavour == "px4":  # the int32's bits in the float field (a cast would read 123456.0)
            assert struct.unpack("<i", struct.pack("<f", wire))[0] == 123456
        else:
            assert wire == 123456.0
        assert g.param("SIM_DELAY_S", 0.02) == pytest.approx(0.02)
        assert g.param("SIM_DELAY_S") == pytest.approx(0.02)
        assert g.param("SIM_DELAY_S", 5.0) == pytest.approx(0.02)  # refused (max 0.2): the unchanged value
        with pytest.raises(GroundStationError, match="NO_SUCH_PARAM"):
            g.param("NO_SUCH_PARAM", tries=2)
    finally:
        g.close()


def test_attitude_is_streamed_as_asked_and_timed_by_the_vehicle(start_bridge: Callable[..., Bridge]) -> None:
    g = station(start_bridge, "px4")
    try:
        g.wait_mode("POSCTL")  # the bridge's PX4 boot mode
        g.drain()
        att = g.attitude(2.0)
        t = att[:, 0]
        assert t[-1] - t[0] >= 2.0
        rate = (len(t) - 1) / (t[-1] - t[0])
        assert 35.0 < rate < 45.0, rate  # 40 Hz asked (the bridge's default is another)
        assert np.all(np.diff(t) > 0) and np.all(np.isfinite(att))
    finally:
        g.close()


def test_the_simulators_ground_truth_is_read_beside_the_estimate(start_bridge: Callable[..., Bridge]) -> None:
    """HIL_STATE_QUATERNION, as PX4 SITL streams SIH's ground truth when asked: the bridge's plant without its
    sensor's noise, read meanwhile by attitude(truth=...) on the autopilot's clock."""
    port = free_port()
    start_bridge("--flavour", "px4", "--sysid", "3", connect_urls=[f"udpout:127.0.0.1:{port}"])
    g = GroundStation(f"udpin:127.0.0.1:{port}", streams={M.MAVLINK_MSG_ID_ATTITUDE: 40.0,
                                                          M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 20.0}, timeout_s=15.0)
    try:
        g.wait_mode("POSCTL")
        assert g.param("SIM_NOISE_ATT", 0.5) == pytest.approx(0.5)
        g.drain()
        truth: list[tuple[float, float, float, float]] = []
        att = g.attitude(2.0, truth=truth)
        true = np.array(truth)
        assert 30 <= len(true) <= 50  # 20 Hz for ~2 s
        assert np.all(np.diff(true[:, 0]) > 0) and true[0, 0] >= att[0, 0] - 0.1 and true[-1, 0] <= att[-1, 0] + 0.1
        assert np.degrees(np.std(att[:, 1])) > 0.3  # the estimate carries the 0.5° of noise asked
        assert np.degrees(np.max(np.abs(true[:, 1:3]))) < 0.01  # the vehicle itself, level on the ground
    finally:
        g.close()


def test_no_autopilot_is_a_clear_error() -> None:
    with pytest.raises(GroundStationError, match="no HEARTBEAT from an autopilot"):
        GroundStation(f"udpin:127.0.0.1:{free_port()}", timeout_s=1.0)


def test_a_parameter_streamed_while_attitude_is_read(start_bridge: Callable[..., Bridge]) -> None:
    """The benchmark's time-varying disturbance: one unconfirmed PARAM_SET per ATTITUDE row, scheduled on the
    vehicle's clock, and the ATTITUDE stream read undisturbed meanwhile; the last value sent is the one set."""
    g = station(start_bridge, "ardupilot")
    sent: list[tuple[float, float]] = []

    def each(t: float) -> None:
        value = round(0.5 + t - (sent[0][0] if sent else t), 3)
        g.send_param("SIM_DIST_AMP", value)
        sent.append((t, value))

    try:
        g.drain()
        att = g.attitude(2.0, each=each)
        assert len(sent) == len(att) and sent[0][1] == 0.5
        assert [t for t, _ in sent] == pytest.approx(att[:, 0])
        rate = (len(att) - 1) / (att[-1, 0] - att[0, 0])
        assert 35.0 < rate < 45.0, rate
        assert g.param("SIM_DIST_AMP") == pytest.approx(sent[-1][1], abs=1e-6)
        with pytest.raises(GroundStationError, match="NO_SUCH_PARAM"):
            g.send_param("NO_SUCH_PARAM", 1.0)
    finally:
        g.close()
