"""The notch on the d̂ the law uses (D21, offboard.control.notch), against scipy: its coefficients are
scipy.signal.iirnotch's, its output lfilter's, its rest state lfilter_zi's; in the controller it leaves a constant
disturbance's rejection as it was and takes a disturbance at its frequency out of the command."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.design import DesignSpec, design_controller
from offboard.control.errors import DesignError
from offboard.control.model import RateLoopModel
from offboard.control.notch import NotchFilter, notch_coefficients


@settings(max_examples=60, deadline=None)
@given(fs=st.sampled_from([50.0, 100.0, 250.0, 1000.0]), frac=st.floats(0.02, 0.45), q=st.floats(0.5, 20.0))
def test_the_coefficients_are_scipys_iirnotch(fs: float, frac: float, q: float) -> None:
    f0 = frac * fs
    b, a = notch_coefficients(f0, f0 / q, 1.0 / fs)
    sb, sa = signal.iirnotch(f0, q, fs)
    assert b == pytest.approx(sb, rel=1e-9, abs=1e-12)
    assert a == pytest.approx(sa, rel=1e-9, abs=1e-12)


def test_three_axes_filter_as_lfilter_does_and_an_axis_without_passes_through() -> None:
    rng = np.random.default_rng(7)
    x = rng.normal(size=(500, 3))
    f = NotchFilter(((16.8, 8.0), (0.0, 0.0), (5.0, 2.0)), 0.004)
    y = np.array([f.update((float(r[0]), float(r[1]), float(r[2]))) for r in x])
    assert y[:, 0] == pytest.approx(signal.lfilter(*signal.iirnotch(16.8, 16.8 / 8.0, 250.0), x[:, 0]), abs=1e-12)
    assert y[:, 1] == pytest.approx(x[:, 1], abs=0.0)
    assert y[:, 2] == pytest.approx(signal.lfilter(*signal.iirnotch(5.0, 2.5, 250.0), x[:, 2]), abs=1e-12)
    tone = np.sin(2 * math.pi * 16.8 * 0.004 * np.arange(2000))
    g = NotchFilter(((16.8, 8.0), (16.8, 8.0), (16.8, 8.0)), 0.004)
    out = np.array([g.update((float(v), 0.0, 0.0))[0] for v in tone])
    assert np.abs(out[-250:]).max() < 0.01  # the tone at f0 is gone once the filter has settled


def test_settle_starts_at_rest_on_a_value_as_lfilter_zi_does() -> None:
    f = NotchFilter(((16.8, 8.0), (16.8, 8.0), (0.0, 0.0)), 0.004)
    f.settle((2.5, -1.0, 3.0))
    b, a = signal.iirnotch(16.8, 2.1, 250.0)
    ref, _ = signal.lfilter(b, a, np.full(20, 2.5), zi=signal.lfilter_zi(b, a) * 2.5)
    out = [f.update((2.5, -1.0, 3.0)) for _ in range(20)]
    assert [o[0] for o in out] == pytest.approx(ref, abs=1e-12)
    assert all(o == pytest.approx((2.5, -1.0, 3.0), abs=1e-12) for o in out)


@pytest.mark.parametrize(("f0", "bw", "match"), [(130.0, 8.0, "below the Nyquist"), (-1.0, 8.0, "above 0"),
                                                 (16.8, 0.0, "bandwidth"), (16.8, 40.0, "at most twice"),
                                                 (math.nan, 8.0, "above 0")])
def test_a_notch_outside_its_range_is_refused_by_the_design(f0: float, bw: float, match: str) -> None:
    with pytest.raises(DesignError, match=match):
        DesignSpec.from_poles(ts_s=0.004, model_poles_rad_s=[-32.0, -32.0], closed_loop_poles_rad_s=[-16.0, -16.0],
                              ndo_pole_rad_s=-16.0, ndo_notch_hz=f0, ndo_notch_bw_hz=bw)


def _fly(notch_hz: float, disturbance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The controller on its own first-order rate-loop model at 250 Hz with an angular acceleration added:
    (roll angle, roll command) per sample."""
    spec = DesignSpec.from_poles(ts_s=0.004, model_poles_rad_s=[-32.0, -32.0], closed_loop_poles_rad_s=[-16.0, -16.0],
                                 ndo_pole_rad_s=-27.0, ndo_notch_hz=notch_hz, ndo_notch_bw_hz=8.0 if notch_hz else 0.0)
    model = RateLoopModel(ts_s=0.004, tau_s=(0.016, 0.016, 0.2))
    ctl = AttitudeController(design_controller(spec), model)
    ts, tau = 0.004, 0.016
    phi, w = 0.0, 0.0
    angles, cmds = [], []
    for d in disturbance:
        out = ctl.step(AttitudeMeasurement((phi, 0.0, 0.0), (w, 0.0, 0.0)))
        w += ts * ((out.u[0] - w) / tau + d)
        phi += ts * w
        angles.append(phi)
        cmds.append(out.u[0])
    return np.array(angles), np.array(cmds)


