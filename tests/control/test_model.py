"""The rate-loop model (rates output mode): exact on the system it describes, and the law closes on it."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.design import DesignSpec, design_controller
from offboard.control.errors import ParameterError
from offboard.control.model import AttitudeLoopModel, RateLoopModel

finite = st.floats(-3.0, 3.0)


@given(x=finite, rate=finite, u=finite, tau=st.floats(0.02, 0.5))
def test_predicts_the_discretized_first_order_rate_loop_exactly(x: float, rate: float, u: float, tau: float) -> None:
    """Ξ̇(k+1) = Ξ̇(k) + T (u − Ξ̇(k))/τ, Ξ(k+2) = Ξ(k+1) + T Ξ̇(k+1), with x2 = Ξ(k) + T Ξ̇(k) (eq. 12)."""
    ts = 0.01
    m = RateLoopModel(tau, ts)
    x1 = x
    x2 = x + ts * rate
    rate_next = rate + ts * (u - rate) / tau
    x3 = x2 + ts * rate_next
    pred = m.f((x1, x1, x1), (x2, x2, x2), 0.0)[0] + m.g[0] * u
    assert pred == pytest.approx(x3, abs=1e-12)


def test_the_law_levels_a_first_order_rate_loop() -> None:
    ts, tau = 0.01, 0.05
    spec = DesignSpec.from_poles(ts_s=ts, model_poles_rad_s=[-6, -6], closed_loop_poles_rad_s=[-2, -2],
                                 ndo_pole_rad_s=-20.0)
    c = AttitudeController(design_controller(spec), RateLoopModel(tau, ts), u_limit=(3.5, 3.5, 3.5))
    ang, rate = [math.radians(-30)] * 3, [0.0] * 3
    c.engage(AttitudeMeasurement(tuple(ang), tuple(rate)))  # type: ignore[arg-type]
    for _ in range(800):  # 8 s; the rate loop (continuous, 1 ms) lags behind the setpoint like a real one
        u = c.step(AttitudeMeasurement(tuple(ang), tuple(rate))).u  # type: ignore[arg-type]
        for _ in range(10):
            for a in range(3):
                rate[a] += 0.001 * (u[a] - rate[a]) / tau
                ang[a] += 0.001 * rate[a]
    assert max(abs(math.degrees(a)) for a in ang) < 0.05


def test_bad_time_constants_are_refused() -> None:
    for bad in (0.0, -0.1, math.inf, (0.05, 0.05)):
        with pytest.raises(ParameterError):
            RateLoopModel(bad, 0.01)  # type: ignore[arg-type]
    with pytest.raises(ParameterError):
        RateLoopModel(0.05, 0.0)


@given(x=finite, rate=finite, u=finite, wn=st.floats(2.0, 30.0), zeta=st.floats(0.3, 1.5))
def test_attitude_model_predicts_its_discretized_second_order_loop(
    x: float, rate: float, u: float, wn: float, zeta: float
) -> None:
    ts = 0.01
    m = AttitudeLoopModel(wn, zeta, ts)
    x2 = x + ts * rate
    rate_next = rate + ts * (wn * wn * (u - x) - 2 * zeta * wn * rate)
    x3 = x2 + ts * rate_next
    pred = m.f((x, x, x), (x2, x2, x2), 0.0)[1] + m.g[1] * u
    assert pred == pytest.approx(x3, abs=1e-12)


def test_attitude_model_refuses_bad_loops() -> None:
    for wn, zeta in ((0.0, 1.0), (10.0, 0.0), (math.inf, 1.0)):
        with pytest.raises(ParameterError):
            AttitudeLoopModel(wn, zeta, 0.01)


def test_the_attitude_loop_model_takes_one_pair_per_axis() -> None:
    """PX4 tunes yaw apart: per-axis ω_n, ζ give per-axis coefficients, equal to three one-axis models."""
    from offboard.control.params import InnerLoopConfig

    per_axis = AttitudeLoopModel((11.0, 10.0, 6.0), (0.9, 0.8, 1.1), 0.01)
    for axis, (wn, z) in enumerate(((11.0, 0.9), (10.0, 0.8), (6.0, 1.1))):
        one = AttitudeLoopModel(wn, z, 0.01)
        assert per_axis.g[axis] == pytest.approx(one.g[axis])
        x1, x2 = (0.1, -0.2, 0.3), (0.12, -0.21, 0.33)
        assert per_axis.f(x1, x2, 0.0)[axis] == pytest.approx(one.f(x1, x2, 0.0)[axis])
    cfg = InnerLoopConfig.from_mapping({"omega_n_rad_s": [11.0, 10.0, 6.0], "zeta": 0.9})
    assert cfg.omega_n_rad_s == (11.0, 10.0, 6.0) and cfg.zeta == (0.9, 0.9, 0.9)
    gains = InnerLoopConfig.from_mapping({"tau_s": [0.05, 0.05, 0.1], "att_gain": [6.0, 6.0, 3.0]})
    assert gains.omega_n_rad_s[2] == pytest.approx((3.0 / 0.1) ** 0.5)
    with pytest.raises(ParameterError, match="one value or three"):
        InnerLoopConfig.from_mapping({"omega_n_rad_s": [11.0, 10.0]})
