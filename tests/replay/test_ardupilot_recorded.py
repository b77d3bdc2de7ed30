"""What real ArduCopter SITL (4.7.0-dev, master 90700977c553) did, replayed on a machine without one.

Flown with `offboard run` / `offboard identify` on SERIAL1 (udp 14540) and recorded with their own ``--tlog``
(tests/data/sitl/README.md says how each was flown).
"""

from __future__ import annotations

import json
import math

import pytest

from offboard.control.identify import MAX_DELAY_S
from offboard.service.timing import SampleClock
from tests.replay.recorded import DATA, OURS, attitude_stream, frames, modes, refit_identification, same_fit


@pytest.mark.parametrize(("name", "asked_hz"), [("ap_stream_50hz", 50), ("ap_stream_100hz", 100),
                                                 ("ap_stream_250hz", 250), ("ap_identify", 100)])
def test_the_sample_clock_reads_each_real_ardupilot_stream_within_1_percent(name: str, asked_hz: int) -> None:
    """ArduCopter streams what it is asked for, on its 400 Hz loop (250 Hz as 2/3/5 ms gaps) and with no
    sequence gaps; the clock reads it."""
    s = attitude_stream(name)
    clock = SampleClock(1.0 / asked_hz, window=1024)
    for t, lost in zip(s.t_ms, s.lost_before, strict=True):
        clock.classify(t, lost)
    truth = s.rate_over_last(1025)
    assert clock.rate_hz == pytest.approx(truth, rel=0.01)
    assert truth == pytest.approx(asked_hz, rel=0.01)


def test_identify_on_the_recorded_doublets_gives_what_it_gave_live() -> None:
    fits = refit_identification("ap_identify")
    for name, (fit, want) in fits.items():
        assert same_fit(fit, want), (name, fit, want)
    # ArduCopter SITL's loops: roll and pitch ~14 ms + 26 ms, yaw ~20 times slower
    assert fits["yaw"][1]["tau_s"] > 10 * max(fits["roll"][1]["tau_s"], fits["pitch"][1]["tau_s"])

@pytest.mark.long
@pytest.mark.offline  # three second-order fits over 0.25 s of delay at 250 Hz: ~30 s
def test_identify_in_attitude_output_at_250_hz_gives_what_it_gave_live() -> None:
    """Attitude output at 250 Hz (2026-12-25): the angle setpoints decoded from the quaternions we sent, yaw as the
    offset from the heading held, are the trains identify fitted live; ArduCopter's attitude loop answers roll
    and pitch at ω_n ~15 rad/s, overdamped, within 10-12 ms, yaw three times slower after 114 ms."""
    fits = refit_identification("ap_identify_attitude_250hz", amplitude_deg=3.0, max_delay_s=MAX_DELAY_S,
                                output="attitude")
    for name, (fit, want) in fits.items():
        assert fit.order == 2 and same_fit(fit, want), (name, fit, want)
        assert fit.samples == pytest.approx(250 * 10.1, rel=0.01)  # the 10.1 s train at 250 Hz
    roll, pitch, yaw = (fits[a][0] for a in ("roll", "pitch", "yaw"))
    for f in (roll, pitch):
        assert 12.0 < f.omega_n_rad_s < 19.0 and f.zeta > 1.0 and f.delay_s <= 0.016
    assert yaw.omega_n_rad_s < roll.omega_n_rad_s / 2.5 and yaw.delay_s > 5 * roll.delay_s


def test_a_lost_link_keeps_the_last_setpoint_for_guid_timeout_then_levels_in_guided_nogps() -> None:
    """A relay dropped every datagram of the service: ArduCopter kept flying its last body-rate target for
    GUID_TIMEOUT (3 s by default — the vehicle yawed and rolled on), then levelled, staying in GUIDED_NOGPS
    and armed. That is why the configuration check asks for GUID_TIMEOUT ≤ 1 s."""
    meta = json.loads((DATA / "ap_failsafe_guided.json").read_text())
    muted, timeout = meta["muted_unix_s"], meta["params"]["GUID_TIMEOUT"]
    changes = modes("ap_failsafe_guided", "ardupilot")
    assert [c[1:] for c in changes if c[0] >= muted] == []  # no mode change after the link died
    assert [c for c in changes if c[0] < muted][-1][1:] == ("GUIDED_NOGPS", True)
    att = [(m._timestamp - muted, math.degrees(m.roll), math.degrees(m.yaw)) for m in frames("ap_failsafe_guided")
           if m.get_type() == "ATTITUDE" and m.get_srcComponent() == 1]
    before = [r for r in att if -1.0 <= r[0] < 0.0]
    still_flying = [r for r in att if 0.5 <= r[0] < timeout - 0.5]
    levelled = [r for r in att if timeout + 1.0 <= r[0] < timeout + 3.0]
    assert max(abs(r[1]) for r in still_flying) > max(abs(r[1]) for r in before) + 2.0  # the last command flew on
    assert levelled and max(abs(r[1]) for r in levelled) < 1.0


def test_engage_guided_take_off_and_sigint_hand_back_as_ardupilot_showed_them() -> None:
    changes = [c[1:] for c in modes("ap_engage_handback", "ardupilot")]
    assert changes == [("STABILIZE", False), ("GUIDED", False), ("GUIDED", True), ("GUIDED_NOGPS", True),
                       ("BRAKE", True)]


def test_the_whole_parameter_list_came_through_ardupilots_routing() -> None:
    got: dict[int, str] = {}
    count = None
    for m in frames("ap_gcs_param_list"):
        if m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == OURS:
            got[int(m.param_index)] = m.param_id
            count = int(m.param_count)
    assert count is not None and count > 30 and sorted(got) == list(range(count))
