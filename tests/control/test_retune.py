"""A retune mid-flight (`AttitudeController.retuned`): the command does not jump, whatever changed, and
the new design then regulates with the new dynamics; a fresh controller engaged instead does jump."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.design import DesignSpec, design_controller
from offboard.control.errors import DesignError
from offboard.control.model import RateLoopModel

TS = 0.01


def controller(model_pole: float, cl_pole: float, ndo_pole: float, tau: float, **kw: object) -> AttitudeController:
    spec = DesignSpec.from_poles(ts_s=TS, model_poles_rad_s=[model_pole, model_pole],
                                 closed_loop_poles_rad_s=[cl_pole, cl_pole * 1.1], ndo_pole_rad_s=ndo_pole)
    return AttitudeController(design_controller(spec), RateLoopModel(tau, TS), **kw)  # type: ignore[arg-type]


class RateLoop:
    """A first-order rate loop (τ_true, 1 ms integration) with a constant acceleration disturbance."""

    def __init__(self, tau: float) -> None:
        self.tau, self.ang, self.rate = tau, [0.3, -0.2, 0.1], [0.0, 0.0, 0.0]

    def meas(self) -> AttitudeMeasurement:
        return AttitudeMeasurement(tuple(self.ang), tuple(self.rate))  # type: ignore[arg-type]

    def advance(self, u: tuple[float, float, float]) -> None:
        for _ in range(10):
            for a in range(3):
                self.rate[a] += 0.001 * ((u[a] - self.rate[a]) / self.tau + 0.5)
                self.ang[a] += 0.001 * self.rate[a]


poles = st.floats(-12.0, -3.0)


@settings(max_examples=60, deadline=None)
@given(m_a=poles, c_a=st.floats(-4.0, -1.0), n_a=st.floats(-40.0, -5.0), t_a=st.floats(0.03, 0.1),
       m_b=poles, c_b=st.floats(-4.0, -1.0), n_b=st.floats(-40.0, -5.0), t_b=st.floats(0.03, 0.1),
       steps=st.integers(5, 150))
def test_the_command_is_continuous_across_any_retune(
    m_a: float, c_a: float, n_a: float, t_a: float, m_b: float, c_b: float, n_b: float, t_b: float, steps: int
) -> None:
    plant = RateLoop(0.05)
    ctl = controller(m_a, c_a, n_a, t_a)
    ctl.engage(plant.meas())
    u = (0.0, 0.0, 0.0)
    for _ in range(steps):
        u = ctl.step(plant.meas()).u
        plant.advance(u)
    spec_b = controller(m_b, c_b, n_b, t_b)
    new = ctl.retuned(spec_b.design, RateLoopModel(t_b, TS))
    u_next = new.step(plant.meas()).u
    for a in range(3):
        assert u_next[a] == pytest.approx(u[a], abs=1e-9 + 1e-9 * abs(u[a])), (a, u_next, u)


def test_after_a_retune_the_new_design_regulates_and_a_fresh_start_would_have_jumped() -> None:
    plant = RateLoop(0.05)
    ctl = controller(-8.0, -2.0, -20.0, 0.05)
    ctl.engage(plant.meas())
    for _ in range(200):
        plant.advance(ctl.step(plant.meas()).u)
    u_before = ctl.step(plant.meas()).u
    plant.advance(u_before)
    faster = controller(-8.0, -4.0, -30.0, 0.05)
    fresh = controller(-8.0, -4.0, -30.0, 0.05)
    fresh.engage(plant.meas())
    jump = max(abs(a - b) for a, b in zip(fresh.step(plant.meas()).u, u_before, strict=True))
    assert jump > 0.02  # rad/s (the 0.5 rad/s² push needs 0.025 rad/s): the integrator and d̂ start over
    new = ctl.retuned(faster.design)  # closed loop and NDO gain both change
    assert new.step(plant.meas()).u == pytest.approx(u_before, abs=1e-9)
    for _ in range(600):
        plant.advance(new.step(plant.meas()).u)
    assert max(abs(x) for x in plant.ang) < math.radians(0.05)  # offset-free against the 0.5 rad/s² push


def test_the_estimate_carries_over_and_the_delay_line_is_kept() -> None:
    plant = RateLoop(0.05)
    ctl = controller(-8.0, -2.0, -20.0, 0.05, delay_samples=3)
    ctl.engage(plant.meas())
    for _ in range(300):
        plant.advance(ctl.step(plant.meas()).u)
    d_before = ctl.observer.estimate
    assert abs(d_before[0]) > 0
    shorter = ctl.retuned(delay_samples=1)
    assert shorter.observer.estimate == d_before and shorter.delay_samples == (1, 1, 1)
    longer = ctl.retuned(delay_samples=5)
    assert longer.delay_samples == (5, 5, 5)
    with pytest.raises(DesignError, match="sampling time"):
        spec = DesignSpec.from_poles(ts_s=0.004, model_poles_rad_s=[-8, -8], closed_loop_poles_rad_s=[-2, -2],
                                     ndo_pole_rad_s=-20.0)
        ctl.retuned(design_controller(spec), RateLoopModel(0.05, 0.004))


@settings(max_examples=30, deadline=None)
@given(steps=st.integers(50, 300), back=st.integers(1, 100))
def test_switching_the_observer_off_and_on_in_flight_is_bumpless(steps: int, back: int) -> None:
    """NDO_ON 1 → 0 → 1 against a steady 0.5 rad/s² push: at each switch the next command continues from the
    last (the integrator takes over the estimate's share, then hands it back), and the attitude stays within
    0.5° of the same flight without the switches."""
    flights = []
    for switch in (False, True):
        plant = RateLoop(0.05)
        ctl = controller(-8.0, -4.0, -20.0, 0.05)
        ctl.engage(plant.meas())
        for _ in range(steps):
            plant.advance(ctl.step(plant.meas()).u)
        for source, n in (("none", back), ("ndo", 50)):
            if switch:
                u_last = ctl._last_u
                assert u_last is not None
                ctl = ctl.retuned(disturbance=source)  # type: ignore[arg-type]
                u = ctl.step(plant.meas()).u
                for a in range(3):
                    assert u[a] == pytest.approx(u_last[a], abs=1e-9)
                plant.advance(u)
            else:
                plant.advance(ctl.step(plant.meas()).u)
            for _ in range(n):
                plant.advance(ctl.step(plant.meas()).u)
        flights.append(list(plant.ang))
    assert max(abs(x - y) for x, y in zip(*flights, strict=True)) < math.radians(0.5)


def test_switching_the_rate_bias_learning_off_and_on_in_flight_is_bumpless() -> None:
    """ATT_BIAS_ON 1 → 0 → 1 with the attitude filter on and the reported rate biased by 0.01 rad/s: the
    command continues across each switch; off drops the learnt bias, on learns it again from none."""
    plant = RateLoop(0.05)
    bias = 0.01

    def meas() -> AttitudeMeasurement:
        m = plant.meas()
        r = m.euler_rate_rad_s
        return AttitudeMeasurement(m.euler_rad, (r[0] + bias, r[1] + bias, r[2] + bias))

    ctl = controller(-8.0, -3.0, -20.0, 0.05, attitude_filter_s=0.5)
    ctl.engage(meas())
    u = (0.0, 0.0, 0.0)
    for _ in range(3000):
        u = ctl.step(meas()).u
        plant.advance(u)
    assert ctl.attitude_filter.rate_bias[0] > 0.5 * bias
    for on in (False, True):
        ctl = ctl.retuned(attitude_bias=on)
        assert ctl.attitude_filter.learns_bias is on and ctl.attitude_filter.rate_bias == (0.0, 0.0, 0.0)
        u_next = ctl.step(meas()).u
        assert u_next == pytest.approx(u, abs=1e-9)
        for _ in range(500):
            u = ctl.step(meas()).u
            plant.advance(u)
    assert ctl.attitude_filter.rate_bias[0] > 0.0


def test_switching_what_the_observer_compares_in_flight_is_bumpless() -> None:
    """NDO_BY_RATE 0 → 1 → 0 (D22) with the attitude filter on, under the plant's torque and an angle the rate does not
    quite agree with: the command continues across each switch, and the estimate carries on from where it was."""
    plant = RateLoop(0.05)

    def meas(k: int) -> AttitudeMeasurement:
        m = plant.meas()
        wobble = 1e-3 * math.sin(0.05 * k)  # the estimator's angle off the rate's, slowly
        return AttitudeMeasurement((m.euler_rad[0] + wobble, m.euler_rad[1], m.euler_rad[2]), m.euler_rate_rad_s)

    ctl = controller(-8.0, -3.0, -20.0, 0.05, attitude_filter_s=0.5)
    ctl.engage(meas(0))
    u = (0.0, 0.0, 0.0)
    k = 0
    for residual in ("angle", "rate", "angle"):
        if residual != ctl.ndo_residual:
            d_before = ctl.observer.estimate
            ctl = ctl.retuned(ndo_residual=residual)
            assert ctl.ndo_residual == residual and ctl.observer.estimate == d_before
            assert ctl.step(meas(k)).u == pytest.approx(u, abs=1e-9)
        for _ in range(1500):
            k += 1
            u = ctl.step(meas(k)).u
            plant.advance(u)
        d = [e / TS**2 for e in ctl.observer.estimate]  # the plant's 0.5 rad/s²
        assert d[1:] == pytest.approx([0.5, 0.5], rel=0.02)  # the axes whose angle agrees with their rate: either way
        if residual == "rate":
            assert d[0] == pytest.approx(0.5, rel=0.02)  # and roll too, its angle's wobble unseen (0.33-0.43 with it)
