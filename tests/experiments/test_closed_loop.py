"""Closed loop on the nonlinear plant: offset-free tracking, integration-step convergence."""

from __future__ import annotations

import dataclasses
import math

import pytest

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.model import TorqueModel
from offboard.control.params import load_param_set
from offboard.experiments.metrics import AXES, axis_metrics
from offboard.experiments.runner import run_variant
from offboard.experiments.scenario import Scenario
from sim_bridge.disturbance import constant_profile
from sim_bridge.dynamics import QuadrotorPlant


@pytest.mark.parametrize("params", ["paper", "flyable"])
def test_offset_free_step_tracking_with_80_percent_knowledge(params: str) -> None:
    """Reference step of (10°, −5°, 20°) with a constant torque: zero steady error, all axes."""
    p = load_param_set(params)
    d = p.design_at()
    ts = d.ts_s
    ctl = AttitudeController(d, TorqueModel(p.vehicle.scaled(0.8), ts), disturbance="none")
    plant = QuadrotorPlant(p.vehicle, disturbance=constant_profile((1.0, -1.0, 0.5)))
    ref = (math.radians(10), math.radians(-5), math.radians(20))
    weight = p.vehicle.m_kg * p.vehicle.g_m_s2
    n = int((12.0 if params == "flyable" else 2.0) / ts)
    for _ in range(n):
        s = plant.state
        out = ctl.step(AttitudeMeasurement((s[6], s[7], s[8]), (s[9], s[10], s[11]), plant.omega_r_rad_s), ref)
        plant.advance(ts, weight, out.u)
    final = plant.state[6:9]
    assert [math.degrees(a - r) for a, r in zip(final, ref, strict=True)] == pytest.approx([0, 0, 0], abs=1e-3)


@pytest.mark.long
@pytest.mark.offline
def test_halving_the_integration_step_changes_the_metrics_by_less_than_one_percent() -> None:
    """RK4 with the shipped steps per 1 ms sample against twice as many: the metrics agree within 1 %."""
    for params in ("paper", "flyable"):
        p = load_param_set(params)
        sc = Scenario.from_param_set(p)
        coarse = run_variant(p, sc, "ndo")
        fine = run_variant(p, dataclasses.replace(sc, substeps=2 * sc.substeps), "ndo")
        for i, ax in enumerate(AXES):
            mc = axis_metrics(coarse, i, sc.ts_s, sc.duration_s)
            mf = axis_metrics(fine, i, sc.ts_s, sc.duration_s)
            for key in ("peak_8_20_deg", "peak_8p5_20_deg", "p2p_8_20_deg", "rms_8_20_deg", "u_max_abs"):
                assert mc[key] == pytest.approx(mf[key], rel=0.01), (params, ax, key)


def test_omega_r_feedback_matters_only_for_roll_and_pitch_in_the_start_transient() -> None:
    """D6: with the paper design's 1e5 N start the gyroscopic term is felt; yaw has none."""
    import numpy as np

    from offboard.control.params import load_param_set
    from offboard.experiments.runner import run_variant
    from offboard.experiments.scenario import Scenario

    pset = load_param_set("paper")
    sc = Scenario.from_param_set(pset).with_overrides(duration_s=2.0)
    seen = run_variant(pset, sc, "ndo")
    blind = run_variant(pset, sc.with_overrides(omega_r_feedback=False), "ndo")
    d = np.degrees(np.abs(seen.euler_rad - blind.euler_rad))
    assert 0.005 < d[:, 0].max() < 0.2 and 0.005 < d[:, 1].max() < 0.2
    assert d[:, 2].max() < 1e-9
    assert d[int(1.0 / sc.ts_s):, :2].max() < 1e-3  # gone once the transient is over
