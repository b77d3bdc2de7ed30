"""Several links routed like an autopilot: a ground station on one link reaches a component on another."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from .conftest import Bridge, command, gcs, recv

M = mavutil.mavlink
OFFBOARD_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER: where the offboard service lives


def component(port: int) -> Any:
    """A companion component (sysid 1, compid 191) behind the bridge's udpout link, as the service will be."""
    return gcs(port, sysid=1, compid=OFFBOARD_COMPID)


def connect_both(b: Bridge) -> tuple[Any, Any]:
    """Component on link 0, ground station on link 1; the ground station sees the component's HEARTBEAT."""
    comp = component(b.ports[0])
    ground = gcs(b.ports[1], listen=False)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:  # a component heartbeats at 1 Hz; the GCS is heard from now on
        comp.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE)
        hb = recv(ground, "HEARTBEAT", 0.5, lambda h: h.get_srcComponent() == OFFBOARD_COMPID)
        if hb is not None:
            assert hb.get_srcSystem() == 1 and hb.type == M.MAV_TYPE_ONBOARD_CONTROLLER
            return comp, ground
    raise AssertionError("the component's HEARTBEAT did not reach the ground link")


def test_gcs_reaches_component_behind_other_link(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", links=["udpout", "udpin"])
    comp, ground = connect_both(b)  # the component's HEARTBEAT reaches the ground station

    # a parameter read addressed to the component crosses the bridge, and so does its answer
    ground.mav.param_request_read_send(1, OFFBOARD_COMPID, b"NDO_L1", -1)
    req = recv(comp, "PARAM_REQUEST_READ", 3.0)
    assert req is not None and req.target_component == OFFBOARD_COMPID
    assert req.get_srcSystem() == 255 and req.param_id == "NDO_L1"
    comp.mav.param_value_send(b"NDO_L1", 0.35, M.MAV_PARAM_TYPE_REAL32, 1, 0)
    pv = recv(ground, "PARAM_VALUE", 3.0, lambda p: p.get_srcComponent() == OFFBOARD_COMPID)
    assert pv is not None and pv.param_id == "NDO_L1" and abs(pv.param_value - 0.35) < 1e-6

    # the plant itself did not answer a read addressed to someone else
    assert recv(ground, "PARAM_VALUE", 0.5, lambda p: p.get_srcComponent() == 1) is None


def test_messages_for_the_plant_alone_are_not_forwarded(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge("--flavour", "px4", links=["udpout", "udpin"])
    comp, ground = connect_both(b)

    assert command(ground, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    ground.mav.param_request_read_send(1, 1, b"SIM_MASS", -1)
    assert recv(ground, "PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_MASS") is not None
    time.sleep(0.3)
    leaked = [m for m in iter(lambda: comp.recv_match(blocking=False), None)
              if m.get_type() in ("COMMAND_LONG", "PARAM_REQUEST_READ")]
    assert leaked == []


def test_broadcast_request_reaches_plant_and_component(start_bridge: Callable[..., Bridge]) -> None:
    """QGroundControl asks target_component 0 for the parameter list: every component answers."""
    b = start_bridge("--flavour", "ardupilot", links=["udpout", "udpin"])
    comp, ground = connect_both(b)
    ground.mav.param_request_list_send(1, 0)
    assert recv(comp, "PARAM_REQUEST_LIST", 3.0) is not None
    assert recv(ground, "PARAM_VALUE", 3.0, lambda p: p.get_srcComponent() == 1) is not None


def test_component_telemetry_and_plant_telemetry_share_the_ground_link(start_bridge: Callable[..., Bridge]) -> None:
    """The service's own telemetry (e.g. NAMED_VALUE_FLOAT) reaches the GCS beside the plant's ATTITUDE."""
    b = start_bridge("--flavour", "px4", links=["udpout", "udpin"])
    comp, ground = connect_both(b)
    comp.mav.named_value_float_send(0, b"dhat_r", 1.25)
    nv = recv(ground, "NAMED_VALUE_FLOAT", 3.0)
    assert nv is not None and nv.name == "dhat_r" and nv.get_srcComponent() == OFFBOARD_COMPID
    assert recv(ground, "ATTITUDE", 3.0, lambda a: a.get_srcComponent() == 1) is not None
