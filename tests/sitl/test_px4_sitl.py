"""`offboard run` on a real PX4 SITL (SIH) — run only where one is named; skipped with the reason otherwise.

    PX4_SITL_URL=udpin:127.0.0.1:14540 [PX4_SITL_GCS_URL=udpin:127.0.0.1:14550] python3 -m pytest -m sitl

The service takes PX4's offboard link; a pymavlink GCS on PX4's GCS link (it sends heartbeats, as PX4
routes nothing to a silent listener) watches modes, attitude and altitude, and lands the vehicle at
the end: every test leaves it landed and disarmed.

Tolerances: on sim-bridge the shipped rates design holds a 10° step to ±0.01° two seconds after it
(benchmarks/bench_run.py); PX4 SITL adds estimator noise, 8/12 ms sample jitter and a real rate loop
whose τ is not the design's 0.05 s (the identification issue measures it), so a step is accepted when
the attitude is within ±1.5° of the reference 2–4 s after the step — ten times the 0.17° RMS tilt the
landed core showed hovering on PX4 SITL with the NDO (notes.md §2), and far inside what a pilot would
call holding attitude. Not yet measured on a SITL by this project: outside checks will.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from tests.service.conftest import Service, write

M = mavutil.mavlink
URL = os.environ.get("PX4_SITL_URL")
GCS_URL = os.environ.get("PX4_SITL_GCS_URL", "udpin:127.0.0.1:14550")
pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(not URL, reason="no PX4 SITL named: set PX4_SITL_URL (e.g. udpin:127.0.0.1:14540)"),
]
STEPS = "t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n10,10,0,0\n14,0,0,0\n18,0,10,0\n22,0,0,0\n"
TOL_DEG = 1.5


class Gcs:
    def __init__(self, url: str) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="ardupilotmega")
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeats, daemon=True)
        self._beat.start()
        hb = self.m.wait_heartbeat(timeout=30)
        assert hb is not None, "no HEARTBEAT from PX4 on its GCS link"
        self.sysid = hb.get_srcSystem()
        self.m.target_system, self.m.target_component = self.sysid, 1
        self.m.mav.command_long_send(self.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, 20000, 0, 0, 0, 0, 0)
        self.m.mav.command_long_send(self.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 100000, 0, 0, 0, 0, 0)

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            time.sleep(1.0)

    def close(self) -> None:
        self._stop.set()
        self.m.close()

    def drain(self) -> None:
        while self.m.recv_match(blocking=False) is not None:
            pass

    def heartbeat(self, timeout: float = 3.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hb = self.m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if hb is not None and hb.get_srcComponent() == 1 and hb.get_srcSystem() == self.sysid:
                return hb
        raise AssertionError("no HEARTBEAT from the autopilot")

    def wait_mode(self, name: str, timeout: float = 10.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hb = self.heartbeat()
            if mavutil.mode_string_v10(hb) == name:
                return hb
        raise AssertionError(f"PX4 not in {name} within {timeout} s")

    def collect(self, seconds: float) -> list[Any]:
        out: list[Any] = []
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            msg = self.m.recv_match(type=["ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT", "STATUSTEXT"],
                                    blocking=True, timeout=left)
            if msg is not None:
                out.append(msg)
        return out

    def land_and_disarm(self, timeout: float = 90.0) -> None:
        """Leave the vehicle as found: AUTO_LAND, then wait for PX4's own disarm after touchdown."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.m.mav.command_long_send(self.sysid, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, math.nan, math.nan, math.nan, 0)
            hb = self.heartbeat()
            if not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
                return
            time.sleep(2.0)
        raise AssertionError("the vehicle did not land and disarm")


@pytest.fixture
def gcs() -> Iterator[Gcs]:
    g = Gcs(GCS_URL)
    try:
        yield g
    finally:
        try:
            g.land_and_disarm()
        finally:
            g.close()


def _fly_steps(gcs: Gcs, tmp_path: Path, output: str) -> Service:
    steps = write(tmp_path / "steps.csv", STEPS)
    assert URL is not None
    s = Service(["--connect", URL, "--engage", "--arm", "--takeoff", "5", "--configure",
                 "--output", output, "--ref-file", str(steps)])
    s.wait_for(r"in control", 120)  # PX4 needs tens of seconds after boot before it arms
    gcs.drain()
    msgs = gcs.collect(24.0)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    assert att, "no ATTITUDE on the GCS link"
    t0 = att[0].time_boot_ms

    def held(axis: str, a: float, b: float, want: float) -> list[float]:
        vals = [math.degrees(getattr(m, axis)) for m in att if a <= (m.time_boot_ms - t0) / 1000.0 <= b]
        assert vals and all(abs(v - want) <= TOL_DEG for v in vals), (axis, want, vals[:5], vals[-5:])
        return vals

    held("roll", 12.0, 14.0, 10.0)
    held("pitch", 20.0, 22.0, 10.0)
    pos = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    assert pos and -pos[-1].z > 3.0  # took off toward 5 m and held it
    return s


