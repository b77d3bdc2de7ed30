"""NDO (eqs. 13–18): exact contraction by (1 − L), equivalence with the paper's z-recursion, bound; what it
observes (D1, D22)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy import signal

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.design import DesignSpec, design_controller
from offboard.control.model import RateLoopModel, TorqueModel
from offboard.control.ndo import DisturbanceObserver
from offboard.control.params import load_param_set
from offboard.control.vehicle import VehicleParams

from .conftest import ModelPlant


@settings(max_examples=40, deadline=None)
@given(
    st.floats(min_value=0.05, max_value=1.95),
    st.tuples(*[st.floats(min_value=-50.0, max_value=50.0)] * 3).filter(lambda d: min(abs(x) for x in d) > 0.1),
)
@example(1.00390625, (1.0, 1.0, 1.0))  # found by hypothesis in CI: a rounding floor is needed near L = 1
def test_estimation_error_contracts_by_one_minus_L(L: float, d_bar: tuple[float, float, float]) -> None:
    """On the model itself with a constant disturbance, e(k+1) = (1 − L)·e(k) exactly (eq. 18)."""
    ts = 0.001
    spec = DesignSpec.from_poles(
        ts_s=ts, model_poles_rad_s=[-6, -6], closed_loop_poles_rad_s=[-2, -2], ndo_pole_rad_s=-50.0
    )
    spec = DesignSpec(
        ts_s=ts, rho=spec.rho, closed_loop_den=spec.closed_loop_den, ndo_gain=L, model_numerator=spec.model_numerator
    )
    model = TorqueModel(VehicleParams(), ts)
    ctl = AttitudeController(design_controller(spec), model)
    plant = ModelPlant(model, (0.1, -0.2, 0.3))
    d = tuple(x * ts * ts for x in d_bar)
    errors = []
    for _ in range(12):
        out = ctl.step(plant.measure())
        errors.append([d[i] - out.d_hat[i] for i in range(3)])
        plant.advance(out.u, d)  # type: ignore[arg-type]
    # first sample: nothing recorded yet, d̂(0) = 0; contraction from the second update on
    for k in range(1, len(errors) - 1):
        for i in range(3):
            # compare while the error is far above rounding of the ~0.1 rad states; the floor 1e-13 (per step²,
            # 1e-7 rad/s² at 1 ms) is the states' accumulated rounding (hypothesis found L = 1.0039, where
            # e(k+1) is 0.4 % of e(k) and a 4e-14 rounding is 1e-5 of it)
            if abs(errors[k][i]) > 1e-3 * abs(d[i]):
                expected = (1.0 - L) * errors[k][i]
                assert abs(errors[k + 1][i] - expected) <= 1e-5 * abs(expected) + 1e-13, (k, i, errors[k + 1][i])


@given(
    st.floats(min_value=0.05, max_value=1.95),
    st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), min_size=3, max_size=30),
)
def test_causal_form_equals_paper_z_recursion(L: float, samples: list[tuple[float, float, float]]) -> None:
    """d̂(k+1) = (1−L)d̂(k) + L(x2(k+1) − f(k) − g u(k))  ≡  eqs. (13)–(14) with β = L·x2."""
    ndo = DisturbanceObserver(L)
    z = 0.0
    d_prev = x2_prev = f_prev = gu_prev = 0.0
    for k, (x2, f, gu) in enumerate(samples):
        d_hat = ndo.update((x2, 0.0, 0.0))[0]
        if k == 0:
            z = d_hat - L * x2  # eq. (13) at k = 0
        else:
            z = z - L * d_prev - L * (f_prev + gu_prev - x2_prev)  # eq. (14)
            assert d_hat == pytest.approx(z + L * x2, abs=1e-12)  # eq. (13)
        d_prev, x2_prev, f_prev, gu_prev = d_hat, x2, f, gu
        ndo.record((f, 0.0, 0.0), (1.0, 1.0, 1.0), (gu, 0.0, 0.0))


def test_estimate_is_bounded_without_winding_up() -> None:
    ndo = DisturbanceObserver(0.35, bound=(1.0, 1.0, 1.0))
    for _ in range(50):
        ndo.update((100.0, -100.0, 0.0))
        ndo.record((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    assert ndo.estimate[:2] == (1.0, -1.0)
    # once the residual vanishes the estimate leaves the bound at once (no hidden wound-up state)
    ndo.update((0.0, 0.0, 0.0))
    assert ndo.estimate[0] == pytest.approx(0.65)


def test_bad_gain_is_refused_and_nan_is_ignored() -> None:
    from offboard.control.errors import DesignError

    for L in (0.0, 2.0, math.nan):
        with pytest.raises(DesignError):
            DisturbanceObserver(L)
    ndo = DisturbanceObserver(0.5)
    ndo.update((0.0, 0.0, 0.0))
    ndo.record((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    ndo.update((1.0, 0.0, 0.0))
    ndo.record((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    before = ndo.estimate
    ndo.update((math.nan, 0.0, 0.0))
    assert ndo.estimate == before


@settings(max_examples=60, deadline=None)
@given(
    st.floats(min_value=0.05, max_value=1.95),
    st.lists(st.tuples(*[st.floats(min_value=-1.0, max_value=1.0)] * 4), min_size=2, max_size=10),
)
def test_rate_residual_compares_the_new_rate_alone(L: float, steps: list[tuple[float, float, float, float]]) -> None:
    """D22: with ``t_rate`` the observer sees x2(k) as the x2(k−1) it recorded plus T·Ξ̇(k), whatever the new angle
    says; where the new angle agrees with that (x2_now = base + t_rate), it is D1's observer, estimate for estimate."""
    by_rate, by_angle, agreeing = DisturbanceObserver(L), DisturbanceObserver(L), DisturbanceObserver(L)
    g = (0.5, 0.5, 0.5)
    base = (0.0, 0.0, 0.0)
    expect = [0.0, 0.0, 0.0]
    for x2_noise, t_rate, f, u in steps:
        x2_now = (base[0] + t_rate + x2_noise, base[1] + t_rate, base[2] + t_rate - x2_noise)  # angle disagrees
        consistent = (base[0] + t_rate, base[1] + t_rate, base[2] + t_rate)
        pred = by_rate._pred
        d_rate = by_rate.update(x2_now, (t_rate, t_rate, t_rate))
        d_angle = by_angle.update(consistent)
        d_agree = agreeing.update(consistent, (t_rate, t_rate, t_rate))
        if pred is not None:
            expect = [(1.0 - L) * expect[i] + L * (consistent[i] - pred[i]) for i in range(3)]
        assert d_rate == pytest.approx(expect, abs=1e-12)
        assert d_agree == pytest.approx(d_angle, abs=1e-12)
        for obs in (by_rate, by_angle, agreeing):
            obs.record((f, f, f), g, (u, u, u), consistent)
        base = consistent
    assert by_rate._pred is not None
    by_rate.forget()
    assert by_rate.update((9.0, 9.0, 9.0), (1.0, 1.0, 1.0)) == pytest.approx(expect, abs=1e-12)  # nothing to compare


