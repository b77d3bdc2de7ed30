"""The emulated rate loop acts on body rates, as a real one does, though the plant is written in Euler angles."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.control.kinematics import body_rate_coupling, body_rates_from_euler_rates
from sim_bridge.inner_loops import Gains, InnerLoops

angle = st.floats(-1.2, 1.2)
rate = st.floats(-2.0, 2.0)


@given(e=st.tuples(angle, angle, angle), r=st.tuples(rate, rate, rate), sp=st.tuples(rate, rate, rate))
def test_moments_produce_the_demanded_body_acceleration(
    e: tuple[float, float, float], r: tuple[float, float, float], sp: tuple[float, float, float]
) -> None:
    gains = Gains(rate_p=20.0, rate_i=0.0, u_max=1e9)
    inertia, arm = (1.25, 1.25, 2.2), (0.2, 0.2, 1.0)
    u = InnerLoops().rates_to_moments(sp, e, r, 0.001, gains, inertia, arm)
    euler_accel = tuple(u[a] * arm[a] / inertia[a] for a in range(3))
    # ω̇ = T Ξ̈ + Ṫ Ξ̇ must be the PID's demand P (ω_sp − ω)
    t_xi = body_rates_from_euler_rates(e, euler_accel)  # type: ignore[arg-type]
    tdot = body_rate_coupling(e, r)
    omega = body_rates_from_euler_rates(e, r)
    for a in range(3):
        assert t_xi[a] + tdot[a] == pytest.approx(20.0 * (sp[a] - omega[a]), abs=1e-6, rel=1e-9)


def test_tdot_is_the_derivative_of_eq1() -> None:
    e, r = (0.3, -0.4, 0.2), (0.5, -0.7, 0.9)
    h = 1e-7
    e2 = tuple(e[i] + h * r[i] for i in range(3))
    w1 = body_rates_from_euler_rates(e, r)
    w2 = body_rates_from_euler_rates(e2, r)  # type: ignore[arg-type]
    numeric = [(w2[i] - w1[i]) / h for i in range(3)]
    assert numeric == pytest.approx(list(body_rate_coupling(e, r)), abs=1e-5)