def test_px4_rates_mode_handshake_configure_steps_and_sigint_hand_back(gcs: Gcs, tmp_path: Path) -> None:
    s = _fly_steps(gcs, tmp_path, "rates")
    try:
        code, took = s.stop(signal.SIGINT)
        assert code == 0 and took < 5.0, s.output
        hb = gcs.wait_mode("LOITER")
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # still armed, still flying
        pos = [m for m in gcs.collect(2.0) if m.get_type() == "LOCAL_POSITION_NED"]
        assert pos and -pos[-1].z > 3.0
    finally:
        s.kill()


def test_px4_attitude_mode_steps_and_kill_9_fires_px4s_offboard_loss_failsafe(gcs: Gcs, tmp_path: Path) -> None:
    s = _fly_steps(gcs, tmp_path, "attitude")
    try:
        s.proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        hb = gcs.wait_mode("LOITER", 5.0)  # COM_OBL_RC_ACT = 5 (set by --configure)
        assert time.monotonic() - t_kill < 3.0
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        s.kill()


def test_px4_forwards_the_services_parameters_and_telemetry_to_its_gcs_link(gcs: Gcs, tmp_path: Path) -> None:
    """Live tuning through PX4's own MAVLink forwarding: the ground station on 14550 lists the service's
    parameters at component 191, sets NDO_L (echoed), is refused a destabilizing CL_A2 with the unchanged
    value, and sees the DHAT_R telemetry."""
    from pymavlink import mavparm

    assert URL is not None
    s = Service(["--connect", URL, "--engage", "--arm", "--takeoff", "5", "--configure",
                 "--tune-state", str(tmp_path / "state.toml")])
    try:
        s.wait_for(r"in control", 120)
        m = gcs.m
        m.target_component = 191
        gcs.drain()
        m.mav.param_request_list_send(gcs.sysid, 191)
        names: dict[str, Any] = {}
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(names) < 36:
            p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            if p is not None and p.get_srcComponent() == 191:
                names[p.param_id] = p
        assert {"NDO_L", "CL_A2", "TAU_R"} <= set(names), sorted(names)
        assert mavparm.MAVParmDict().mavset(m, "NDO_L", 0.2, retries=3)
        old = float(names["CL_A2"].param_value)
        assert mavparm.MAVParmDict().mavset(m, "CL_A2", 1.5, retries=3)
        m.mav.param_request_read_send(gcs.sysid, 191, b"CL_A2", -1)
        p = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3.0)
        assert p is not None and float(p.param_value) == pytest.approx(old)
        seen = set()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and "DHAT_R" not in seen:
            nv = m.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=1.0)
            if nv is not None and nv.get_srcComponent() == 191:
                seen.add(nv.name)
        assert "DHAT_R" in seen
        code, _ = s.stop(signal.SIGINT)
        assert code == 0
    finally:
        s.kill()


def test_px4_identify_the_rate_loop_and_fly_the_design_it_writes(gcs: Gcs, tmp_path: Path) -> None:
    """`offboard identify` on PX4's own rate loop (airborne at 5 m), then `offboard run --params` the file:
    the fit is accepted (VAF on the check doublets ≥ 0.9, PX4's rate loop reached by its gain ≈ 1) and the
    design it wrote holds a 5° roll step to the step tolerance."""
    import tomllib

    assert URL is not None
    out = tmp_path / "px4_rates.toml"
    ident = Service(["--connect", URL, "--engage", "--arm", "--takeoff", "5", "--configure", "--out", str(out),
                     "--amplitude", "8"], command="identify")
    try:
        assert ident.wait(240) == 0, ident.output
    finally:
        ident.kill()
    fits = tomllib.loads(out.read_text())["identification"]
    for axis in ("roll", "pitch", "yaw"):
        assert fits[axis]["vaf_check"] >= 0.9 and 0.7 < fits[axis]["gain"] < 1.3, fits[axis]
    gcs.wait_mode("LOITER")
    steps = write(tmp_path / "steps.csv", "t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n4,5,0,0\n8,0,0,0\n")
    s = Service(["--connect", URL, "--engage", "--params", str(out), "--configure", "--ref-file", str(steps)])
    try:
        s.wait_for(r"in control", 30)
        gcs.drain()
        att = [m for m in gcs.collect(9.0) if m.get_type() == "ATTITUDE"]
        t0 = att[0].time_boot_ms
        held = [math.degrees(m.roll) for m in att if 6.0 <= (m.time_boot_ms - t0) / 1000.0 <= 8.0]
        assert held and all(abs(r - 5.0) <= TOL_DEG for r in held), held[:5]
        code, _ = s.stop(signal.SIGINT)
        assert code == 0
    finally:
        s.kill()
