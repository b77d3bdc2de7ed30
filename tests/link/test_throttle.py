"""The refusal throttle: a burst answered in full, then a steady rate, what was held back counted."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.link.throttle import Throttle


def test_a_burst_then_the_rate() -> None:
    th = Throttle(per_s=2.0, burst=3)
    assert [th.allow(0.0) for _ in range(5)] == [True, True, True, False, False]
    assert th.take_suppressed() == 2 and th.take_suppressed() == 0
    assert th.allow(0.4) is False  # 0.8 of a token
    assert th.allow(0.5) is True  # one token after 0.5 s at 2/s
    assert th.allow(10.0) and th.allow(10.0) and th.allow(10.0) and not th.allow(10.0)  # refilled to the burst


@given(st.lists(st.floats(0.0, 0.5), min_size=1, max_size=400))
def test_never_more_than_burst_plus_rate_times_time(gaps: list[float]) -> None:
    th = Throttle(per_s=5.0, burst=10)
    t, allowed = 0.0, 0
    for g in gaps:
        t += g
        allowed += th.allow(t)
    assert allowed <= 10 + 5.0 * t + 1e-9
    assert allowed + th.suppressed == len(gaps)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError):
        Throttle(per_s=0)
