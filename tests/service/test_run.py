"""`offboard run` against sim-bridge in real time, watched and piloted by an independent pymavlink GCS.

Engage and attach on both flavours, take-off, reference steps, hand-back on SIGINT/SIGTERM (also with
SIGINT inherited ignored), kill -9 (the autopilot's failsafe takes over), the configuration check,
a stale stream.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.service.conftest import Service, UdpRelay, Vehicle, write

M = mavutil.mavlink


def test_px4_engage_take_off_fly_steps_and_hand_back_on_sigint(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    v = vehicle("--flavour", "px4")
    steps = write(tmp_path / "steps.csv", "t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n5,10,0,0\n9,0,-10,0\n")
    s = service(
        "--connect", v.url, "--engage", "--arm", "--takeoff", "3", "--configure", "--ref-file", str(steps),
        ignore_sigint=True,  # as a script's background job: the service installs its own handler
    )
    s.wait_for(r"configured COM_OBL_RC_ACT: 0 -> 5")
    s.wait_for(r"in control: rates output at 100\.\d Hz", 20)
    v.drain()  # from here on, the GCS reads the present (the engage time to within a sample or two)
    msgs = v.attitudes(12.5)
    att = [m for m in msgs if m.get_type() == "ATTITUDE"]
    pos = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
    comp = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191]
    assert comp and comp[0].type == M.MAV_TYPE_ONBOARD_CONTROLLER and comp[0].get_srcSystem() == 1
    assert att and pos
    t_engage = att[0].time_boot_ms

    def window(a: float, b: float) -> list[float]:
        return [m for m in att if a <= (m.time_boot_ms - t_engage) / 1000.0 <= b]

    alt_at_4s = [-p.z for p in pos if 3.8 <= (p.time_boot_ms - t_engage) / 1000.0 <= 4.2]
    assert alt_at_4s and min(alt_at_4s) > 2.5  # climbed to 3 m in OFFBOARD on the vertical loop
    roll_held = [math.degrees(m.roll) for m in window(7.0, 9.0)]  # 2-4 s after the 10° roll step
    pitch_held = [math.degrees(m.pitch) for m in window(11.0, 12.3)]  # after the -10° pitch step
    assert roll_held and min(roll_held) > 9.0 and max(roll_held) < 11.0, roll_held
    assert pitch_held and min(pitch_held) > -11.0 and max(pitch_held) < -9.0, pitch_held
    assert v.mode() == "OFFBOARD"
    code, took = s.stop(signal.SIGINT)
    assert code == 0, s.output
    assert took < 5.0
    assert "handed back: the vehicle is in LOITER, armed" in s.output
    hb = v.wait_mode("LOITER")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED  # never disarmed in the air
    assert v.altitude_m() > 1.5


def test_px4_attach_takes_over_on_the_pilots_switch_and_releases_when_it_leaves(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--configure")
    s.wait_for(r"ATTITUDE at")
    # the pilot: arm, then OFFBOARD — accepted because the service already streams standby setpoints
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
    s.wait_for(r"in control", 5)
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0) == M.MAV_RESULT_ACCEPTED  # POSCTL
    s.wait_for(r"released: the vehicle is in POSCTL", 5)
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
    deadline = time.monotonic() + 5
    while s.output.count("in control:") < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert s.output.count("in control:") == 2, s.output
    tilt = [math.degrees(math.hypot(m.roll, m.pitch)) for m in v.attitudes(2.0) if m.get_type() == "ATTITUDE"]
    assert tilt and max(tilt) < 2.0
    code, took = s.stop(signal.SIGTERM)
    assert code == 0 and took < 5.0, s.output
    v.wait_mode("LOITER")


def test_px4_unsafe_failsafe_configuration_is_refused_naming_the_parameters(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--engage", "--arm")
    assert s.wait(30) == 6, s.output
    assert "COM_OBL_RC_ACT = 0" in s.output and "COM_RCL_EXCEPT = 0" in s.output and "--configure" in s.output
    assert "Traceback" not in s.output
    assert v.mode() == "POSCTL"  # nothing was touched


@pytest.mark.long
@pytest.mark.paired
def test_ardupilot_take_off_asked_of_a_vehicle_already_flying_is_skipped(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    """ArduCopter answers NAV_TAKEOFF in the air with FAILED (real SITL, after `identify` handed back to BRAKE at
    10 m): a second `run --takeoff` flies from where the vehicle is."""
    v = vehicle("--flavour", "ardupilot")
    first = service("--connect", v.url, "--engage", "--arm", "--takeoff", "3", "--configure")
    first.wait_for(r"in control", 25)
    assert first.stop(signal.SIGINT)[0] == 0, first.output
    second = service("--connect", v.url, "--engage", "--arm", "--takeoff", "3", "--configure")
    second.wait_for(r"already airborne at [\d.]+ m: no GUIDED take-off", 20)
    second.wait_for(r"in control", 10)
    v.drain()
    assert v.altitude_m() > 2.0
    assert second.stop(signal.SIGINT)[0] == 0, second.output


def test_ardupilot_guid_timeout_over_1_s_is_refused_naming_it(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    """Real ArduCopter SITL at the default GUID_TIMEOUT = 3 s flew our last body-rate target for 3 s after the
    link died (yawed 166°, rolled to 24°: tests/data/sitl/ap_failsafe_guided) before levelling."""
    v = vehicle("--flavour", "ardupilot")
    s = service("--connect", v.url)
    assert s.wait(20) == 6, s.output
    assert "GUID_TIMEOUT = 3" in s.output and "--configure" in s.output


def test_kill_9_leaves_the_vehicle_to_px4s_failsafe_and_no_setpoint_follows(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path
) -> None:
    v = vehicle("--flavour", "px4")
    tlog = tmp_path / "flight.tlog"
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--tlog", str(tlog))
    s.wait_for(r"in control", 20)
    time.sleep(3.0)
    t_kill, wall_kill = time.monotonic(), time.time()
    s.proc.send_signal(signal.SIGKILL)
    st = v.recv("STATUSTEXT", 4.0, lambda m: "Failsafe activated" in m.text)
    assert st is not None, "PX4's offboard-loss failsafe did not fire: a setpoint is still arriving"
    assert 0.9 <= time.monotonic() - t_kill <= 2.0  # COM_OF_LOSS_T = 1 s after the last setpoint
    hb = v.wait_mode("LOITER")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # the flight record holds the flight up to the kill, less at most its one-second flush interval
    log = mavutil.mavlink_connection(str(tlog))
    try:
        stamps = [m._timestamp for m in iter(log.recv_match, None)]
    finally:
        log.close()
    assert stamps and wall_kill - stamps[-1] < 1.2, (len(stamps), wall_kill - stamps[-1] if stamps else None)


def test_ardupilot_engage_guided_take_off_then_guided_nogps_and_brake_on_sigint(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "ardupilot")
    s = service("--connect", v.url, "--engage", "--arm", "--takeoff", "3", "--configure")
    s.wait_for(r"the thrust field is climb rate")  # GUID_OPTIONS = 0: flown, not refused
    s.wait_for(r"configured GUID_TIMEOUT: 3 -> 0\.5")  # ArduPilot would fly our last target for 3 s
    s.wait_for(r"taking off to 3 m in GUIDED", 20)
    s.wait_for(r"in control", 20)
    v.wait_mode("GUIDED_NOGPS")
    assert v.altitude_m() > 2.4
    tilt = [math.degrees(math.hypot(m.roll, m.pitch)) for m in v.attitudes(3.0) if m.get_type() == "ATTITUDE"]
    assert tilt and max(tilt) < 2.0
    alt = v.altitude_m()
    assert 2.3 < alt < 3.7, alt  # held by the climb-rate convention
    code, took = s.stop(signal.SIGINT)
    assert code == 0 and took < 5.0, s.output
    assert "handed back: the vehicle is in BRAKE, armed" in s.output
    v.wait_mode("BRAKE")


def test_a_stale_attitude_stream_hands_back(vehicle: Callable[..., Vehicle], service: Callable[..., Service]) -> None:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--engage", "--arm", "--configure")
    s.wait_for(r"in control", 20)
    v.bridge.proc.send_signal(signal.SIGSTOP)  # the autopilot freezes (as PX4 SIH's lockstep can)
    try:
        s.wait_for(r"handing back: ATTITUDE stream stale", 3)
    finally:
        v.bridge.proc.send_signal(signal.SIGCONT)
    v.wait_mode("LOITER", 8)
    s.wait_for(r"handed back: the vehicle is in LOITER", 8)
    code, _ = s.stop(signal.SIGINT)
    assert code == 0, s.output


def test_a_position_stream_that_starts_late_is_used_when_it_starts_and_its_loss_noticed(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    """ArduPilot sends no LOCAL_POSITION_NED until its EKF has an origin, which can come after we look: the
    altitude hold must not be decided once, at start (it was: the whole flight then ran on hover thrust)."""
    relay = UdpRelay(loss=0.0)
    relay.block.add(32)  # LOCAL_POSITION_NED withheld from the service
    try:
        v = vehicle("--flavour", "px4", relay=relay)
        s = service("--connect", v.url, "--engage", "--arm", "--configure")
        s.wait_for(r"no LOCAL_POSITION_NED yet", 20)
        s.wait_for(r"in control", 20)
        relay.block.clear()
        alt0 = float(s.wait_for(r"LOCAL_POSITION_NED arrived: altitude hold from (-?[\d.]+) m", 5).group(1))
        assert alt0 == pytest.approx(v.altitude_m(), abs=0.3)
        relay.block.add(32)
        s.wait_for(r"LOCAL_POSITION_NED stopped", 5)
        code, _ = s.stop(signal.SIGINT)
        assert code == 0, s.output
    finally:
        relay.close()


def _roll_deg(v: Vehicle, seconds: float) -> list[float]:
    return [math.degrees(m.roll) for m in v.attitudes(seconds) if m.get_type() == "ATTITUDE"]


@pytest.mark.long
@pytest.mark.parametrize("rate", [50, 100, 200, 250])
def test_one_design_flies_every_link_rate_measured_from_time_boot_ms(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], rate: int
) -> None:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--rate", str(rate), "--ref-deg", "6", "0", "0",
                "--params", "rates")  # one design, stated at 100 Hz
    got = float(s.wait_for(r"ATTITUDE at ([\d.]+) Hz").group(1))
    assert got == pytest.approx(rate, rel=0.03)
    if rate != 100:  # the shipped design is stated at 100 Hz
        t_ms = float(s.wait_for(r"design carried to the rate flown: T = ([\d.]+) ms").group(1))
        assert t_ms == pytest.approx(1000.0 / got, rel=1e-2)
    s.wait_for(r"in control", 20)
    time.sleep(2.5)
    v.drain()
    roll = _roll_deg(v, 1.0)
    assert roll and min(roll) > 5.5 and max(roll) < 6.5, roll
    code, _ = s.stop(signal.SIGINT)
    assert code == 0, s.output


@pytest.mark.long
def test_jitter_drops_duplicates_and_reordering_are_flown_through(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], relay: Callable[..., UdpRelay]
) -> None:
    r = relay(loss=0.05, dup=0.05, jitter_s=0.006, loss_up=0.02)
    v = vehicle("--flavour", "px4", relay=r)
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--ref-deg", "6", "0", "0",
                "--status-interval", "1")
    s.wait_for(r"in control", 25)
    time.sleep(3.0)
    v.drain()
    roll = _roll_deg(v, 1.5)
    assert roll and min(roll) > 5.3 and max(roll) < 6.7, roll
    st = s.wait_for(r"(\d+) gaps, (\d+) early, (\d+) late or doubled", 3)
    gaps, _, ignored = (int(x) for x in st.groups())
    assert gaps > 0 and ignored > 0, s.output  # seen, and flown through
    assert r.counts["dropped"] > 0 and r.counts["duplicated"] > 0
    code, _ = s.stop(signal.SIGINT)
    assert code == 0, s.output


DISTURBED = """
name = "disturbed-plant"
[design]
ts_s = 0.001
model_poles_rad_s = [-6.0, -6.0]
closed_loop_poles_rad_s = [-2.0, -2.0]
ndo_pole_rad_s = -50.0
model_numerator = "unity_dc"
[limits]
saturation = 24.0
[scenario]
initial_euler_deg = [0.0, 0.0, 0.0]
disturbance = "paper"        # from arming: 0 on [0, 5) s, 10 on [5, 8) s, eq. (30) after
disturbance_unit = "channel"
disturbance_scale = 1.0
"""


@pytest.mark.parametrize(
    ("output", "extra", "bound_deg"),
    [("rates", [], 0.8), ("attitude", [], 0.8), ("actuator", ["--rate", "250"], 0.8)],
)
@pytest.mark.long
def test_each_output_mode_flies_the_papers_disturbance_schedule_in_real_time(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path,
    output: str, extra: list[str], bound_deg: float,
) -> None:
    """The bridge applies the paper's schedule (as N on the moment channels) from arming. Measured
    2026-12-16: peak tilt after 5.5 s 0.22° (rates), 0.23° (attitude), 0.16° (actuator, 250 Hz); the rates
    design with its observer switched off (NDO pole −0.001 rad/s) peaks at 1.56° on the same flight."""
    plant = write(tmp_path / "plant.toml", DISTURBED)
    v = vehicle("--flavour", "px4", "--params", str(plant))
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--output", output, *extra)
    s.wait_for(r"in control", 20)
    v.drain()
    msgs = [m for m in v.attitudes(11.0) if m.get_type() == "ATTITUDE"]
    t0 = msgs[0].time_boot_ms
    late = [m for m in msgs if (m.time_boot_ms - t0) / 1000.0 >= 5.5]  # the 10 N step and eq. (30)
    peak = max(max(abs(math.degrees(m.roll)), abs(math.degrees(m.pitch))) for m in late)
    assert late and peak < bound_deg, (output, peak)
    assert "handing back" not in s.output
    code, _ = s.stop(signal.SIGINT)
    assert code == 0, s.output


def test_setpoints_flow_within_two_seconds_of_launch(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    """PX4 takes OFFBOARD only with a setpoint stream: the first accepted switch times the stream's start."""
    v = vehicle("--flavour", "px4")
    t0 = time.monotonic()
    s = service("--connect", v.url, "--configure")
    while v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) != M.MAV_RESULT_ACCEPTED:
        assert time.monotonic() - t0 < 2.5, "no setpoint stream 2.5 s after launch"
        time.sleep(0.05)
    assert time.monotonic() - t0 < 2.5
    code, took = s.stop(signal.SIGTERM)  # disarmed in OFFBOARD: never in control, nothing to hand back
    assert code == 0 and took < 2.0, s.output


