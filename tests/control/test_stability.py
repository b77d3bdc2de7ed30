"""Jury criterion and pole mapping against numpy's roots."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from offboard.control.stability import jury_stable, map_pole, pole_to_s

coeff = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)


@given(st.lists(coeff, min_size=2, max_size=6))
def test_jury_agrees_with_roots(c: list[float]) -> None:
    assume(abs(c[0]) > 1e-3)
    radius = float(np.max(np.abs(np.roots(c))))
    assume(abs(radius - 1.0) > 1e-6)  # on the circle, rounding decides
    assert jury_stable(c) == (radius < 1.0)


@given(st.lists(coeff, min_size=3, max_size=4), st.floats(min_value=0.01, max_value=0.5))
def test_jury_margin_is_a_radius(c: list[float], margin: float) -> None:
    assume(abs(c[0]) > 1e-3)
    radius = float(np.max(np.abs(np.roots(c))))
    assume(abs(radius - (1.0 - margin)) > 1e-6)
    assert jury_stable(c, margin=margin) == (radius < 1.0 - margin)


def test_paper_polynomials() -> None:
    assert jury_stable([1.0, -0.9, -0.02])  # D_C of Sec. VI
    assert jury_stable([1.0, -0.99, 0.0098])  # the linear model
    assert not jury_stable([1.0, -0.9, -0.1])  # the pre-controller's denominator (z - 1)(z + 0.1)
    assert not jury_stable([1.0, float("nan"), 0.0])


@given(
    st.floats(min_value=0.05, max_value=0.999),
    st.floats(min_value=-2.5, max_value=2.5),
    st.sampled_from([0.25, 0.5, 2.0, 4.0, 10.0]),
)
def test_map_pole_keeps_continuous_location(r: float, theta: float, ratio: float) -> None:
    z = cmath.rect(r, theta)
    assume(abs(theta * ratio) < math.pi * 0.999)
    ts = 0.001
    z2 = map_pole(z, ts, ts * ratio)
    assert pole_to_s(z2, ts * ratio) == pytest.approx(pole_to_s(z, ts), rel=1e-9, abs=1e-9)


def test_negative_real_pole_stays_on_the_negative_axis() -> None:
    z2 = map_pole(complex(-0.1), 0.001, 0.004)
    assert z2.imag == 0.0
    assert z2.real == pytest.approx(-(0.1**4))


def test_pole_above_new_nyquist_is_refused() -> None:
    with pytest.raises(ValueError, match="Nyquist"):
        map_pole(cmath.rect(0.9, 2.0), 0.001, 0.002)
