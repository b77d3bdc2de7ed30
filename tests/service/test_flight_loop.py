"""The per-sample path of `offboard run`, fed real ATTITUDE messages: time from time_boot_ms, bad samples.

Every answer is decoded back from MAVLink bytes and must be finite and inside its limits.
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.controller import AttitudeController
from offboard.control.params import load_param_set
from offboard.link.mavlink import Codec, Parser, mavlink
from offboard.service.flight import FlightLoop
from offboard.service.modes import output_setup
from offboard.service.reference import Reference
from offboard.service.timing import SampleClock
from offboard.service.vertical import VerticalLoop

M = mavlink
TS = 0.01


def make_loop(
    output: str = "rates", axes: tuple[bool, bool, bool] = (True, True, True), packed: bool = True
) -> tuple[FlightLoop, list]:
    """``packed``: the controlled answers go through the codec's packer (as in `offboard run`), the rest through
    message objects; False: all through message objects. Either way every answer is parsed back from bytes."""
    pset = load_param_set(output)
    setup = output_setup(output, pset.inner_loop, TS, hover_thrust=0.5)
    ctl = AttitudeController(pset.design_at(TS), setup.model, u_limit=setup.u_limit)
    sent: list = []
    codec, parser = Codec(1, 191), Parser()

    def send(msg: object) -> None:  # through real bytes, as the link would
        sent.extend(parser.feed(codec.encode(msg), datagram=True))

    def send_packed(t_ms: int, mask: int, q: tuple, rates: tuple, thrust: float) -> None:
        sent.extend(parser.feed(codec.attitude_target(t_ms, (1, 1), mask, q, rates, thrust), datagram=True))

    loop = FlightLoop(
        setup, ctl, VerticalLoop(0.5), Reference(), send=send, target=lambda: (1, 1), axes=axes, standby=True,
        send_attitude_target=send_packed if packed else None,
    )
    return loop, sent


def attitude(t_ms: int, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.3, rates: float = 0.0) -> object:
    return M.MAVLink_attitude_message(t_ms, roll, pitch, yaw, rates, rates, rates)


def check_finite_and_limited(msg: object, rate_limit: float = 2.0) -> None:
    assert msg.get_type() == "SET_ATTITUDE_TARGET"  # type: ignore[attr-defined]
    vals = [*msg.q, msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate, msg.thrust]  # type: ignore[attr-defined]
    assert all(math.isfinite(v) for v in vals)
    assert 0.0 <= msg.thrust <= 1.0  # type: ignore[attr-defined]
    assert max(abs(msg.body_roll_rate), abs(msg.body_pitch_rate), abs(msg.body_yaw_rate)) <= rate_limit + 1e-6  # type: ignore[attr-defined]


def test_standby_is_level_at_the_current_heading_and_control_answers_every_new_sample() -> None:
    loop, sent = make_loop()
    loop.on_attitude(attitude(1000, roll=0.1, yaw=1.2))
    assert len(sent) == 1 and sent[0].type_mask == 7  # quaternion + thrust
    w, x, y, z = sent[0].q
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-7)
    assert 2 * math.atan2(z, w) == pytest.approx(1.2, abs=1e-6)  # not a swing to north
    loop.take_control()
    for k in range(1, 11):
        loop.on_attitude(attitude(1000 + 10 * k, roll=0.1, yaw=1.2))
    assert len(sent) == 11 and all(m.type_mask == 128 for m in sent[1:])
    assert loop.stats.controlled == 10
    assert sent[-1].body_roll_rate < 0  # rolls back toward level


def test_duplicates_and_late_samples_are_not_answered_early_ones_are_without_stepping() -> None:
    loop, sent = make_loop()
    loop.take_control()
    loop.on_attitude(attitude(1000, roll=0.1))
    loop.on_attitude(attitude(1000, roll=0.1))  # doubled
    loop.on_attitude(attitude(990, roll=0.1))  # out of order
    assert len(sent) == 1 and loop.stats.ignored == 2
    integ_before = loop.controller.precontroller.integrator
    loop.on_attitude(attitude(1003, roll=0.1))  # faster than the design: answered, controller not stepped
    assert len(sent) == 2 and loop.stats.early == 1
    assert sent[1].body_roll_rate == pytest.approx(sent[0].body_roll_rate, abs=1e-6)
    assert loop.controller.precontroller.integrator == integ_before
    loop.on_attitude(attitude(1010, roll=0.1))
    assert len(sent) == 3 and loop.stats.controlled == 2


def test_an_early_sample_during_identification_gets_the_excitation_not_the_laws_last_command() -> None:
    """PX4 streams 100 Hz with 4 ms gaps among the 8/12/16 ms ones (8 % of them "early"): each must carry the
    doublet's value. Answered with the law's last command, the excitation on real PX4 had holes in it."""
    loop, sent = make_loop()
    loop.take_control()
    loop.on_attitude(attitude(1000, roll=0.1))
    log: list = []
    loop.excite(0, lambda s: 0.2 if s < 0.1 else None, log, lambda: None)
    for t in (1010, 1014, 1022, 1034, 1038, 1046):  # PX4's 4/8/12 ms gaps
        loop.on_attitude(attitude(t))
    assert [round(m.body_roll_rate, 6) for m in sent[1:]] == [0.2] * 6
    assert [row[0] for row in log] == [1010, 1014, 1022, 1034, 1038, 1046]


def test_a_gap_does_not_feed_the_observer_a_one_period_prediction() -> None:
    loop, _ = make_loop()
    loop.take_control()
    for k in range(20):
        loop.on_attitude(attitude(1000 + 10 * k, roll=0.05 + 0.001 * k))
    before = loop.controller.observer.estimate
    assert any(d != 0.0 for d in before)  # the observer is working on these samples
    loop.on_attitude(attitude(1000 + 10 * 19 + 40, roll=0.07))  # three samples missing
    assert loop.stats.gaps == 1
    assert loop.controller.observer.estimate == before  # not updated from a one-period prediction
    loop.on_attitude(attitude(1000 + 10 * 19 + 50, roll=0.07))
    assert loop.controller.observer.estimate != before  # and back to work on the next period


def test_nan_and_gimbal_lock_hold_the_last_meaning_and_reset_on_recovery() -> None:
    loop, sent = make_loop("attitude")
    loop.take_control()
    for k in range(5):
        loop.on_attitude(attitude(1000 + 10 * k, roll=0.2, yaw=0.5))
    last_valid = sent[-1]
    loop.on_attitude(attitude(1050, roll=math.nan))
    loop.on_attitude(attitude(1060, pitch=math.radians(89.0)))
    assert loop.stats.invalid == 2
    for m in sent[-2:]:  # attitude mode: the last valid attitude, not level and north
        assert tuple(m.q) == pytest.approx(tuple(last_valid.q))
        assert all(math.isfinite(v) for v in m.q)
    loop.on_attitude(attitude(1070, roll=0.2, yaw=0.5))
    assert loop.stats.controlled == 6  # flying again, from a reset controller


def test_rates_mode_invalid_sample_holds_attitude_with_zero_rates() -> None:
    loop, sent = make_loop("rates")
    loop.take_control()
    loop.on_attitude(attitude(1000, roll=0.2))
    loop.on_attitude(attitude(1010, roll=math.inf))
    assert sent[-1].type_mask == 128
    assert (sent[-1].body_roll_rate, sent[-1].body_pitch_rate, sent[-1].body_yaw_rate) == (0.0, 0.0, 0.0)


def test_reboot_restarts_the_clock_and_the_controller() -> None:
    loop, _ = make_loop()
    loop.take_control()
    for k in range(5):
        loop.on_attitude(attitude(50_000 + 10 * k, roll=0.1))
    loop.on_attitude(attitude(200, roll=0.1))  # time_boot_ms went back: the autopilot rebooted
    assert loop.stats.reboots == 1
    loop.on_attitude(attitude(210, roll=0.1))
    assert loop.stats.controlled == 7


def test_axes_not_flown_hold_zero_rate() -> None:
    loop, sent = make_loop("rates", axes=(True, False, False))
    loop.take_control()
    for k in range(5):
        loop.on_attitude(attitude(1000 + 10 * k, roll=0.2, pitch=0.2, yaw=0.3))
    m = sent[-1]
    assert m.body_roll_rate < 0
    assert abs(m.body_pitch_rate) < 0.05 and abs(m.body_yaw_rate) < 0.05  # only eq. (1)'s coupling of roll


def test_envelope_trips_once_and_answers_with_level() -> None:
    trips: list[str] = []
    loop, sent = make_loop()
    loop._on_trip = trips.append  # the supervisor's hook
    loop.take_control()
    loop.on_attitude(attitude(1000, roll=0.1))
    loop.on_attitude(attitude(1010, roll=math.radians(60)))
    loop.on_attitude(attitude(1020, roll=math.radians(61)))
    assert len(trips) == 1 and "envelope" in trips[0]
    assert sent[-1].type_mask == 7


def test_a_yaw_limit_cycle_is_a_trip_with_its_axis_and_frequency() -> None:
    """±10° of yaw at 0.8 Hz around the heading held (what PX4 SIH flew with the shipped design): handed back
    within four seconds, naming yaw — the envelope (tilt, rate, error) never saw it."""
    trips: list[str] = []
    loop, _ = make_loop()
    loop._on_trip = trips.append
    loop.take_control()
    for k in range(800):
        yaw = 0.3 + math.radians(10.0) * math.sin(2 * math.pi * 0.8 * k * TS)
        loop.on_attitude(attitude(1000 + 10 * k, yaw=yaw, rates=0.0))
        if trips:
            break
    assert trips and trips[0].startswith("sustained oscillation on yaw"), trips
    assert k * TS < 4.5 and "0.8" in trips[0]
    # the same swing asked for (--ref-sine yaw:10:0.8) and lagged behind is tracking, not a limit cycle
    from offboard.service.reference import Reference, Sine

    loop, _ = make_loop()
    loop.reference = Reference(sines=(Sine(2, math.radians(10.0), 0.8),))
    trips.clear()
    loop._on_trip = trips.append
    loop.take_control()
    for k in range(800):
        yaw = 0.3 + math.radians(10.0) * math.sin(2 * math.pi * 0.8 * k * TS - 1.0)
        loop.on_attitude(attitude(1000 + 10 * k, yaw=yaw, rates=0.0))
    assert not trips, trips


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(min_value=-50, max_value=200),
            st.floats(allow_nan=True, allow_infinity=True, width=32),
            st.floats(min_value=-1.5, max_value=1.5, width=32),
            st.floats(allow_nan=True, allow_infinity=True, width=32),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_whatever_arrives_what_leaves_is_finite_and_limited(samples: list[tuple[int, float, float, float]]) -> None:
    loop, sent = make_loop()
    loop.take_control()
    t = 10_000
    for dt, roll, pitch, rate in samples:
        t = max(0, t + dt)
        loop.on_attitude(attitude(t, roll=roll, pitch=pitch, rates=rate))
    for m in sent:
        check_finite_and_limited(m)
    assert loop.stats.errors == 0


_FIELDS = ("time_boot_ms", "target_system", "target_component", "type_mask", "q", "body_roll_rate",
           "body_pitch_rate", "body_yaw_rate", "thrust")


@pytest.mark.parametrize("output", ["rates", "attitude"])
@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(min_value=-5, max_value=30),
            st.floats(allow_nan=True, allow_infinity=True, width=32),
            st.floats(min_value=-1.5, max_value=1.5, width=32),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_packed_answers_are_the_message_answers(output: str, samples: list[tuple[int, float, float]]) -> None:
    """The flight loop's packed answers (`offboard run`'s path) decode to exactly what the message-object path
    sends, sample for sample — controlled, invalid-hold and tripped alike."""
    runs = []
    for packed in (True, False):
        loop, sent = make_loop(output, packed=packed)
        loop.take_control()
        t = 10_000
        for dt, roll, pitch in samples:
            t = max(0, t + dt)
            loop.on_attitude(attitude(t, roll=roll, pitch=pitch, yaw=0.4))
        runs.append([tuple(getattr(m, f) for f in _FIELDS) for m in sent])
    assert runs[0] == runs[1]


def test_sample_clock_rate_is_the_stream_mean_not_the_median_gap() -> None:
    clock = SampleClock(0.01)
    t = 0
    for k in range(101):  # PX4's 8/12 ms alternation at "100 Hz"
        clock.classify(t)
        t += 8 if k % 2 else 12
    assert clock.rate_hz == pytest.approx(100.0, rel=1e-3)


@settings(max_examples=100, deadline=None)
@given(loss=st.floats(0.0, 0.35), seed=st.integers(0, 2**16), px4=st.booleans())
def test_sample_clock_rate_is_the_streamed_rate_through_a_lossy_link(loss: float, seed: int, px4: bool) -> None:
    """A 100 Hz stream (even, or PX4's 8/12 ms) with up to 35 % of its samples lost, the losses told as the link
    sees them (sequence gaps): the rate streamed, within 2 % — not the rate received, which the design would
    otherwise be carried to."""
    import random

    rng = random.Random(seed)
    clock = SampleClock(0.01)
    t, lost = 0, 0
    for k in range(1024):
        if rng.random() >= loss or k == 0:
            clock.classify(t, lost)
            lost = 0
        else:
            lost += 1
        t += (8 if k % 2 else 12) if px4 else 10
    rate = clock.rate_hz
    assert rate is not None and rate == pytest.approx(100.0, rel=0.02)


def _px4_stream_ms(n: int, interval_ms: int, seed: int) -> list[int]:
    """time_boot_ms of an ATTITUDE stream as PX4's MavlinkStream::update schedules it: the main loop wakes on
    a 4 ms grid (sometimes a tick late), sends when the interval is due (less 0.3 loop delays), and advances
    its schedule by exactly one interval unless it fell 1.5 intervals behind."""
    import random

    rng = random.Random(seed)
    out: list[int] = []
    t, last_sent = 0, -interval_ms
    while len(out) < n:
        t += 4 * (2 if rng.random() < 0.15 else 1)
        dt = t - last_sent
        if dt > interval_ms - 0.3 * 4:
            out.append(t)
            last_sent = last_sent + interval_ms if 1.5 * interval_ms > dt else t
    return out


@pytest.mark.parametrize("interval_ms", [20, 10, 4])
def test_sample_clock_reads_px4s_4ms_grid_within_1_percent(interval_ms: int) -> None:
    """PX4 delivers 100 Hz as 4/8/12/16 ms gaps on its 4 ms grid (notes.md §2); the estimator that dropped
    gaps over 1.5 medians read it as 139-145 Hz. The rate streamed is the span over the samples."""
    times = _px4_stream_ms(1024, interval_ms, seed=interval_ms)
    gaps = {b - a for a, b in itertools.pairwise(times)}
    if interval_ms == 10:
        assert {8, 12, 16} <= gaps  # the emulation does spread it over the grid
    truth = 1000.0 * (len(times) - 1) / (times[-1] - times[0])
    clock = SampleClock(1.0 / truth)  # the design carried to the rate measured, as the service does
    for t in times:
        clock.classify(t)
    assert clock.rate_hz == pytest.approx(truth, rel=0.01)
    assert clock.counts["gap"] == 0  # jitter is not a lost sample


@settings(max_examples=50, deadline=None)
@given(loss=st.floats(0.0, 0.35), seed=st.integers(0, 2**16), interval_ms=st.sampled_from([10, 20]))
def test_sample_clock_px4_jitter_and_loss_together(loss: float, seed: int, interval_ms: int) -> None:
    """PX4's jittered stream through a link that loses up to 35 % of it, each loss told as the link sees it (a
    sequence gap, here on the sample itself; other messages lost between two samples count the same): within
    3 % of the rate streamed (the gaps kept are a sample of the jitter: at 35 % loss ~40 % of them are left).
    Not at 200 Hz: there PX4's own gaps are 4 and 8 ms, and one 4 ms period lost between two 4 ms samples looks
    exactly like one of them — undecidable from the stream, so the estimate keeps it (reads low under heavy
    loss) rather than read PX4's loss-free 197 Hz high."""
    import random

    rng = random.Random(seed)
    times = _px4_stream_ms(1024, interval_ms, seed)
    truth = 1000.0 * (len(times) - 1) / (times[-1] - times[0])
    clock = SampleClock(1.0 / truth)
    lost = 0
    for k, t in enumerate(times):
        if k == 0 or rng.random() >= loss:
            clock.classify(t, lost)
            lost = 0
        else:
            lost += 1
    assert clock.rate_hz == pytest.approx(truth, rel=0.03)