@pytest.mark.long
@pytest.mark.paired  # flown and checked by what it says, not by the loop's timing
def test_arming_is_retried_until_the_vehicle_is_ready_with_progress(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    v.gcs.param_set_send("SIM_ARM_DELAY", 6.0)  # simulated seconds since boot, like an EKF waiting for GPS
    assert v.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_ARM_DELAY" and p.param_value == 6.0)
    s = service("--connect", v.url, "--engage", "--arm", "--configure")
    s.wait_for(r"arming: DENIED: Arming denied: estimator not ready .* retrying until the vehicle is ready", 10)
    secs = float(s.wait_for(r"armed after ([\d.]+) s", 15).group(1))
    assert secs > 1.0
    s.wait_for(r"in control", 5)
    assert s.stop(signal.SIGINT)[0] == 0


@pytest.mark.long
@pytest.mark.paired  # flown and checked by what it says, not by the loop's timing
def test_a_vehicle_that_never_arms_is_its_own_exit_code(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    v.gcs.param_set_send("SIM_ARM_DELAY", 600.0)
    assert v.recv("PARAM_VALUE", 3.0, lambda p: p.param_id == "SIM_ARM_DELAY")
    s = service("--connect", v.url, "--engage", "--arm", "--configure", "--arm-timeout", "3")
    assert s.wait(30) == 8, s.output
    assert "refused to arm for 3 s" in s.output and "Traceback" not in s.output


@pytest.mark.long
def test_ardupilot_attach_in_guided_nogps_and_release(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "ardupilot")
    s = service("--connect", v.url, "--ref-deg", "4", "0", "0", "--configure")
    s.wait_for(r"design flown at its own T = 10\.00 ms")
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 20) == M.MAV_RESULT_ACCEPTED  # the pilot: GUIDED_NOGPS
    assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    s.wait_for(r"in control", 5)
    time.sleep(2.5)
    v.drain()
    roll = _roll_deg(v, 1.0)
    assert roll and min(roll) > 3.5 and max(roll) < 4.5, roll
    assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 2) == M.MAV_RESULT_ACCEPTED  # ALT_HOLD
    s.wait_for(r"released: the vehicle is in ALT_HOLD", 5)
    code, took = s.stop(signal.SIGTERM)
    assert code == 0 and took < 2.0, s.output
    assert "handing back" not in s.output  # not in control: nothing to hand back


