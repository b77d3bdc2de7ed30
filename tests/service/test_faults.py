"""The loopback HIL under faults (offboard.experiments.fault_proxy between `offboard run` and sim-bridge, real
time, the paper's schedule as 10 N): the service flies through loss, delay, jitter, duplicates and corruption
without handing back; a cut link trips the deadman and the vehicle's own failsafe, and when the link returns
the pilot can give the service the vehicle again."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from offboard.experiments.fault_proxy import FaultProxy, Faults
from offboard.experiments.flight_record import read_flight
from offboard.link.params import encode_param_value
from tests.service.conftest import Service, Vehicle

M = mavutil.mavlink


def _paper_disturbance(v: Vehicle) -> None:
    int32 = M.MAV_PARAM_TYPE_INT32
    for name in (b"SIM_DIST_TYPE", b"SIM_DIST_UNIT"):  # the schedule from arming, as 10 N per channel
        v.gcs.mav.param_set_send(1, 1, name, encode_param_value("px4", 2, int32), int32)
        assert v.recv("PARAM_VALUE", 2.0, lambda m, n=name: m.param_id == n.decode()) is not None


@pytest.mark.long
def test_a_bad_link_is_flown_through(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], proxy: Callable[..., FaultProxy], tmp_path: Path
) -> None:
    p = proxy(Faults(loss=0.05, delay_s=0.005, jitter_s=0.002, dup=0.01, corrupt=0.01))
    v = vehicle("--flavour", "px4", relay=p)
    _paper_disturbance(v)
    tlog = tmp_path / "flight.tlog"
    s = service("--connect", f"udpin:127.0.0.1:{p.service_port}", "--engage", "--arm", "--configure",
                "--rate", "100", "--tlog", str(tlog), "--telemetry-hz", "100")
    s.wait_for(r"in control", 25)
    time.sleep(12.0)
    v.drain()
    assert v.mode() == "OFFBOARD"
    code, _ = s.stop()
    assert code == 0 and "ATTITUDE stream stale" not in s.output, s.output
    assert p.down.counts.dropped > 20 and p.down.counts.corrupted > 5 and p.up.counts.dropped > 20
    assert int(s.wait_for(r"frames refused: (\d+) malformed").group(1)) > 0  # corruption caught by the CRC
    rec = read_flight(tlog)
    t = rec.t_ctl_s - rec.t_ctl_s[0]
    err = np.abs(rec.error_deg[(t >= 5.0) & (t <= 12.0), :2])
    assert err.size > 1000 and float(err.max()) < 1.0, float(err.max())  # a clean link: 0.28° peak on [8, 20] s


def test_a_cut_link_trips_both_failsafes_and_the_pilot_can_hand_back_after(
    vehicle: Callable[..., Vehicle], service: Callable[..., Service], proxy: Callable[..., FaultProxy]
) -> None:
    p = proxy(Faults())
    v = vehicle("--flavour", "px4", relay=p)
    s = service("--connect", f"udpin:127.0.0.1:{p.service_port}", "--engage", "--arm", "--configure")
    s.wait_for(r"in control", 25)
    time.sleep(1.0)
    p.cut(2.5)
    s.wait_for(r"handing back: ATTITUDE stream stale", 3)  # our deadman (0.5 s)
    hb = v.wait_mode("LOITER", 6)  # and the vehicle's own: COM_OF_LOSS_T after the last setpoint
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    while p.is_cut:
        time.sleep(0.05)
    time.sleep(1.0)  # the link is back
    assert s.proc.poll() is None
    for _ in range(10):  # the pilot gives it back: accepted once the standby setpoints flow again
        if v.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0) == M.MAV_RESULT_ACCEPTED:
            break
        time.sleep(0.5)
    v.wait_mode("OFFBOARD", 6)
    deadline = time.monotonic() + 5
    while s.output.count("in control:") < 2 and time.monotonic() < deadline:
        time.sleep(0.1)
    assert s.output.count("in control:") == 2, s.output
    tilt = [math.degrees(math.hypot(m.roll, m.pitch)) for m in v.attitudes(1.5) if m.get_type() == "ATTITUDE"]
    assert tilt and max(tilt) < 3.0
    code, _ = s.stop()
    assert code == 0, s.output
