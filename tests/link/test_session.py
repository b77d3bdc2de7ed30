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