@pytest.mark.long
def test_attach_takes_over_at_once_a_vehicle_already_in_offboard(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    stop = threading.Event()

    def other_client() -> None:  # someone else flies it in OFFBOARD (level, hover thrust) until we start
        while not stop.is_set():
            v.gcs.mav.set_attitude_target_send(0, 1, 1, 7, (1, 0, 0, 0), 0, 0, 0, 0.5)
            time.sleep(0.05)

    t = threading.Thread(target=other_client, daemon=True)
    t.start()
    try:
        time.sleep(1.0)
        assert v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED
        assert v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        v.wait_mode("OFFBOARD")
        s = service("--connect", v.url, "--configure")
        s.wait_for(r"in control", 8)
    finally:
        stop.set()
        t.join()
    time.sleep(1.5)  # ours alone now: still OFFBOARD, flown by the law
    assert v.mode() == "OFFBOARD"
    code, took = s.stop(signal.SIGINT)
    assert code == 0 and took < 5.0, s.output
    v.wait_mode("LOITER")


def test_without_params_the_preset_nearest_the_asked_rate_is_flown(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    v = vehicle("--flavour", "px4")
    s = service("--connect", v.url, "--configure", "--rate", "250")
    s.wait_for(r"design flown at its own T = 4\.00 ms \(rates_250hz\)", 10)
    assert s.stop(signal.SIGINT)[0] == 0


@pytest.mark.long
@pytest.mark.paired
@pytest.mark.parametrize(("law", "output"), [("p", "rates"), ("autopilot", "attitude")])
def test_the_baselines_fly_through_the_same_service(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], tmp_path: Path, law: str, output: str
) -> None:
    """`--law p` / `--law autopilot`: engaged, climbed and handed back like ours, holding a 10° roll step."""
    v = vehicle("--flavour", "px4")
    steps = write(tmp_path / "steps.csv", "t_s,roll_deg,pitch_deg,yaw_deg\n0,0,0,0\n4,10,0,0\n")
    s = service("--connect", v.url, "--engage", "--arm", "--takeoff", "3", "--configure", "--ref-file", str(steps),
                "--law", law)
    if law == "p":
        s.wait_for(r"law p: K_p = [\d.]+, [\d.]+, [\d.]+ 1/s", 10)
    s.wait_for(rf"in control: {output} output", 20)
    v.drain()
    att = [m for m in v.attitudes(8.0) if m.get_type() == "ATTITUDE"]
    t0 = att[0].time_boot_ms
    held = [math.degrees(m.roll) for m in att if 6.5 <= (m.time_boot_ms - t0) / 1000.0 <= 8.0]
    assert held and min(held) > 9.0 and max(held) < 11.0, held
    assert s.stop(signal.SIGINT)[0] == 0, s.output
    assert "handed back: the vehicle is in LOITER, armed" in s.output


def test_a_baseline_in_the_wrong_output_mode_is_refused() -> None:
    import subprocess
    import sys

    for law, output in (("p", "attitude"), ("autopilot", "rates")):
        out = subprocess.run([sys.executable, "-m", "offboard.cli", "run", "--law", law, "--output", output],
                             check=False, capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and f"--law {law} flies --output" in out.stderr, out.stderr
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "run", "--p-gain", "1", "2", "3"],
                         check=False, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--p-gain is the gain of --law p" in out.stderr
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "run", "--law", "p", "--no-ndo"],
                         check=False, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--no-ndo is an option of the paper's law" in out.stderr