def test_sample_clock_loss_told_with_a_duplicate_counts_for_the_next_sample() -> None:
    clock = SampleClock(0.01)
    for t, lost in [(0, 0), (10, 0), (10, 3), (50, 0), (60, 0)]:
        clock.classify(t, lost)
    assert clock.counts["gap"] == 1 and clock.counts["duplicate"] == 1
    assert clock.rate_hz == pytest.approx(100.0)  # the 40 ms gap that held the losses is left out


def test_sample_clock_a_sequence_gap_inside_a_short_gap_is_no_lost_sample() -> None:
    """PX4 SITL skips ~6 % of its sequence numbers, sending nothing under them: a sequence gap inside an
    ordinary gap (here PX4's 16 ms at 100 Hz) is kept in the rate — leaving them all out read PX4's 100.0 Hz as
    102 Hz."""
    clock = SampleClock(0.01)
    gaps = [8, 12] * 10 + [16, 4]
    lost = {3: 1, 20: 2, 21: 1}  # on a 12, on the 16 and on the 4 ms gap after it
    t = 0
    clock.classify(t)
    for k, g in enumerate(gaps):
        t += g
        clock.classify(t, lost.get(k, 0))
    assert clock.rate_hz == pytest.approx(100.0)
    assert clock.counts["gap"] == 0