def _fly_rate_loop(residual: str, wander_deg: float, torque: float, source: str = "ndo") -> tuple[np.ndarray, ...]:
    """rates_px4's design (attitude filter, predictor) on PX4's identified roll loop as scipy discretizes it
    exactly (ω̇ = (K·u(t − d) − ω)/τ + torque, zero-order hold, the delay in whole samples), the measured roll
    off the true one by a slow wander the rate does not show (an estimator's corrections). Returns per sample
    after 3 s: d̂ in rad/s², the true roll and the measured roll in rad."""
    pset = load_param_set("rates_px4")
    ts, il = pset.ts_s, pset.inner_loop
    tau, k = il.tau_s[0], il.rate_gain[0]
    a, b, *_ = signal.cont2discrete((np.array([[0.0, 1.0], [0.0, -1.0 / tau]]), np.array([[0.0, 0.0], [k / tau, 1.0]]),
                                     np.eye(2), np.zeros((2, 2))), ts)
    delay = pset.inner_loop.delay_samples(ts)
    ctl = AttitudeController(pset.design_at(ts), RateLoopModel(il.tau_s, ts, il.rate_gain), delay_samples=delay,
                             attitude_filter_s=pset.attitude_filter_s, attitude_bias=False, ndo_residual=residual,
                             disturbance=source)
    x = np.zeros(2)
    line = [0.0] * delay[0]
    d_hat, roll, measured = [], [], []
    for n in range(1000):
        t = n * ts
        wander = math.radians(wander_deg) * (math.sin(2 * math.pi * 0.2 * t) + math.sin(2 * math.pi * 1.1 * t))
        out = ctl.step(AttitudeMeasurement((x[0] + wander, 0.0, 0.0), (x[1], 0.0, 0.0)))
        line.append(out.u[0])
        x = a @ x + b @ np.array([line.pop(0), torque if t >= 1.0 else 0.0])
        if t >= 3.0:
            d_hat.append(out.d_hat[0] / ts**2)
            roll.append(x[0])
            measured.append(x[0] + wander)
    return np.array(d_hat), np.array(roll), np.array(measured)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def test_rate_residual_does_not_read_an_estimators_angle_corrections_as_torque() -> None:
    """D22 on PX4's identified roll loop, against scipy's exact discretization of it: an angle wander the rate does
    not carry (PX4 SIH's EKF in still air, 2026-12-25) is d̂ for D1's observer, which then flies the vehicle
    otherwise than without an observer; observed by the rate alone it is no d̂, and the loop flies as it does
    without one, true and measured angle alike. A real torque is estimated the same either way."""
    by_angle, roll_angle, _ = _fly_rate_loop("angle", 0.01, 0.0)
    by_rate, roll_rate, meas_rate = _fly_rate_loop("rate", 0.01, 0.0)
    _, roll_none, meas_none = _fly_rate_loop("angle", 0.01, 0.0, source="none")
    assert _rms(by_angle) > 0.005  # rad/s² of "torque" from 0.01° of wander
    assert _rms(by_rate) < 0.02 * _rms(by_angle)
    assert _rms(roll_rate - roll_none) < 0.02 * _rms(roll_none)
    assert _rms(meas_rate - meas_none) < 0.02 * _rms(meas_none)
    assert _rms(roll_angle - roll_none) > 0.3 * _rms(roll_none)
    for residual in ("angle", "rate"):
        d_hat, roll, _ = _fly_rate_loop(residual, 0.0, 2.0)  # 2 rad/s², from t = 1 s
        assert d_hat[-100:] == pytest.approx(2.0, rel=0.02)
        assert np.max(np.abs(roll[-100:])) < math.radians(0.01)
