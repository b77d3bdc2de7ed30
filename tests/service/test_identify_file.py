"""The file identify writes states the rate it was identified and checked at: a design chosen at 250 Hz may have
no margin at the base preset's 100 Hz, so `offboard run --params FILE` must ask for 250 Hz unless told otherwise."""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path

import pytest
import tomli_w

from offboard.control.autodesign import AxisLoop, Choice, choose_axis
from offboard.control.identify import LoopFit
from offboard.control.params import load_param_set, resolve_param_path
from offboard.service.identify import design_file

# ArduCopter SITL's loop as identify fitted it at 250 Hz (2026-12-24): roll tau 15 ms + 24 ms, yaw 223 ms + 130 ms
FITS = {0: LoopFit(1, 0.004, 0.024, 1.017, 0.99, 0.988, tau_s=0.0153, samples=2525, residual_rms=0.004),
        2: LoopFit(1, 0.004, 0.130, 1.0, 0.956, 0.933, tau_s=0.223, samples=2526, residual_rms=0.003)}


@functools.cache
def _choices() -> dict[str, Choice]:
    """One design per group, chosen once at 4 ms (its margin checks take seconds)."""
    spec = load_param_set("rates_ardupilot").design_spec
    return {"roll_pitch": choose_axis(AxisLoop("rates", 0.024, 1.017, tau_s=0.0153, residual=0.004), spec, 0.004,
                                      ladder=(10.0,)),
            "yaw": choose_axis(AxisLoop("rates", 0.130, 1.0, tau_s=0.223, residual=0.003), spec, 0.004,
                               ladder=(2.0,))}


@pytest.mark.parametrize(("base_name", "rate_hz", "ts_s"), [
    ("rates_ardupilot", 250.0, 0.004),  # a 100 Hz base identified at 250 Hz
    ("rates_ardupilot", 99.9, 0.01),  # within the service's 5 %: the base's own period
    ("rates_ardupilot_250hz", 248.0, 0.004),
])
def test_the_file_states_the_rate_it_was_identified_at(base_name: str, rate_hz: float, ts_s: float,
                                                       tmp_path: Path) -> None:
    base = load_param_set(base_name)
    out = tmp_path / "ap.toml"
    raw = design_file(base, "rates", FITS, rate_hz, "ardupilot", out, _choices())  # the file's rate is the subject
    out.write_text(tomli_w.dumps(raw))
    written = tomllib.loads(out.read_text())
    assert written["design"]["ts_s"] == pytest.approx(ts_s, abs=1e-6)
    assert written["controller"]["ts_s"] == written["design"]["ts_s"]
    flown = load_param_set(out)
    assert flown.ts_s == pytest.approx(ts_s, abs=1e-6)  # what `offboard run --params` asks the autopilot for
    assert written["identification"]["attitude_rate_hz"] == round(rate_hz, 2)
    if base.ndo_ratio_max is not None:  # the base's cap goes with the file (D20)
        assert written["identify"] == {"ndo_ratio_max": base.ndo_ratio_max}
        assert flown.ndo_ratio_max == base.ndo_ratio_max
    # and its notch on d̂ (D21), on roll/pitch and, through [design]'s keys, on yaw
    notch = (base.design_spec.ndo_notch_hz, base.design_spec.ndo_notch_bw_hz)
    assert (flown.design_spec.ndo_notch_hz, flown.design_spec.ndo_notch_bw_hz) == notch
    assert flown.yaw_design_spec is not None and flown.yaw_design_spec.ndo_notch_hz == notch[0]
    assert (notch[0] > 0) == (base_name == "rates_ardupilot_250hz")


@pytest.mark.parametrize("yaw_notch", [(6.0, 3.0), (0.0, 0.0)])
def test_a_base_whose_yaw_has_its_own_notch_keeps_it_in_the_file(yaw_notch: tuple[float, float],
                                                                  tmp_path: Path) -> None:
    raw = tomllib.loads(resolve_param_path("rates_ardupilot_250hz").read_text())
    raw["design"]["yaw"] |= {"ndo_notch_hz": yaw_notch[0], "ndo_notch_bw_hz": yaw_notch[1]}
    src = tmp_path / "base.toml"
    src.write_text(tomli_w.dumps(raw))
    base = load_param_set(src)
    assert base.yaw_design_spec is not None and base.yaw_design_spec.ndo_notch_hz == yaw_notch[0]
    out = tmp_path / "ap.toml"
    out.write_text(tomli_w.dumps(design_file(base, "rates", FITS, 248.0, "ardupilot", out, _choices())))
    flown = load_param_set(out)
    assert (flown.design_spec.ndo_notch_hz, flown.design_spec.ndo_notch_bw_hz) == (21.0, 10.0)  # roll/pitch's
    assert flown.yaw_design_spec is not None
    assert (flown.yaw_design_spec.ndo_notch_hz, flown.yaw_design_spec.ndo_notch_bw_hz) == yaw_notch


def test_the_file_states_the_model_reading_of_the_output_identified(tmp_path: Path) -> None:
    """A rates base identified in attitude output: the file's [interpretation] is the second-order reading."""
    base = load_param_set("rates_ardupilot")
    att = {0: LoopFit(2, 0.004, 0.010, 1.05, 0.999, 0.999, omega_n_rad_s=15.3, zeta=1.37, samples=2525,
                      residual_rms=0.0004)}
    spec = base.design_spec
    choices = {"roll_pitch": choose_axis(AxisLoop("attitude", 0.012, omega_n_rad_s=15.3, zeta=1.37,
                                                  residual=0.0004), spec, 0.004, ladder=(8.0,)),
               "yaw": _choices()["yaw"]}
    out = tmp_path / "att.toml"
    out.write_text(tomli_w.dumps(design_file(base, "attitude", att, 250.0, "ardupilot", out, choices)))
    flown = load_param_set(out)
    assert flown.inner_loop.output == "attitude"
    assert str(flown.interpretation["model"]).startswith("attitude output:")


@pytest.mark.parametrize("residual", ["angle", "rate"])
def test_what_the_base_observer_compares_goes_with_the_file(tmp_path: Path, residual: str) -> None:
    """What the base's observer compares (D22, ``[controller] ndo_residual``) is what the file's does: the shipped
    ArduPilot base observes by the rate alone (since 2026-12-25), and one edited back to D1's angle writes angle."""
    text = resolve_param_path("rates_ardupilot_250hz").read_text()
    key = '[controller]\nndo_residual = "rate"\n'
    assert key in text
    base_path = tmp_path / "base.toml"
    base_path.write_text(text.replace(key, f'[controller]\nndo_residual = "{residual}"\n', 1))
    base = load_param_set(base_path)
    assert base.ndo_residual == residual
    out = tmp_path / "ap.toml"
    out.write_text(tomli_w.dumps(design_file(base, "rates", FITS, 250.0, "ardupilot", out, _choices())))
    assert load_param_set(out).ndo_residual == residual
