"""MAVSDK 4.x (native API, an independent client) flies the bundled plant through sim-bridge."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path

import pytest

pytest.importorskip("mavsdk")
from mavsdk import ComponentType
from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import Attitude, AttitudeRate
from mavsdk.plugins.telemetry import FlightMode

from .conftest import Bridge

PARAMS = """
name = "mavsdk-test"
[design]
ts_s = 0.001
rho = [1.0, -0.99, 0.0098]
closed_loop_den = [-0.9, -0.02]
ndo_gain = 0.35
[limits]
saturation = 24.0
[scenario]
initial_euler_deg = [5.0, -3.0, 10.0]
"""


async def first(gen):  # type: ignore[no-untyped-def]
    async for x in gen:
        return x
    raise AssertionError("stream ended")


async def fly(port: int) -> dict[str, object]:
    out: dict[str, object] = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mav:
        await mav.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mav.first_autopilot(timeout_s=10.0)
        assert system is not None, "MAVSDK saw no autopilot"
        tel = TelemetryAsync(system)
        await tel.set_rate_attitude_euler(50.0)
        out["initial"] = await asyncio.wait_for(first(tel.subscribe_attitude_euler()), 5)
        await ActionAsync(system).arm()
        out["armed"] = await asyncio.wait_for(first(tel.subscribe_armed()), 5)
        off = OffboardAsync(system)
        await off.set_attitude_rate(AttitudeRate(-10.0, 0.0, 0.0, 0.5))  # roll at -10 deg/s
        await off.start()
        await asyncio.sleep(0.5)
        out["rates_t0"] = await asyncio.wait_for(first(tel.subscribe_attitude_euler()), 5)
        await asyncio.sleep(1.0)
        out["rates_t1"] = await asyncio.wait_for(first(tel.subscribe_attitude_euler()), 5)
        out["mode_offboard"] = await asyncio.wait_for(first(tel.subscribe_flight_mode()), 5)
        await off.set_attitude(Attitude(0.0, 8.0, 20.0, 0.5))
        await asyncio.sleep(2.5)
        out["after_attitude"] = await asyncio.wait_for(first(tel.subscribe_attitude_euler()), 5)
        await off.stop()
        await asyncio.sleep(1.5)
        out["mode_after_stop"] = await asyncio.wait_for(first(tel.subscribe_flight_mode()), 5)
    return out


def test_mavsdk_connects_reads_arms_and_flies_offboard(start_bridge: Callable[..., Bridge], tmp_path: Path) -> None:
    f = tmp_path / "p.toml"
    f.write_text(PARAMS)
    b = start_bridge("--flavour", "px4", "--params", str(f))
    out = asyncio.run(fly(b.port))
    e0 = out["initial"]
    # the parameter file's initial attitude is in the paper's z-up frames; MAVSDK reads NED/FRD (φ, −θ, −ψ)
    assert (e0.roll_deg, e0.pitch_deg, e0.yaw_deg) == pytest.approx((5.0, 3.0, -10.0), abs=0.01)  # type: ignore[attr-defined]
    assert out["armed"] is True
    assert out["mode_offboard"] == FlightMode.OFFBOARD
    # -10 deg/s of roll: about -10 deg per second of telemetry time (timestamps, not wall clock)
    r0, r1 = out["rates_t0"], out["rates_t1"]
    dt = (r1.timestamp_us - r0.timestamp_us) * 1e-6  # type: ignore[attr-defined]
    assert 0.8 < dt < 1.3
    assert (r1.roll_deg - r0.roll_deg) / dt == pytest.approx(-10.0, abs=1.0)  # type: ignore[attr-defined]
    e2 = out["after_attitude"]
    assert e2.pitch_deg == pytest.approx(8.0, abs=0.5)  # type: ignore[attr-defined]
    assert e2.roll_deg == pytest.approx(0.0, abs=0.5)  # type: ignore[attr-defined]
    assert math.remainder(e2.yaw_deg - 20.0, 360.0) == pytest.approx(0.0, abs=1.0)  # type: ignore[attr-defined]
    assert out["mode_after_stop"] != FlightMode.OFFBOARD
