"""The live-tuning table on its own (pure): whatever sequence of sets arrives, what flies is always a design
whose closed loop and observer are stable (checked with numpy's roots, not the core's own check), and a
refused set changes nothing."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.params import load_param_set
from offboard.link.params import ParamError
from offboard.service.tuning import offline_tuner

NAMES = ["NDO_L", "MDL_A1", "MDL_A2", "CL_A1", "CL_A2", "MDL_P1", "MDL_P2", "CL_P1", "CL_P2", "TAU_R", "DELAY_S",
         "RATE_LIM", "TUNE_HOLD"]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(NAMES), st.floats(-3.0, 3.0)), min_size=1, max_size=12))
def test_any_sequence_of_sets_leaves_a_stable_design_flying(sets: list[tuple[str, float]]) -> None:
    tuner = offline_tuner(load_param_set("rates"), "rates", 100.0, "px4")
    for name, raw in sets:
        value = float(raw > 0) if name == "TUNE_HOLD" else raw
        before = tuner.flown
        try:
            tuner.table.set(name, value)
        except ParamError:
            assert tuner.flown == before  # refused: nothing flies differently
        v = tuner.flown
        for a1, a2 in ((v["CL_A1"], v["CL_A2"]), (v["MDL_A1"], v["MDL_A2"])):
            assert max(abs(np.roots([1.0, a1, a2]))) < 1.0
        assert 0.0 < v["NDO_L"] < 2.0
        tuner.build(v)  # and the core builds it
    if tuner.table["TUNE_HOLD"]:
        with contextlib.suppress(ParamError):
            tuner.table.set("TUNE_HOLD", 0)
        assert max(abs(np.roots([1.0, tuner.flown["CL_A1"], tuner.flown["CL_A2"]]))) < 1.0


def test_a_pole_set_moves_the_coefficients_and_a_coefficient_set_the_poles() -> None:
    tuner = offline_tuner(load_param_set("rates"), "rates", 100.0, "px4")
    tuner.table.set("MDL_P2", -12.0)
    v = tuner.flown
    assert v["MDL_P1"] == pytest.approx(-8.0, abs=1e-9) and v["MDL_P2"] == -12.0
    assert v["MDL_A1"] == pytest.approx(-(math.exp(-0.08) + math.exp(-0.12)))
    tuner.table.set("CL_A1", -1.5)  # z^2 - 1.5 z + 0.923: complex poles, no real pole form
    assert tuner.flown["CL_P1"] == 0.0 and tuner.flown["CL_P2"] == 0.0
    tuner.table.set("CL_P1", -5.0)  # from a complex pair: a double pole
    assert tuner.flown["CL_P2"] == -5.0
    with pytest.raises(ParamError, match="must be < 0"):
        tuner.table.set("CL_P1", 0.0)


def test_a_start_beyond_the_usual_ranges_still_serves_a_table() -> None:
    """--stale-s 10, a 0.949 hover thrust, 200 Hz telemetry: the table exists (the ranges widen to what the
    service was started with) and still refuses changes beyond them."""
    from offboard.service.flight import Envelope
    from offboard.service.modes import flight_controller
    from offboard.service.tuning import Tuner

    pset = load_param_set("rates")
    _, ctl = flight_controller(pset, "rates", 0.01, 0.5)
    t = Tuner(pset, ctl.design, ts_s=0.01, output="rates", flavour="px4", hover_thrust=0.949,
              envelope=Envelope(), stale_s=10.0, rate_hz=100.0, in_control=lambda: False, telemetry_hz=200.0)
    assert t.table["STALE_S"] == 10.0 and t.table["THR_HOVER"] == 0.949
    with pytest.raises(ParamError, match="outside"):
        t.table.set("STALE_S", 20.0)


@pytest.mark.parametrize("law", ["paper", "p"])
def test_a_live_change_keeps_the_law_flown(law: str) -> None:
    """The recipe a live set stages is a retune of the controller flying, whatever its law (a --law p flight once
    crashed its loop on the first set: the law was passed to the retune)."""
    from offboard.service.tuning import Tuner

    base = offline_tuner(load_param_set("rates"), "rates", 100.0, "px4")
    tuner = Tuner(base.pset, base.build(base.flown).design, ts_s=0.01, output="rates", flavour="px4",
                  hover_thrust=0.5, envelope=base.build(base.flown).envelope, stale_s=0.5, rate_hz=100.0,
                  in_control=lambda: True, law=law, p_gain=(4.0, 4.0, 1.0))  # type: ignore[arg-type]
    flying = tuner.build(tuner.flown).fresh()
    tuner.table.set("NDO_L", 0.25)
    after = tuner.build(tuner.flown).recipe(flying)
    assert after.law == law and after.p_gain == (4.0, 4.0, 1.0)


def test_the_preset_without_params_is_the_autopilots_own_where_one_is_shipped() -> None:
    from offboard.service.presets import preset_name

    assert preset_name("rates", None, "px4") == "rates_px4"
    assert preset_name("attitude", 250.0, "ardupilot") == "attitude_ardupilot"
    assert preset_name("rates", None, "ardupilot") == "rates_ardupilot_250hz"  # ArduCopter's own default rate (D20)
    assert preset_name("rates", 100.0, "ardupilot") == "rates_ardupilot"  # --rate picks the one stated nearest it
    assert preset_name("rates", 200.0, "ardupilot") == "rates_ardupilot_250hz"
    assert preset_name("rates", 250.0, None) == "rates_250hz"  # sim-bridge, or not known yet
    assert preset_name("actuator", None, "px4") == "flyable"
