"""What real PX4 SITL (SIH, PX4 main 0d4ae424d3fa) did, replayed on a machine without one.

The flights in tests/data/sitl/ were flown with `offboard run` / `offboard identify` and recorded with
their own ``--tlog`` (how each was flown: that folder's README.md). A change that breaks what the real
autopilot did fails here: the sample clock must read each real stream's rate; identify's fit on the
recorded doublets must give what it gave live; PX4's failsafe decisions must be the ones our flavour
facts predict, and sim-bridge's PX4 flavour must take the same ones.
"""

from __future__ import annotations

import json

import pytest

from offboard.link.flavours import PX4_OFFBOARD_LOSS_ACTIONS, PX4_RCL_ACTIONS
from offboard.service.timing import SampleClock
from tests.replay.recorded import DATA, OURS, attitude_stream, frames, modes, refit_identification, same_fit


@pytest.mark.parametrize(("name", "asked_hz"), [("px4_stream_50hz", 50), ("px4_stream_100hz", 100),
                                                 ("px4_stream_250hz", 250), ("px4_identify", 100)])
def test_the_sample_clock_reads_each_real_px4_stream_within_1_percent(name: str, asked_hz: int) -> None:
    """PX4 delivers its streams on a 4 ms grid (100 Hz as 4/8/12/16 ms gaps, 250 asked as ~197 Hz of 4/8 ms)
    and leaves sequence gaps with nothing lost: the clock, fed as the flight loop feeds it (sequence gaps
    counted per system), reads the rate streamed over its window. The estimator before 2026-12-19 read the
    100 Hz recording as 141 Hz and the 250 Hz one as 250 Hz."""
    s = attitude_stream(name)
    window = 1024
    clock = SampleClock(1.0 / asked_hz, window=window)
    for t, lost in zip(s.t_ms, s.lost_before, strict=True):
        clock.classify(t, lost)
    truth = s.rate_over_last(window + 1)
    assert clock.rate_hz == pytest.approx(truth, rel=0.01)
    assert sum(s.lost_before) > 0  # the recording does hold PX4's sequence gaps
    if asked_hz == 100:
        gaps = {b - a for a, b in zip(s.t_ms[-window:], s.t_ms[-window + 1:], strict=False)}
        assert {4, 8, 12, 16} <= gaps  # and its 4 ms grid


def test_identify_on_the_recorded_doublets_gives_what_it_gave_live() -> None:
    """The doublets `offboard identify` flew on PX4, cut from the recording exactly as the service logged them
    live (the setpoints must be the doublet train, sample for sample), fitted again: the file it wrote."""
    fits = refit_identification("px4_identify")
    for name, (fit, want) in fits.items():
        assert same_fit(fit, want), (name, fit, want)
    # what PX4 SITL's loops are, for the record: roll and pitch ~55 ms + ~35 ms, yaw ~8 times slower
    assert fits["yaw"][1]["tau_s"] > 5 * max(fits["roll"][1]["tau_s"], fits["pitch"][1]["tau_s"])


@pytest.mark.parametrize("name", ["px4_failsafe_default", "px4_failsafe_configured"])
def test_px4s_offboard_loss_failsafe_is_the_one_our_flavour_facts_predict(name: str) -> None:
    """The service flew, then a relay dropped its every datagram (the service kept recording): PX4 left
    OFFBOARD within COM_OF_LOSS_T plus one HEARTBEAT period, for the mode COM_OBL_RC_ACT says — and with
    the default stick-mode action and no RC, for NAV_RCL_ACT's (Return)."""
    meta = json.loads((DATA / f"{name}.json").read_text())
    p = meta["params"]
    action = PX4_OFFBOARD_LOSS_ACTIONS[p["COM_OBL_RC_ACT"]]
    if p["COM_OBL_RC_ACT"] in (0, 1, 2):
        action = PX4_RCL_ACTIONS[p["NAV_RCL_ACT"]]
    changes = modes(name, "px4")
    muted = meta["muted_unix_s"]
    before = [m for m in changes if m[0] < muted]
    after = [m for m in changes if m[0] >= muted]
    assert before[-1][1:] == ("OFFBOARD", True)
    assert after and after[0][1:] == (action, True), changes  # still armed: flying on PX4's own
    assert after[0][0] - muted <= p["COM_OF_LOSS_T"] + 1.1
    # and what the service did meanwhile: it kept answering every sample until it saw the change
    sent = [m for m in frames(name) if m.get_srcComponent() == OURS and m.get_type() == "SET_ATTITUDE_TARGET"]
    assert sum(muted < m._timestamp < after[0][0] for m in sent) > 50


def test_engage_and_sigint_hand_back_as_px4_showed_them() -> None:
    """`offboard run --engage --arm --takeoff 5 --configure`, Ctrl-C after ~12 s: PX4's HEARTBEATs go
    Hold (disarmed) → OFFBOARD → armed → Hold (still armed), and the setpoints started before the switch."""
    changes = modes("px4_engage_handback", "px4")
    assert [m[1:] for m in changes] == [("LOITER", False), ("OFFBOARD", False), ("OFFBOARD", True), ("LOITER", True)]
    sent = [m._timestamp for m in frames("px4_engage_handback")
            if m.get_srcComponent() == OURS and m.get_type() == "SET_ATTITUDE_TARGET"]
    assert changes[1][0] - sent[0] >= 1.0  # ≥ 1 s of setpoints before PX4 entered OFFBOARD (its rule)


def test_the_whole_parameter_list_came_through_px4s_forwarding() -> None:
    """A ground station on PX4's GCS link asked component 191 once: every PARAM_VALUE arrived (18 of 36
    did when the server sent bursts of 10 every 5 ms)."""
    got: dict[int, str] = {}
    count = None
    for m in frames("px4_gcs_param_list"):
        if m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == OURS:
            got[int(m.param_index)] = m.param_id
            count = int(m.param_count)
    assert count is not None and count > 30 and sorted(got) == list(range(count))
