"""The actuator encoder never puts a non-finite or out-of-range value on the wire."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.service.output import ActuatorOutput, AttitudeOutput, RatesOutput

anything = st.floats(allow_nan=True, allow_infinity=True)


@given(u=st.tuples(anything, anything, anything), e=st.tuples(anything, anything, anything))
def test_controls_are_finite_and_bounded(u: tuple[float, float, float], e: tuple[float, float, float]) -> None:
    c = ActuatorOutput(24.0).controls(u, e)
    assert all(math.isfinite(x) for x in c)
    assert all(-1.0 <= x <= 1.0 for x in c[:3]) and 0.0 <= c[3] <= 1.0


def test_scaling_and_tilt_compensation() -> None:
    out = ActuatorOutput(24.0, hover_thrust=0.5)
    c = out.controls((12.0, -24.0, 48.0), (0.0, 0.0, 0.0))
    assert c == (0.5, -1.0, 1.0, 0.5)
    lean = out.controls((0.0, 0.0, 0.0), (math.radians(30), math.radians(30), 0.0))
    assert lean[3] == pytest.approx(0.5 / math.cos(math.radians(30)) ** 2)
    assert out.controls((0, 0, 0), (math.radians(89), 0.0, 0.0))[3] == 1.0  # capped at 2× hover
    msg = out.message((math.nan, 1.0, 2.0), (0, 0, 0), 5, (1, 1))
    assert msg.group_mlx == 0 and list(msg.controls[:4]) == [0.0, 1 / 24, 2 / 24, 0.5]


def test_bad_configuration_is_refused() -> None:
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            ActuatorOutput(bad)
    with pytest.raises(ValueError):
        ActuatorOutput(24.0, hover_thrust=1.0)


@given(u=st.tuples(anything, anything, anything), e=st.tuples(anything, anything, anything))
def test_rate_setpoints_are_finite_and_clamped(u: tuple[float, float, float], e: tuple[float, float, float]) -> None:
    out = RatesOutput(3.5)
    rates = out.body_rates(u, e)
    assert all(math.isfinite(x) and abs(x) <= 3.5 for x in rates)
    msg = out.message(u, e, 0, (1, 1))
    assert msg.type_mask == 128 and 0.0 <= msg.thrust <= 1.0


def test_rates_are_euler_rates_turned_into_body_rates() -> None:
    out = RatesOutput(3.5)
    assert out.body_rates((0.1, -0.2, 0.3), (0.0, 0.0, 1.0)) == pytest.approx((0.1, -0.2, 0.3))
    # rolled 90°: a yaw (Euler) rate is a pitch rate of the body, eq. (1)
    assert out.body_rates((0.0, 0.0, 0.5), (math.pi / 2, 0.0, 0.0)) == pytest.approx((0.0, 0.5, 0.0), abs=1e-12)


@given(u=st.tuples(anything, anything, anything), e=st.tuples(anything, anything, anything))
def test_attitude_setpoints_are_unit_quaternions_within_the_tilt_limit(
    u: tuple[float, float, float], e: tuple[float, float, float]
) -> None:
    out = AttitudeOutput(math.radians(45))
    r, p, y = out.angles(u)
    assert abs(r) <= math.radians(45) and abs(p) <= math.radians(45) and abs(y) <= math.pi
    msg = out.message(u, e, 0, (1, 1))
    assert msg.type_mask == 7 and math.isclose(sum(c * c for c in msg.q), 1.0, rel_tol=1e-9)
    assert 0.0 <= msg.thrust <= 1.0
