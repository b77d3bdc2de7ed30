"""One design and one predictor delay per axis (D16): each axis of a mixed controller flies exactly what a
controller built for that axis alone would; the uniform case is the paper's controller bit for bit;
``[design.yaw]`` and ``yaw_delay_s`` in a parameter file; the yaw names of the live-tuning table."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.design import AxisDesigns, design_controller
from offboard.control.errors import ControlError, ParameterError
from offboard.control.margins import axis_decays_with_delay, axis_delay_margins
from offboard.control.params import load_param_set, parse_param_set, resolve_param_path
from offboard.service.modes import output_setup
from offboard.service.tuning import offline_tuner

TS = 0.01


def _setup(name: str = "rates"):  # type: ignore[no-untyped-def]
    p = load_param_set(name)
    inner = replace(p.inner_loop, tau_s=(0.055, 0.06, 0.43))  # PX4 SIH's: yaw 8x slower
    return p, output_setup("rates", inner, TS).model


def _yaw_design(tilt_poles: float = -4.0):  # type: ignore[no-untyped-def]
    p = load_param_set("rates")
    raw = {"ts_s": TS, "model_poles_rad_s": [-2.0, -2.0], "closed_loop_poles_rad_s": [-1.0, -1.0],
           "ndo_pole_rad_s": -6.0, "model_numerator": "unity_dc", "precontroller": "matched"}
    from offboard.control.design import DesignSpec

    return design_controller(DesignSpec.from_mapping(raw)), p.design_at(TS).roll


def _run(ctl: AttitudeController, seq: list[tuple[float, ...]]) -> list[tuple[float, float, float]]:
    out = []
    for s in seq:
        o = ctl.step(AttitudeMeasurement(s[:3], s[3:]), (0.1, -0.05, 0.3))  # type: ignore[arg-type]
        out.append(o.u)
    return out


samples = st.lists(st.tuples(*[st.floats(-0.6, 0.6)] * 3, *[st.floats(-2.0, 2.0)] * 3), min_size=1, max_size=25)


@settings(max_examples=30, deadline=None)
@given(samples, st.tuples(st.integers(0, 4), st.integers(0, 4), st.integers(0, 12)), st.sampled_from(["ndo", "none"]))
def test_each_axis_flies_what_its_own_controller_would(seq: list[tuple[float, ...]], delays: tuple[int, int, int],
                                                      source: str) -> None:
    """Roll/pitch/yaw of a controller with a yaw design and delay of its own equal, to rounding, the same axis
    of a controller built with that axis' design and delay for all three (the rates model is decoupled)."""
    _, model = _setup()
    yaw, tilt = _yaw_design()
    mixed = AttitudeController(AxisDesigns(tilt, tilt, yaw), model, delay_samples=delays, disturbance=source)  # type: ignore[arg-type]
    got = _run(mixed, seq)
    for axis, design in ((0, tilt), (1, tilt), (2, yaw)):
        alone = AttitudeController(design, model, delay_samples=delays[axis], disturbance=source)  # type: ignore[arg-type]
        want = _run(alone, seq)
        for g, w in zip(got, want, strict=True):
            assert g[axis] == pytest.approx(w[axis], rel=1e-12, abs=1e-12)


@settings(max_examples=20, deadline=None)
@given(samples, st.integers(0, 6))
def test_the_uniform_case_is_the_single_design_bit_for_bit(seq: list[tuple[float, ...]], n: int) -> None:
    _, model = _setup()
    _, tilt = _yaw_design()
    one = _run(AttitudeController(tilt, model, delay_samples=n), seq)
    three = _run(AttitudeController(AxisDesigns.uniform(tilt), model, delay_samples=(n, n, n)), seq)
    assert one == three


