"""The nonlinear plant (eqs. 2–7), mixing, and disturbance profiles."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.control.errors import ParameterError
from offboard.control.vehicle import VehicleParams
from sim_bridge.disturbance import constant_profile, eq30, file_profile, paper_profile
from sim_bridge.dynamics import QuadrotorPlant, rotor_forces

force = st.floats(min_value=0.0, max_value=50.0)


@given(force, force, force, force)
def test_rotor_forces_invert_the_mixing(f1: float, f2: float, f3: float, f4: float) -> None:
    c = 2.0 / 5.0
    u = (f1 + f2 + f3 + f4, f4 - f2, f3 - f1, c * (f2 + f4 - f1 - f3))
    assert rotor_forces(*u, c) == pytest.approx((f1, f2, f3, f4), abs=1e-9)


def test_hover_is_an_equilibrium_and_moments_turn_the_right_axis() -> None:
    v = VehicleParams()
    plant = QuadrotorPlant(v)
    for _ in range(100):
        plant.advance(0.001, v.m_kg * v.g_m_s2, (0.0, 0.0, 0.0))
    assert plant.state == pytest.approx([0.0] * 12, abs=1e-12)
    plant.advance(0.001, v.m_kg * v.g_m_s2, (1.0, 0.0, 0.0))
    # eq. (5): φ̈ = l·u2/I_x at rest → φ̇ = 0.2/1.25 · 1 ms
    assert plant.state[9] == pytest.approx(0.2 / 1.25 * 0.001, rel=1e-3)
    assert abs(plant.state[10]) < 1e-3 * plant.state[9]  # only the small gyroscopic coupling (eq. 6)
    plant2 = QuadrotorPlant(v)
    plant2.advance(0.001, v.m_kg * v.g_m_s2, (0.0, 0.0, 1.0))
    assert plant2.state[11] == pytest.approx(1.0 / 2.2 * 0.001, rel=1e-3)  # eq. (7) with u4 (erratum E2)


def test_actuator_saturates_and_nan_does_nothing() -> None:
    plant = QuadrotorPlant(VehicleParams(), u_limit=(24.0, 24.0, 24.0))
    (u, sat) = plant.saturate((100.0, -100.0, math.nan))
    assert u == (24.0, -24.0, 0.0)
    assert sat == (True, True, True)


def test_torque_disturbance_enters_as_d_over_inertia() -> None:
    v = VehicleParams()
    plant = QuadrotorPlant(v, disturbance=constant_profile(10.0), disturbance_unit="torque")
    assert plant.disturbance_accel(6.0) == pytest.approx((10 / 1.25, 10 / 1.25, 10 / 2.2))
    plant.set_disturbance(constant_profile(10.0), "channel")
    assert plant.disturbance_accel(6.0) == pytest.approx((10 * 0.2 / 1.25, 10 * 0.2 / 1.25, 10 / 2.2))
    plant.set_disturbance(constant_profile(10.0), "acceleration")
    assert plant.disturbance_accel(6.0) == pytest.approx((10.0, 10.0, 10.0))


def test_paper_schedule() -> None:
    p = paper_profile()
    assert p(4.999) == (0.0, 0.0, 0.0)
    assert p(5.0) == (10.0, 10.0, 10.0)
    assert p(7.999) == (10.0, 10.0, 10.0)
    assert p(8.0)[0] == pytest.approx(eq30(8.0))
    assert eq30(8.0) == pytest.approx(17.6085, abs=1e-3)  # the jump at 8 s the metrics account for


def test_file_profile_interpolates_and_reports_bad_lines(tmp_path: Path) -> None:
    f = tmp_path / "d.csv"
    f.write_text("t_s,roll,pitch,yaw\n0,0,0,0\n1,2,4,-2\n")
    prof = file_profile(f)
    assert prof(0.5) == pytest.approx((1.0, 2.0, -1.0))
    assert prof(5.0) == (2.0, 4.0, -2.0)
    f.write_text("0,0,0,0\n1,2,x,-2\n")
    with pytest.raises(ParameterError, match="line 2"):
        file_profile(f)
    f.write_text("0,0,0,0\n0,1,1,1\n")
    with pytest.raises(ParameterError, match="increase"):
        file_profile(f)
    with pytest.raises(ParameterError, match="cannot read"):
        file_profile(tmp_path / "missing.csv")