def test_in_the_loop_a_constant_disturbance_is_rejected_as_without_and_a_tone_at_f0_leaves_the_command() -> None:
    n = 3000
    step = np.full(n, 3.0)  # rad/s²
    a0, _ = _fly(0.0, step)
    a1, _ = _fly(16.8, step)
    assert abs(a0[-1]) < 1e-4 and abs(a1[-1]) < 1e-4  # offset-free either way (unity gain at 0 Hz)
    assert np.abs(a1).max() == pytest.approx(np.abs(a0).max(), rel=0.15)
    tone = 3.0 * np.sin(2 * math.pi * 16.8 * 0.004 * np.arange(n))
    _, c0 = _fly(0.0, tone)
    _, c1 = _fly(16.8, tone)
    def amp(c: np.ndarray) -> float:
        return float(np.std(c[-1000:]))
    assert amp(c1) < 0.5 * amp(c0), (amp(c0), amp(c1))  # the observer's answer to a 16.8 Hz "disturbance" is cut


def test_switched_off_and_on_again_the_notch_continues_from_the_current_estimate() -> None:
    """NDO_ON 0 then 1 (a retune each, as the service does): the notch keeps filtering the estimate while the law
    does not use it, so when it is used again it starts from the estimate as it is now, not from where it was when
    switched off (here the disturbance has reversed meanwhile)."""
    spec = DesignSpec.from_poles(ts_s=0.004, model_poles_rad_s=[-32.0, -32.0], closed_loop_poles_rad_s=[-16.0, -16.0],
                                 ndo_pole_rad_s=-22.0, ndo_notch_hz=18.0, ndo_notch_bw_hz=10.0)
    model = RateLoopModel(ts_s=0.004, tau_s=(0.016, 0.016, 0.2))
    ctl = AttitudeController(design_controller(spec), model)
    phi, w, ts, tau = 0.0, 0.0, 0.004, 0.016

    def fly(c: AttitudeController, d: float, n: int) -> None:
        nonlocal phi, w
        for _ in range(n):
            out = c.step(AttitudeMeasurement((phi, 0.0, 0.0), (w, 0.0, 0.0)))
            w += ts * ((out.u[0] - w) / tau + d)
            phi += ts * w

    fly(ctl, 3.0, 1500)
    off = ctl.retuned(disturbance="none")
    fly(off, -3.0, 1500)  # reversed while the law ignores d̂ (the observer and its notch still run)
    on = off.retuned(disturbance="ndo")
    first = on.step(AttitudeMeasurement((phi, 0.0, 0.0), (w, 0.0, 0.0)))
    estimate = on.observer.estimate[0]
    assert estimate == pytest.approx(-3.0 * ts * ts, rel=0.1)
    assert first.d_hat[0] == pytest.approx(estimate, rel=0.05)  # not the +3 it was switched off with
