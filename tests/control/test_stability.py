"""Jury criterion, the quadratic formula and pole mapping against numpy's roots."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from offboard.control.stability import jury_stable, map_pole, pole_to_s, quadratic_roots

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


wide = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_subnormal=False)


@given(wide, wide, wide)
def test_quadratic_roots_agree_with_numpy(a: float, b: float, c: float) -> None:
    assume(abs(a) > 1e-6)
    ours = quadratic_roots(a, b, c)
    scale = max(abs(z) for z in np.roots([a, b, c])) or 1.0
    disc = b * b - 4 * a * c
    # a (near-)double root is known only to √ε of its size, by any method: there Vieta's relations are the test
    tol = 1e-9 if abs(disc) > 1e-6 * max(b * b, abs(4 * a * c)) else 1e-6
    theirs = sorted(np.roots([a, b, c]), key=lambda z: (round(z.real / scale, 6), z.imag))
    mine = sorted(ours, key=lambda z: (round(z.real / scale, 6), z.imag))
    if tol == 1e-9:
        for x, y in zip(mine, theirs, strict=True):
            assert abs(x - y) <= tol * scale + 1e-300
    assert abs((ours[0] + ours[1]) - (-b / a)) <= 1e-9 * max(scale, abs(b / a)) + 1e-300
    assert abs(ours[0] * ours[1] - c / a) <= 1e-9 * max(scale * scale, abs(c / a)) + 1e-300


def test_quadratic_roots_cases() -> None:
    assert quadratic_roots(1.0, -2.0, 1.0) == (1 + 0j, 1 + 0j)  # a double root exactly (numpy splits it by ~1e-8)
    assert quadratic_roots(1.0, 0.0, 0.0) == (0j, 0j)
    assert quadratic_roots(1.0, 0.0, 1.0) == (1j, -1j)
    r = quadratic_roots(1.0, -1e8, 1.0)  # roots 1e8 and 1e-8: no cancellation in the small one
    assert sorted(abs(z) for z in r) == pytest.approx([1e-8, 1e8], rel=1e-12)
    tiny = sorted(z.real for z in quadratic_roots(1.0, 3e-167, 0.0))  # b² underflows: numpy's answer
    assert tiny == pytest.approx([-3e-167, 0.0], abs=1e-180)
    with pytest.raises(ValueError, match="not a quadratic"):
        quadratic_roots(0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        quadratic_roots(1.0, math.nan, 1.0)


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