def test_without_params_ardupilot_flies_its_250_hz_preset_and_a_slower_link_is_told_its_rate(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service]
) -> None:
    """ArduCopter's own preset is stated at 250 Hz (D20: its loop holds best there, and ArduCopter streams
    ATTITUDE at 250 Hz exactly). The bridge speaks ArduPilot's flavour; its AUTOPILOT_VERSION is withheld, so the
    service takes it for a real ArduPilot. Over a link that passes one ATTITUDE in two (125 Hz) that design is
    not carried to a rate it was not checked at: the service says which --rate flies this link, and stops; a live
    CTL_RATE_HZ that slow is refused alike."""
    relay = UdpRelay(loss=0.0)
    relay.block.add(148)  # AUTOPILOT_VERSION: not our bridge, as far as the service can tell
    try:
        v = vehicle("--flavour", "ardupilot", relay=relay)
        s = service("--connect", v.url, "--configure")
        s.wait_for(r"parameter set rates_ardupilot_250hz \(no --params: the preset for rates on ardupilot\)", 15)
        assert float(s.wait_for(r"ATTITUDE at ([\d.]+) Hz", 10).group(1)) == pytest.approx(250.0, rel=0.03)
        s.wait_for(r"design flown at its own T = 4\.00 ms \(rates_ardupilot_250hz\)", 5)
        s.wait_for(r"parameter server: \d+ parameters at component 191", 10)
        # live, a ground station's CTL_RATE_HZ 100 is refused the same way (the stream back at 250 Hz)
        v.gcs.mav.param_set_send(1, 191, b"CTL_RATE_HZ", 100.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        s.wait_for(r"rate change to 100 Hz refused: rates_ardupilot_250hz is designed and checked at 250 Hz; at 100 "
                   r"Hz restart with --rate 100 \(rates_ardupilot\)", 10)
        assert s.stop(signal.SIGINT)[0] == 0, s.output
        relay.thin[30] = 2  # ATTITUDE: one in two
        slow = service("--connect", v.url, "--configure")
        assert slow.wait(20) == 7, slow.output
        assert ("rates_ardupilot_250hz is designed and checked at 250 Hz: this link flies --rate 100 "
                "(rates_ardupilot)") in slow.output and "Traceback" not in slow.output
        relay.thin.clear()
        told = service("--connect", v.url, "--configure", "--rate", "100")
        told.wait_for(r"design flown at its own T = 10\.00 ms \(rates_ardupilot\)", 20)
        assert told.stop(signal.SIGINT)[0] == 0, told.output
    finally:
        relay.close()
