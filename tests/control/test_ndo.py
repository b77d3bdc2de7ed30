"""NDO (eqs. 13–18): exact contraction by (1 − L), equivalence with the paper's z-recursion, bound."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from offboard.control.controller import AttitudeController
from offboard.control.design import DesignSpec, design_controller
from offboard.control.model import TorqueModel
from offboard.control.ndo import DisturbanceObserver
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
