"""The per-sample controller: saturation, anti-windup, bad input, yaw wrap, bumpless start."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.errors import DesignError, ParameterError
from offboard.control.kinematics import body_rates_from_euler_rates, euler_rates_from_body_rates
from offboard.control.model import TorqueModel
from offboard.control.params import load_param_set

from .conftest import ModelPlant

angle = st.floats(min_value=-1.5, max_value=1.5)
rate = st.floats(min_value=-20.0, max_value=20.0)
anything = st.floats(allow_nan=True, allow_infinity=True)


def make(params: str = "paper", limit: float = 24.0, **kw: object) -> AttitudeController:
    p = load_param_set(params)
    d = p.design_at()
    return AttitudeController(d, TorqueModel(p.controller_vehicle, d.ts_s), u_limit=(limit, limit, limit), **kw)  # type: ignore[arg-type]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(angle, angle, angle, rate, rate, rate), min_size=1, max_size=20),
    st.floats(min_value=0.1, max_value=100.0),
    st.sampled_from(["paper", "flyable"]),
)
def test_saturation_is_never_exceeded(samples: list[tuple[float, ...]], limit: float, params: str) -> None:
    ctl = make(params, limit)
    for s in samples:
        out = ctl.step(AttitudeMeasurement(s[:3], s[3:]))  # type: ignore[arg-type]
        assert all(math.isfinite(u) and abs(u) <= limit for u in out.u)
        for a in range(3):
            assert out.saturated[a] == (abs(out.u_demand[a]) > limit)


@settings(max_examples=60, deadline=None)
@given(st.tuples(anything, anything, anything, anything, anything, anything, anything))
def test_non_finite_input_gives_a_zero_command_and_keeps_state(s: tuple[float, ...]) -> None:
    ctl = make()
    good = AttitudeMeasurement((0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    ctl.step(good)
    integ = ctl.precontroller.integrator
    out = ctl.step(AttitudeMeasurement(s[:3], s[3:6], s[6]))  # type: ignore[arg-type]
    assert all(math.isfinite(u) and abs(u) <= 24.0 for u in out.u)
    if not all(math.isfinite(x) for x in s):
        assert not out.valid and out.u == (0.0, 0.0, 0.0)
        assert ctl.precontroller.integrator == integ


def test_integrator_does_not_wind_up_while_saturated() -> None:
    """Paper design at 24 N from −30°: demand ~1e5 N; the integrator holds instead of integrating."""
    # d̂ = 0 here: a frozen measurement would otherwise (rightly) look like a disturbance to the NDO
    ctl = make("paper", 24.0, disturbance="none")
    meas = AttitudeMeasurement((-0.5, -0.5, -0.5), (0.0, 0.0, 0.0))
    held = 0
    for _ in range(200):
        out = ctl.step(meas)
        held += out.saturated[0]
    assert held == 200
    # error e = +0.5 pushes u up, u is at +24: integrating would deepen the saturation
    assert ctl.precontroller.integrator[0] == pytest.approx(0.0)
    # for comparison, the same design without a limit integrates the error: 200 × 0.5
    unl = make("paper", 1e12, disturbance="none")
    for _ in range(200):
        unl.step(meas)
    assert unl.precontroller.integrator[0] == pytest.approx(100.0)
    # integrating resumes as soon as the channel leaves saturation (once the lag state has decayed)
    for _ in range(50):
        ctl.step(AttitudeMeasurement((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    out = ctl.step(AttitudeMeasurement((-1e-7, -1e-7, -1e-7), (0.0, 0.0, 0.0)))
    assert not out.saturated[0]
    assert ctl.precontroller.integrator[0] == pytest.approx(1e-7)


def test_yaw_error_is_taken_the_short_way_round() -> None:
    ctl = make("flyable", 1e9)
    out = ctl.step(AttitudeMeasurement((0.0, 0.0, math.pi - 0.01), (0.0, 0.0, 0.0)), (0.0, 0.0, -math.pi + 0.01))
    assert out.error_rad[2] == pytest.approx(0.02)


def test_bumpless_engage_holds_the_current_attitude() -> None:
    """After engage() with the reference at the current attitude the command is the hold command."""
    p = load_param_set("flyable")
    d = p.design_at()
    model = TorqueModel(p.vehicle, d.ts_s)
    ctl = AttitudeController(d, model)
    plant = ModelPlant(model, (0.2, -0.3, 0.4))
    ctl.engage(plant.measure())
    for _ in range(50):
        out = ctl.step(plant.measure(), (0.2, -0.3, 0.4))
        plant.advance(out.u)
    assert plant.x1 == pytest.approx((0.2, -0.3, 0.4), abs=1e-9)


def test_mismatched_sampling_time_and_bad_limits_are_refused() -> None:
    p = load_param_set("paper")
    d = p.design_at()
    with pytest.raises(DesignError, match="re-discretize"):
        AttitudeController(d, TorqueModel(p.vehicle, 0.004))
    with pytest.raises(ParameterError):
        AttitudeController(d, TorqueModel(p.vehicle, 0.001), u_limit=(0.0, 1.0, 1.0))
    ctl = AttitudeController(d, TorqueModel(p.vehicle, 0.001), disturbance="known")
    with pytest.raises(ParameterError, match="known"):
        ctl.step(AttitudeMeasurement((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))


@given(st.tuples(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), st.floats(-3.1, 3.1)), st.tuples(rate, rate, rate))
def test_eq1_round_trip(euler: tuple[float, float, float], rates: tuple[float, float, float]) -> None:
    body = body_rates_from_euler_rates(euler, rates)
    back = euler_rates_from_body_rates(euler, body)
    assert back == pytest.approx(rates, abs=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.floats(-3.1, 3.1), st.integers(1, 20), st.sampled_from(["rates", "attitude"]))
def test_engaging_with_a_predictor_commands_the_attitude_held(heading: float, delay: int, output: str) -> None:
    """The commands the predictor believes on their way at engage are the ones that hold the vehicle where it is:
    zero rates, or under attitude output the angles themselves — not zeros, which there mean "yaw to north"
    (PX4 SIH, 2026-12-21: the first attitude setpoint 52° off the heading, and a hand-back)."""
    from offboard.service.modes import output_setup

    p = load_param_set(output)
    setup = output_setup(output, p.inner_loop, p.ts_s)
    ctl = AttitudeController(p.design_at(), setup.model, u_limit=setup.u_limit, delay_samples=delay)
    m = AttitudeMeasurement((0.02, -0.01, heading), (0.0, 0.0, 0.0))
    ctl.engage(m)
    held = (0.02, -0.01, heading) if output == "attitude" else (0.0, 0.0, 0.0)
    for _ in range(5):
        u = ctl.step(m, (0.02, -0.01, heading)).u
        assert u == pytest.approx(held, abs=1e-6)