@pytest.mark.long
@pytest.mark.offline
def test_yaw_on_its_own_slower_design_has_more_delay_margin_and_roll_pitch_keep_theirs() -> None:
    """On PX4's slow yaw loop with its 100 ms delay predicted, yaw's own slower design tolerates more delay than
    the shared one, with the NDO and without; roll's and pitch's margins do not depend on yaw's choice."""
    _, model = _setup()
    yaw, tilt = _yaw_design()
    predicted = (4, 4, 10)
    for source in ("ndo", "none"):
        shared = axis_delay_margins(tilt, model, source=source, predicted_samples=predicted)  # type: ignore[arg-type]
        own = axis_delay_margins(AxisDesigns(tilt, tilt, yaw), model, source=source,  # type: ignore[arg-type]
                                 predicted_samples=predicted)
        assert shared[:2] == own[:2]
        assert own[2] is not None and shared[2] is not None and own[2] > shared[2] >= predicted[2]
    assert axis_decays_with_delay(tilt, model, (4, 4, 12), source="ndo", predicted_samples=predicted) == (
        True, True, False)  # yaw fails alone: 2 samples more than predicted is beyond the shared design


def test_a_delay_must_be_whole_samples_per_axis() -> None:
    _, model = _setup()
    _, tilt = _yaw_design()
    for bad in ((1, 2), (1, 2, -1), (1, 2, 2.0), True, 101):
        with pytest.raises(ParameterError, match="whole samples"):
            AttitudeController(tilt, model, delay_samples=bad)  # type: ignore[arg-type]


RATES_FILE = resolve_param_path("rates")  # the installed preset (the compiled build's tests run without a checkout)


def _raw(**design_yaw: object) -> dict:  # type: ignore[type-arg]
    import tomllib

    raw = tomllib.loads(RATES_FILE.read_text())
    if design_yaw:
        raw["design"]["yaw"] = dict(design_yaw)
    return raw


def test_design_yaw_overrides_only_what_it_names_and_only_for_yaw() -> None:
    p = parse_param_set(_raw(closed_loop_poles_rad_s=[-1.5, -1.5], ndo_pole_rad_s=-8.0))
    d = p.design_at(0.004)
    assert d.roll.spec == d.pitch.spec == load_param_set("rates").design_at(0.004).roll.spec
    assert d.yaw.spec.ndo_gain == pytest.approx(1.0 - math.exp(-8.0 * 0.004))
    assert d.yaw.spec.rho == d.roll.spec.rho  # the model poles were not named: roll's
    assert not d.is_uniform and "yaw" in d.summary() and "pitch" not in d.summary()
    assert parse_param_set(_raw()).design_at().is_uniform


def test_a_bad_yaw_design_is_refused_naming_the_table() -> None:
    with pytest.raises(ControlError, match=r"design\.yaw: closed-loop"):
        parse_param_set(_raw(closed_loop_poles_rad_s=[1.0, -1.0]))
    with pytest.raises(ParameterError, match=r"design\.yaw"):
        parse_param_set({**_raw(), "design": {**_raw()["design"], "yaw": 3}})


def test_yaw_delay_is_its_own_key() -> None:
    raw = _raw()
    raw["inner_loop"]["delay_s"] = 0.03
    raw["inner_loop"]["yaw_delay_s"] = 0.1
    p = parse_param_set(raw)
    assert p.inner_loop.delay_samples(0.01) == (3, 3, 10)
    raw["inner_loop"]["yaw_delay_s"] = 0.7
    with pytest.raises(ParameterError, match="yaw_delay_s"):
        parse_param_set(raw)


def test_the_yaw_names_tune_yaw_alone() -> None:
    tuner = offline_tuner(load_param_set("rates"), "rates", 100.0, "px4")
    before = tuner.build(tuner.flown).design
    tuner.table.set("CL_P1_Y", -1.5)
    tuner.table.set("NDO_L_Y", 0.05)
    tuner.table.set("DELAY_S_Y", 0.1)
    after = tuner.build(tuner.flown)
    assert after.design.roll.spec == before.roll.spec and after.design.pitch.spec == before.pitch.spec
    assert after.design.yaw.spec.ndo_gain == 0.05
    assert after.design.yaw.closed_loop_poles != before.yaw.closed_loop_poles
    ctl = after.fresh()
    assert ctl.delay_samples[2] == 10 and ctl.delay_samples[0] == ctl.delay_samples[1]
