"""The baselines (`--law p`, `--law autopilot`): the P gain rule checked on the loop's frequency response
computed independently (numpy, the exact transfer function), and the per-sample laws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.baseline import p_gain_for_loop
from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.errors import ParameterError
from offboard.control.params import load_param_set
from offboard.service.modes import output_setup


def phase_margin_deg(kp: float, tau: float, delay: float, gain: float) -> float:
    """Of L(jω) = K K_p e^{−jωd} / (jω (τ jω + 1)), on a dense grid: 180° + ∠L at |L| = 1."""
    w = np.logspace(-3, 4, 400_000)
    mag = gain * kp / (w * np.sqrt(1.0 + (w * tau) ** 2))
    wc = w[np.argmin(np.abs(mag - 1.0))]
    phase = -90.0 - math.degrees(math.atan(wc * tau)) - math.degrees(wc * delay)
    return 180.0 + phase


@settings(max_examples=60, deadline=None)
@given(st.floats(0.005, 0.6), st.floats(0.0, 0.2), st.floats(0.5, 2.0))
def test_the_p_gain_leaves_at_least_the_stated_phase_margin(tau: float, delay: float, gain: float) -> None:
    kp = p_gain_for_loop(tau, delay, gain)
    pm = phase_margin_deg(kp, tau, delay, gain)
    assert 59.5 <= pm <= 80.0  # the rule's crossover is at or above the true one: never less margin


def test_the_gains_for_the_loops_the_autopilots_showed() -> None:
    """PX4 SIH roll (τ 59 ms, 38 ms, K 1.1) and ArduCopter roll (15 ms, 26 ms): the textbook gains, 5 and 13 1/s."""
    assert p_gain_for_loop(0.0587, 0.038, 1.098) == pytest.approx(5.0, abs=0.1)
    assert p_gain_for_loop(0.0147, 0.026, 1.014) == pytest.approx(12.7, abs=0.2)
    with pytest.raises(ParameterError):
        p_gain_for_loop(0.0, 0.01)


def _ctl(law: str, output: str = "rates", **kw: object) -> AttitudeController:
    p = load_param_set(output)
    setup = output_setup(output, p.inner_loop, p.ts_s)
    return AttitudeController(p.design_at(), setup.model, u_limit=setup.u_limit, law=law, **kw)  # type: ignore[arg-type]


@settings(max_examples=60, deadline=None)
@given(st.tuples(*[st.floats(-1.0, 1.0)] * 3), st.tuples(*[st.floats(-3.2, 3.2)] * 3))
def test_the_p_law_is_gain_times_the_wrapped_error_clamped(ang: tuple[float, float, float],
                                                           ref: tuple[float, float, float]) -> None:
    k = (4.0, 5.0, 1.5)
    ctl = _ctl("p", p_gain=k)
    out = ctl.step(AttitudeMeasurement(ang, (0.0, 0.0, 0.0)), ref)
    for a in range(3):
        e = math.remainder(ref[a] - ang[a], 2 * math.pi)
        assert out.error_rad[a] == pytest.approx(e, abs=1e-9)
        assert out.u[a] == pytest.approx(max(-2.0, min(2.0, k[a] * e)), abs=1e-9)  # rates preset: 2 rad/s


def test_the_autopilot_law_sends_the_reference_and_the_p_law_needs_its_gain() -> None:
    ctl = _ctl("autopilot", "attitude")
    out = ctl.step(AttitudeMeasurement((0.1, -0.2, 1.0), (0.5, 0.0, 0.0)), (0.05, 0.0, 2.0))
    assert out.u == (0.05, 0.0, 2.0) and out.valid
    bad = ctl.step(AttitudeMeasurement((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0)), (0.0, 0.0, 0.0))
    assert not bad.valid and bad.u == (0.0, 0.0, 0.0)
    with pytest.raises(ParameterError, match="gain"):
        _ctl("p")
    with pytest.raises(ParameterError, match="law"):
        _ctl("pid")
    kept = _ctl("p", p_gain=(1.0, 2.0, 3.0)).retuned(disturbance="none")
    assert kept.law == "p" and kept.p_gain == (1.0, 2.0, 3.0)  # a live change keeps the law
