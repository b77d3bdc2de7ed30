"""The client half against the real sim-bridge: heartbeats, commands, parameters in both encodings."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import pytest

from offboard.link.mavlink import mavlink
from offboard.link.session import AutopilotSession, CommandRejectedError, LinkTimeoutError, ParamRefusedError
from tests.conftest import Bridge

M = mavlink


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_parameters_commands_and_modes(start_bridge: Callable[..., Bridge], flavour: str) -> None:
    b = start_bridge("--flavour", flavour)
    async with AutopilotSession(f"udpin:127.0.0.1:{b.port}") as s:
        hb = await s.wait_heartbeat(15.0)
        assert hb.type == M.MAV_TYPE_QUADROTOR and s.flavour == flavour and not s.armed
        # integers round-trip in the flavour's encoding (PX4 byte-wise, ArduPilot cast)
        assert await s.set_param("SIM_DIST_AXES", 5) == 5
        assert await s.get_param("SIM_DIST_AXES") == 5
        assert await s.set_param("SIM_DIST_SCALE", 0.25) == pytest.approx(0.25)
        with pytest.raises(ParamRefusedError, match=r"kept 0\.25"):
            await s.set_param("SIM_DIST_SCALE", 1e9)  # out of range: answered with the unchanged value
        with pytest.raises(ValueError):
            await s.set_param("SIM_DIST_SCALE", float("nan"))  # never sent
        assert await s.command(31999) == M.MAV_RESULT_UNSUPPORTED
        with pytest.raises(CommandRejectedError, match="UNSUPPORTED"):
            await s.command_ok(31999)
        await s.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await s.wait_until(lambda: s.armed, 3.0, "armed")
        level = "ALTCTL" if flavour == "px4" else "ALT_HOLD"
        custom = 2  # PX4 main mode 2 = ALTCTL; Copter mode 2 = ALT_HOLD
        await s.command_ok(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)
        await s.wait_until(lambda: s.mode == level, 3.0, level)


async def test_timeouts_are_errors_not_hangs(start_bridge: Callable[..., Bridge]) -> None:
    b = start_bridge()
    async with AutopilotSession(f"udpin:127.0.0.1:{b.port}", target=(9, 1)) as s:  # nobody is system 9
        with pytest.raises(LinkTimeoutError, match="no HEARTBEAT"):
            await s.wait_heartbeat(1.5)
        t0 = asyncio.get_running_loop().time()
        with pytest.raises(LinkTimeoutError, match="after 3 tries"):
            await s.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.2)
        assert 0.5 < asyncio.get_running_loop().time() - t0 < 2.0
        with pytest.raises(LinkTimeoutError, match="PARAM_VALUE"):
            await s.get_param("SIM_MASS", timeout=0.2)


async def test_attitude_fields_take_the_fast_lane_and_message_listeners_still_see_every_attitude(
    start_bridge: Callable[..., Bridge],
) -> None:
    b = start_bridge()
    async with AutopilotSession(f"udpin:127.0.0.1:{b.port}") as s:
        await s.wait_heartbeat(15.0)
        await s.command_ok(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 1e6 / 200)
        fields: list[tuple] = []
        unsubscribe = s.subscribe_attitude(fields.append)
        await asyncio.sleep(1.0)
        taken = s.link.lane_frames
        assert taken > 100 and len(fields) > taken  # the first came the generic way, the rest by the lane
        t = [f[0] for f in fields]
        assert t == sorted(t) and len(set(t)) == len(t)
        msgs: list = []
        s.subscribe("ATTITUDE", msgs.append)  # a message-object listener: the lane dispatches in full for it
        n0, l0 = len(fields), s.link.lane_frames
        await asyncio.sleep(0.5)
        assert len(msgs) > 50 and s.link.lane_frames - l0 == len(msgs) == len(fields) - n0
        assert [m.time_boot_ms for m in msgs] == [f[0] for f in fields[n0:]]
        assert [(m.roll, m.yawspeed) for m in msgs] == [(f[1], f[6]) for f in fields[n0:]]
        unsubscribe()  # the last field listener gone: the lane closes, the message listener keeps everything
        n1, f1 = len(msgs), len(fields)
        await asyncio.sleep(0.3)
        assert s.link.lane_frames == 0 and len(msgs) > n1 + 30 and len(fields) == f1


async def test_frames_lost_on_the_link_are_counted_from_sequence_numbers(start_bridge: Callable[..., Bridge]) -> None:
    """The rate estimate and the NDO's gap handling learn of a lost sample from the autopilot's MAVLink sequence
    numbers (a long gap on PX4's 4 ms grid is no evidence of one): the count is what a relay really dropped."""
    from tests.conftest import UdpRelay

    relay = UdpRelay(loss=0.1, dup=0.05, seed=99)
    try:
        start_bridge(connect_urls=[f"udpout:127.0.0.1:{relay.bridge_port}"])
        async with AutopilotSession(f"udpin:127.0.0.1:{relay.service_port}") as s:
            await s.wait_heartbeat(15.0)
            seen: list[int] = []
            s.subscribe_attitude(lambda f: seen.append(f[0]))
            await s.command_ok(M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 10_000)
            await asyncio.sleep(3.0)
            # the relay drops at random among everything the bridge sends, most of it from the target
            dropped = relay.counts["dropped"]
            assert len(seen) > 150 and dropped > 10
            assert 0.8 * dropped <= s.target_lost <= dropped + 1
    finally:
        relay.close()
