"""Delay margins: the simulated verdict (the controller's own code on its model, command delayed) agrees
with the closed-loop poles derived independently for the no-NDO loop; margins of the shipped designs."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from offboard.control.margins import decays_with_delay, delay_margin
from offboard.control.params import load_param_set
from offboard.service.modes import output_setup


def no_ndo_poles(name: str, output: str, ts: float, n: int) -> np.ndarray:
    """Roots of ρ1 zⁿ D_P(z) D(z) + Q(z) D_P(z) + b0 N_P(z): plant D(z)Ξ = g z⁻ⁿ U (D = z² − a1 z − a2), law
    g ρ1 U = b0 V − Q Ξ with Q = (ρ1 a1 + ρ2) z + ρ1 a2 + ρ3, pre-controller V = (N_P/D_P)(R − Ξ)."""
    p = load_param_set(name)
    d = p.design_at(ts).roll
    m = output_setup(output, p.inner_loop, ts).model
    a1 = m.f((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.0)[0]  # f = a1 x2 + a2 x1
    a2 = m.f((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), 0.0)[0]
    r1, r2, r3 = d.spec.rho
    b0 = d.spec.model_numerator
    plant = np.array([1.0, -a1, -a2])
    q = np.array([r1 * a1 + r2, r1 * a2 + r3])
    dp = np.array(d.precontroller_den)
    np_ = np.array(d.precontroller_num)
    zn = np.zeros(n + 1)
    zn[0] = 1.0
    char = np.polyadd(np.polyadd(r1 * np.polymul(zn, np.polymul(dp, plant)), np.polymul(q, dp)), b0 * np_)
    return np.roots(char)


@pytest.mark.parametrize(("name", "output", "ts"), [("rates", "rates", 0.01), ("rates", "rates", 0.004),
                                                    ("attitude", "attitude", 0.02)])
def test_simulated_verdict_matches_the_poles_without_ndo(name: str, output: str, ts: float) -> None:
    p = load_param_set(name)
    d = p.design_at(ts)
    model = output_setup(output, p.inner_loop, ts).model
    checked = 0
    for n in range(0, 40, 3):
        radius = float(np.abs(no_ndo_poles(name, output, ts, n)).max())
        if abs(radius - 1.0) < 0.003:
            continue  # too close to call in a finite simulation
        assert decays_with_delay(d, model, n, source="none", samples=6000) == (radius < 1.0), (n, radius)
        checked += 1
    assert checked >= 8
    assert float(np.abs(no_ndo_poles(name, output, ts, 0)).max()) < 1.0


def test_the_designed_loop_is_recovered_with_no_delay() -> None:
    p = load_param_set("rates")
    d = p.design_at(0.01).roll
    poles = sorted(no_ndo_poles("rates", "rates", 0.01, 0), key=abs)
    designed = sorted(np.roots(d.closed_loop_char), key=abs)
    # the char. polynomial is D_P·A + b0 N_P: the design's closed loop times the cancelled model zeros
    assert all(min(abs(z - w) for w in poles) < 1e-4 for z in designed)  # double roots: ~sqrt(eps)


def test_shipped_designs_tolerate_a_measured_delay_and_the_ndo_costs_margin() -> None:
    p = load_param_set("rates")
    for hz, at_least in ((50, 3), (100, 6), (250, 15)):
        ts = 1.0 / hz
        model = output_setup("rates", p.inner_loop, ts).model
        with_ndo = delay_margin(p.design_at(ts), model)
        without = delay_margin(p.design_at(ts), model, source="none")
        assert with_ndo is not None and without is not None
        assert with_ndo >= at_least  # ≈ 70 ms at every rate: the design is stated in continuous time
        assert without > with_ndo  # the observer turns the delay into a wrong disturbance estimate


def test_offboard_design_reports_the_margins() -> None:
    out = subprocess.run([sys.executable, "-m", "offboard.cli", "design", "--params", "rates", "--ts", "0.02"],
                         capture_output=True, text=True, timeout=120, check=True)
    dm = json.loads(out.stdout)["delay_margin"]
    p = load_param_set("rates")
    model = output_setup("rates", p.inner_loop, 0.02).model
    assert dm["output"] == "rates"
    assert dm["samples"] == {"ndo": delay_margin(p.design_at(0.02), model),
                             "no_ndo": delay_margin(p.design_at(0.02), model, source="none")}
    assert dm["seconds"]["ndo"] == pytest.approx(dm["samples"]["ndo"] * 0.02)


def test_the_predictor_extends_the_margin_and_tolerates_a_shorter_delay_than_assumed() -> None:
    p = load_param_set("rates")
    ts = 0.01
    d, model = p.design_at(ts), output_setup("rates", p.inner_loop, ts).model
    plain = delay_margin(d, model)
    predicted = delay_margin(d, model, predicted_samples=10)
    assert plain is not None and predicted is not None
    assert plain < 10 < predicted  # 10 samples late: lost without the predictor, flown with it (margin 16)
    for actual in range(0, 11):  # a vehicle faster than identified is no danger either
        assert decays_with_delay(d, model, actual, predicted_samples=10)


def test_the_predictor_rejects_a_constant_disturbance_without_offset() -> None:
    from offboard.control.controller import AttitudeController, AttitudeMeasurement

    p = load_param_set("rates")
    ts, n = 0.01, 4
    d, model = p.design_at(ts), output_setup("rates", p.inner_loop, ts).model
    ctl = AttitudeController(d, model, delay_samples=n)
    x1 = x2 = (0.0, 0.0, 0.0)
    pending = [(0.0, 0.0, 0.0)] * n
    dist = 0.3 * ts * ts  # 0.3 rad/s² of unmodelled acceleration, per-step units
    for _ in range(3000):
        out = ctl.step(AttitudeMeasurement(x1, tuple((b - a) / ts for a, b in zip(x1, x2, strict=True))))
        pending.append(out.u)
        u = pending.pop(0)
        f = model.f(x1, x2, 0.0)
        x1, x2 = x2, tuple(f[i] + model.g[i] * u[i] + dist for i in range(3))
    assert max(abs(x) for x in x2) < 1e-4
