"""identify's NDO ratio (D17): the fastest whose predicted command noise stays within the fit's residual, the
prediction's filter factor checked against the observer itself run on white noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.autodesign import NDO_RATIO_RANGE, NOISE_RATIO, AxisLoop, _noise, ndo_ratio
from offboard.control.ndo import DisturbanceObserver


@settings(max_examples=200, deadline=None)
@given(tau=st.floats(0.005, 2.0), omega=st.floats(0.5, 16.0), residual=st.floats(1e-4, 0.1),
       ts=st.sampled_from([0.004, 0.01, 0.02]))
def test_the_ratio_is_the_fastest_within_the_noise_bound(tau: float, omega: float, residual: float,
                                                         ts: float) -> None:
    loop = AxisLoop("rates", 0.03, tau_s=tau, residual=residual)
    r = ndo_ratio(loop, omega, ts)
    lo, hi = NDO_RATIO_RANGE
    assert lo <= r <= hi
    bound = NOISE_RATIO * residual
    if r > lo:
        assert _noise(loop, r, omega, ts) <= bound * (1 + 1e-9)
    if r < hi:  # two significant figures: one step of the last digit faster is over the bound
        step = 10.0 ** (math.floor(math.log10(r)) - 1)
        assert r == lo or _noise(loop, r + step, omega, ts) > bound


def test_px4_sih_roll_gets_the_ratio_its_bound_allows() -> None:
    """The identified PX4 SIH roll loop (tau 58.6 ms, 100 Hz) at the ladder's -12 rad/s: 0.48, where the old
    grid gave 0.2."""
    loop = AxisLoop("rates", 0.036, 1.0987, tau_s=0.05859, residual=0.0104)
    assert ndo_ratio(loop, 12.0, 0.01) == 0.48


def test_the_noise_prediction_is_what_the_observer_does_to_white_noise() -> None:
    """std(d̂)/σ of the observer (eq. 14) fed white residuals is √(L/(2−L)), the factor the rule uses."""
    rng = np.random.default_rng(1)
    for gain in (0.01, 0.06, 0.3):
        ndo = DisturbanceObserver(gain)
        ndo.record((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
        est = []
        for n in rng.normal(0.0, 1.0, 60000):
            est.append(ndo.update((n, 0.0, 0.0))[0])
            ndo.record((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
        measured = float(np.std(est[2000:]))
        assert abs(measured / math.sqrt(gain / (2.0 - gain)) - 1.0) < 0.05, (gain, measured)


def test_a_slowed_observer_keeps_the_loop_and_is_checked_like_a_rung() -> None:
    """The still-air check's back-off: the same closed loop and model, the NDO ratio × the factor (two figures),
    kept by the same margin checks; below the ratio range it is refused."""
    from dataclasses import replace

    from offboard.control.autodesign import choose_axis, slowed_observer
    from offboard.control.errors import DesignError
    from offboard.control.params import load_param_set

    base = load_param_set("rates_ardupilot").design_spec
    loop = AxisLoop("rates", 0.026, 1.0, tau_s=0.015, residual=0.002)
    c = choose_axis(loop, base, 0.01, ladder=(10.0,))  # ArduCopter's rung
    assert c.ndo_ratio == 9.5  # the noise rule (tau 15 ms, T 10 ms)
    s = slowed_observer(c, loop, base, 0.01, 0.6)
    assert s.bandwidth_rad_s == c.bandwidth_rad_s and s.ndo_ratio == 5.7  # 5.7 = 9.5 x 0.6, two figures
    assert s.design.closed_loop_poles == c.design.closed_loop_poles
    assert s.design.spec.ndo_gain < c.design.spec.ndo_gain  # a slower observer: a smaller L per sample
    assert "slowed" not in c.record()["rule"]  # the file says why the observer is what it is
    assert "-95 rad/s flew worse than none in still air" in s.record()["rule"]
    assert s.record()["ndo_pole_rad_s"] == -57.0
    twice = slowed_observer(s, loop, base, 0.01, 0.6)
    assert "-95, -57 rad/s flew worse" in twice.record()["rule"]
    floor = replace(s, ndo_ratio=0.03)
    with pytest.raises(DesignError, match="cannot be slowed"):  # 0.018 is below the range's 0.02
        slowed_observer(floor, loop, base, 0.01, 0.6)
    assert NDO_RATIO_RANGE[0] == 0.02


@pytest.mark.long
@pytest.mark.offline
def test_the_base_sets_cap_bounds_the_ratio_and_the_file_says_so() -> None:
    """ArduCopter SITL's roll loop at 250 Hz (tau 15 ms + 24 ms): the noise rule gives NDO above x1 on the
    -16 rad/s rung (x1.7 with the residual flown); on the base rates_ardupilot_250hz ([identify] ndo_ratio_max
    = 1.375, D20/D21) identify takes x1.375: -22 rad/s, checked with the base's notch on d̂."""
    from offboard.control.autodesign import choose_axis
    from offboard.control.params import load_param_set

    base = load_param_set("rates_ardupilot_250hz")
    assert base.ndo_ratio_max == 1.375 and base.design_spec.ndo_notch_hz == 21.0
    loop = AxisLoop("rates", 0.024, 1.017, tau_s=0.0153, residual=0.004)
    free = choose_axis(loop, base.design_spec, 0.004, ladder=(16.0,))
    capped = choose_axis(loop, base.design_spec, 0.004, ladder=(16.0,), ratio_max=base.ndo_ratio_max)
    assert free.ndo_ratio > 1.0 and "capped" not in free.record()["rule"]  # the noise rule's (1.7 in flight)
    assert capped.ndo_ratio == 1.375 and capped.record()["ndo_pole_rad_s"] == -22.0
    assert "capped at x1.375 its loop by the base set" in capped.record()["rule"]
    above = choose_axis(loop, base.design_spec, 0.004, ladder=(16.0,), ratio_max=5.0)
    assert above.ndo_ratio == free.ndo_ratio and above.capped_at is None  # a cap above the rule's ratio does not bind
    assert NDO_RATIO_RANGE == (0.02, 10.0)  # the range params.py checks [identify] ndo_ratio_max against
