"""Quaternion/Euler conventions (ZYX, w-first) the whole link layer relies on."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.link.frames import euler_from_quat, quat_from_euler, quat_is_unit, quat_mul, quat_normalized

angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
pitch = st.floats(-math.pi / 2 + 1e-2, math.pi / 2 - 1e-2)


@given(r=angle, p=pitch, y=angle)
def test_euler_round_trip(r: float, p: float, y: float) -> None:
    q = quat_from_euler(r, p, y)
    assert quat_is_unit(q, 1e-12)
    r2, p2, y2 = euler_from_quat(q)
    assert r2 == pytest.approx(r, abs=1e-9) and p2 == pytest.approx(p, abs=1e-9) and y2 == pytest.approx(y, abs=1e-9)


@given(y1=angle, y2=angle)
def test_yaw_rotations_compose(y1: float, y2: float) -> None:
    q = quat_mul(quat_from_euler(0, 0, y1), quat_from_euler(0, 0, y2))
    assert math.remainder(euler_from_quat(q)[2] - (y1 + y2), 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_normalize_refuses_zero_and_nan() -> None:
    for bad in [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)]:
        with pytest.raises(ValueError):
            quat_normalized(bad)
    assert not quat_is_unit((math.inf, 0, 0, 0))
