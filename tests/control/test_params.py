"""Parameter files: the shipped sets load; bad files fail with a message naming file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.control.errors import DesignError, ParameterError
from offboard.control.params import load_param_set, resolve_param_path, shipped_sets
from offboard.control.vehicle import VehicleParams


@pytest.mark.parametrize("name", shipped_sets())
def test_every_shipped_set_loads_and_is_a_usable_design(name: str) -> None:
    p = load_param_set(name)
    assert p.name == name
    for d in p.design_at().axes:
        assert all(abs(z) < 1 for z in d.closed_loop_poles)
    for ts in (0.004, 0.01):
        p.design_at(ts)  # carries to MAVLink link rates
    model = p.interpretation.get("model")
    if model is not None:  # the reading it states is the output it flies
        assert str(model).startswith(f"{p.inner_loop.output} output:"), model


def test_paper_preset_is_table_one_and_section_six() -> None:
    p = load_param_set("paper")
    assert p.vehicle == VehicleParams()  # Table I defaults
    assert p.knowledge_factor == 0.8
    assert p.design_spec.rho == (1.0, -0.99, 0.0098)
    assert p.design_spec.ndo_gain == 0.35
    assert p.controller_vehicle.ix_kg_m2 == pytest.approx(1.0)


def _write(tmp_path: Path, text: str) -> Path:
    f = tmp_path / "p.toml"
    f.write_text(text)
    return f


GOOD_DESIGN = """
[design]
ts_s = 0.001
rho = [1.0, -0.99, 0.0098]
closed_loop_den = [-0.9, -0.02]
ndo_gain = 0.35
"""


@pytest.mark.parametrize(
    ("text", "exc", "match"),
    [
        ("this is = not toml [", ParameterError, "not valid TOML"),
        ("[vehicle]\nm_kg = 2.0\n", ParameterError, "missing \\[design\\]"),
        (GOOD_DESIGN + "[vehicle]\nm_kg = nan\n", ParameterError, "vehicle.m_kg"),
        (GOOD_DESIGN + "[vehicle]\nix_kg_m2 = -1.0\n", ParameterError, "vehicle.ix_kg_m2"),
        (GOOD_DESIGN + "[vehicle]\nmass = 2.0\n", ParameterError, "unknown vehicle parameter"),
        (GOOD_DESIGN.replace("ndo_gain = 0.35", "ndo_gain = 2.5"), DesignError, "NDO gain"),
        (GOOD_DESIGN.replace("[-0.9, -0.02]", "[-2.5, 1.6]"), DesignError, "not stable"),
        (GOOD_DESIGN.replace("ts_s = 0.001", "ts_s = 0.0"), DesignError, "sampling time"),
        (GOOD_DESIGN.replace("ndo_gain = 0.35", ""), ParameterError, "missing key 'ndo_gain'"),
        (GOOD_DESIGN + "[limits]\nsaturation = -3\n", ParameterError, "limits.saturation"),
        (GOOD_DESIGN + "[controller]\nknowledge_factor = 0\n", ParameterError, "knowledge_factor"),
        (GOOD_DESIGN + "[controller]\nattitude_filter_s = -0.5\n", ParameterError, "attitude_filter_s"),
        (GOOD_DESIGN + "[controller]\nattitude_filter_s = true\n", ParameterError, "attitude_filter_s"),
        (GOOD_DESIGN + "[controller]\nrate_bias = 0\n", ParameterError, "rate_bias must be true or false"),
        (GOOD_DESIGN + "[controller]\nndo_residual = \"gyro\"\n", ParameterError,
         "ndo_residual must be one of angle, rate \\(D22\\), got 'gyro'"),
    ],
)
def test_bad_files_are_refused_clearly(tmp_path: Path, text: str, exc: type[Exception], match: str) -> None:
    f = _write(tmp_path, text)
    with pytest.raises(exc, match=match) as info:
        load_param_set(f)
    assert str(f) in str(info.value)


def test_unknown_name_lists_the_shipped_sets() -> None:
    with pytest.raises(ParameterError, match=r"shipped sets: .*paper"):
        load_param_set("no-such-set")


def test_inner_loop_delay_is_validated_and_carried_in_samples() -> None:
    from offboard.control.params import InnerLoopConfig

    cfg = InnerLoopConfig.from_mapping({"tau_s": [0.04, 0.05, 0.06], "delay_s": 0.024})
    assert cfg.delay_samples(0.01) == (2, 2, 2) and cfg.delay_samples(0.004) == (6, 6, 6)
    with pytest.raises(ParameterError, match="delay_s"):
        InnerLoopConfig.from_mapping({"delay_s": 0.6})
    with pytest.raises(ParameterError, match="delay_s"):
        InnerLoopConfig.from_mapping({"delay_s": -0.01})


def test_rate_presets_keep_the_law_and_choose_the_observer_per_rate() -> None:
    """With the attitude filter (D14) the NDO no longer has to slow down at 250 Hz: 50 Hz is faster
    (noise per sample is divided by a larger g = T²/τ), 100 and 250 Hz share the pole; the paper's
    1 ms presets keep the measurement unfiltered, as published."""
    import cmath
    import math

    def continuous(z: complex, ts: float) -> complex:
        return cmath.log(z) / ts

    for mode in ("rates", "attitude"):
        base = load_param_set(mode)
        base_model = sorted(continuous(z, base.ts_s).real for z in base.design_at().roll.model_poles)
        poles = {}
        for suffix, hz in (("_50hz", 50), ("", 100), ("_250hz", 250)):
            p = load_param_set(mode + suffix)
            d = p.design_at().roll
            assert p.ts_s == pytest.approx(1.0 / hz)
            assert p.inner_loop == base.inner_loop
            assert sorted(continuous(z, p.ts_s).real for z in d.model_poles) == pytest.approx(base_model, abs=1e-3)
            poles[hz] = math.log(1.0 - d.spec.ndo_gain) / p.ts_s  # the NDO's pole, rad/s
        assert poles[50] < poles[100] < 0
        assert poles[250] == pytest.approx(poles[100])
        assert all(load_param_set(mode + sfx).attitude_filter_s == 0.5 for sfx in ("_50hz", "", "_250hz"))
    assert all(load_param_set(name).attitude_filter_s == 0.0 for name in ("paper", "paper_rho0", "flyable"))
    # the rate bias is learnt unless a file says not (the PX4 presets: PX4 SIH reports none, D14)
    assert {name: load_param_set(name).rate_bias for name in ("rates", "rates_ardupilot", "rates_ardupilot_250hz",
                                                              "attitude_ardupilot", "rates_px4", "attitude_px4")} == {
        "rates": True, "rates_ardupilot": True, "rates_ardupilot_250hz": True, "attitude_ardupilot": True,
        "rates_px4": False, "attitude_px4": False}


@pytest.mark.parametrize(("table", "message"), [
    ({"ndo_ratio_max": 0.0}, "identify.ndo_ratio_max must be an NDO ratio in \\[0.02, 10\\], got 0.0"),
    ({"ndo_ratio_max": True}, "identify.ndo_ratio_max must be an NDO ratio"),
    ({"ndo_ratio_max": 11}, "identify.ndo_ratio_max must be an NDO ratio"),
    ({"ndo_ratio": 1.0}, "identify: unknown key\\(s\\) ndo_ratio"),
])
def test_identifys_cap_in_a_file_is_checked(table: dict, message: str, tmp_path: Path) -> None:
    import tomllib

    import tomli_w

    raw = tomllib.loads(resolve_param_path("rates_ardupilot_250hz").read_text()) | {"identify": table}
    bad = tmp_path / "bad.toml"
    bad.write_text(tomli_w.dumps(raw))
    with pytest.raises(ParameterError, match=message):
        load_param_set(bad)
