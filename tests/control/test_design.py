"""Design (eqs. 26–29): the loop obtained, its checks, and re-discretization."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from offboard.control.controller import AttitudeController
from offboard.control.design import DesignSpec, design_controller, rediscretize
from offboard.control.errors import DesignError
from offboard.control.model import TorqueModel
from offboard.control.params import load_param_set
from offboard.control.stability import pole_to_s
from offboard.control.vehicle import VehicleParams

from .conftest import ModelPlant, run_linear

PAPER = DesignSpec(ts_s=0.001, rho=(1.0, -0.99, 0.0098), closed_loop_den=(-0.9, -0.02), ndo_gain=0.35)


def test_paper_design_gives_exactly_the_designed_denominator() -> None:
    d = design_controller(PAPER)
    assert d.closed_loop_char == pytest.approx((1.0, -0.9, -0.02), abs=1e-15)
    assert sorted(z.real for z in d.closed_loop_poles) == pytest.approx([-0.0216991, 0.9216991], abs=1e-6)
    # eq. (29): (z^2 - 0.9 z - 0.1) in the denominator, 0.08 (z^2 - 0.99 z + 0.0098) above
    assert d.precontroller_den == pytest.approx((1.0, -0.9, -0.1))
    assert d.precontroller_num == pytest.approx((0.08, -0.08 * 0.99, 0.08 * 0.0098))


def test_rho0_reading_with_eq29_as_printed_moves_the_poles() -> None:
    """The notes' independent check: poles 0.9986 and -0.099 (~0.7 s time constant)."""
    spec = DesignSpec(
        ts_s=0.001,
        rho=(1.0, -0.99, 0.0098),
        closed_loop_den=(-0.9, -0.02),
        ndo_gain=0.35,
        model_numerator=0.0198,
        precontroller="printed",
    )
    poles = sorted(z.real for z in design_controller(spec).closed_loop_poles)
    assert poles == pytest.approx([-0.098558, 0.998558], abs=1e-5)
    assert -0.001 / math.log(poles[1]) == pytest.approx(0.693, abs=0.01)


def test_eq29_denominator_rho1_erratum() -> None:
    """With ρ1 ≠ 1, eq. (27) (matched) gives D_C exactly; eq. (29) as printed does not."""
    kw = dict(ts_s=0.001, rho=(2.0, -1.98, 0.0196), closed_loop_den=(-0.9, -0.02), ndo_gain=0.35)
    assert design_controller(DesignSpec(**kw)).closed_loop_char == pytest.approx((1, -0.9, -0.02))  # type: ignore[arg-type]
    printed = design_controller(DesignSpec(**kw, precontroller="printed"))  # type: ignore[arg-type]
    assert printed.closed_loop_char[2] != pytest.approx(-0.02)


stable_pole = st.floats(min_value=-30.0, max_value=-0.5)


@settings(max_examples=25, deadline=None)
@given(
    stable_pole,
    stable_pole,
    stable_pole,
    stable_pole,
    st.floats(min_value=-200.0, max_value=-5.0),
    st.sampled_from([0.001, 0.004, 0.01]),
)
def test_linearized_loop_matches_designed_transfer_function(
    m1: float, m2: float, c1: float, c2: float, lam: float, ts: float
) -> None:
    """Reference → output of controller + exact model (8)–(9) equals N_C/D_C(z) (scipy.signal)."""
    spec = DesignSpec.from_poles(
        ts_s=ts, model_poles_rad_s=[m1, m2], closed_loop_poles_rad_s=[c1, c2], ndo_pole_rad_s=lam
    )
    design = design_controller(spec)
    model = TorqueModel(VehicleParams(), ts)
    ctl = AttitudeController(design, model)
    n = 300
    refs = [(0.1, -0.05, 0.2)] * n
    ys = np.array(run_linear(ctl, ModelPlant(model), refs))
    num, den = design.closed_loop_tf
    for axis, r in enumerate(refs[0]):
        _, y_ref = signal.dlsim((num, den, ts), np.full(n, r))
        np.testing.assert_allclose(ys[:, axis], y_ref[:, 0], rtol=1e-6, atol=1e-9 * abs(r))


def test_python_control_agrees_on_the_paper_loop() -> None:
    control = pytest.importorskip("control")
    d = design_controller(PAPER)
    gp = control.tf(list(d.precontroller_num), list(d.precontroller_den), 0.001)
    g = control.tf([1.0], [1.0, -0.99, 0.0098], 0.001)
    cl = control.minreal(control.feedback(gp * g, 1), verbose=False)
    assert sorted(np.real(control.poles(cl))) == pytest.approx(sorted(z.real for z in d.closed_loop_poles), abs=1e-6)
    assert control.dcgain(cl) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"closed_loop_den": (-2.1, 1.2)}, "closed-loop denominator"),
        ({"rho": (1.0, -2.5, 1.2)}, "model denominator"),
        ({"ndo_gain": 0.0}, "NDO gain"),
        ({"ndo_gain": 2.0}, "NDO gain"),
        ({"ndo_gain": -0.1}, "NDO gain"),
        ({"closed_loop_numerator": 0.05}, "not offset-free"),
        ({"model_numerator": 40.0, "precontroller": "printed"}, "unstable"),
    ],
)
def test_unusable_designs_are_refused(changes: dict[str, object], match: str) -> None:
    from dataclasses import replace

    with pytest.raises(DesignError, match=match):
        design_controller(replace(PAPER, **changes))  # type: ignore[arg-type]


def test_rho1_zero_and_bad_sampling_time_are_refused() -> None:
    with pytest.raises(DesignError, match="ρ1"):
        DesignSpec(ts_s=0.001, rho=(0.0, 1.0, 1.0), closed_loop_den=(-0.9, -0.02), ndo_gain=0.35)
    for ts in (0.0, -0.001):
        with pytest.raises(DesignError, match="sampling time"):
            DesignSpec(ts_s=ts, rho=(1.0, -0.99, 0.0098), closed_loop_den=(-0.9, -0.02), ndo_gain=0.35)
    with pytest.raises(DesignError, match="sampling time"):
        rediscretize(PAPER, 0.0)


@pytest.mark.parametrize(
    ("which", "ts_new"),
    # the paper's Nyquist-rate poles (-0.0217) shrink to ~1e-17 at 10 ms: too small to compare
    [("paper", 0.004), ("paper", 0.0005), ("flyable", 0.004), ("flyable", 0.01), ("flyable", 0.0005)],
)
def test_rediscretization_keeps_continuous_poles(which: str, ts_new: float) -> None:
    for spec in (PAPER if which == "paper" else load_param_set("flyable").design_spec,):
        a, b = design_controller(spec), design_controller(rediscretize(spec, ts_new))

        def s_of(zs: tuple[complex, ...], ts: float) -> list[complex]:
            # negative real poles: compare their decay per second (they stay on the negative axis)
            s = [(pole_to_s(z, ts) if z.real > 0 else complex(math.log(abs(z)) / ts, 0)) for z in zs]
            return sorted(s, key=lambda w: (w.real, w.imag))

        for zs_a, zs_b in ((a.closed_loop_poles, b.closed_loop_poles), (a.model_poles, b.model_poles)):
            sa, sb = s_of(zs_a, spec.ts_s), s_of(zs_b, ts_new)
            # (double poles are ill-conditioned roots: 1e-4 rad/s is rounding, not design error)
            assert [x.real for x in sb] == pytest.approx([x.real for x in sa], abs=1e-4)
            assert [x.imag for x in sb] == pytest.approx([x.imag for x in sa], abs=1e-4)
        assert math.log(b.ndo_pole) / ts_new == pytest.approx(math.log(a.ndo_pole) / spec.ts_s)
        # the integrator stays at z = 1, and the static gain of G(z) is kept
        assert sum(b.precontroller_den) == pytest.approx(0.0, abs=1e-12)
        g_dc = lambda sp: sp.model_numerator / sum(sp.rho)  # noqa: E731
        assert g_dc(b.spec) == pytest.approx(g_dc(a.spec))


def test_rediscretization_round_trip() -> None:
    back = rediscretize(rediscretize(PAPER, 0.004), 0.001)
    assert back.rho == pytest.approx(PAPER.rho, abs=1e-12)
    assert back.closed_loop_den == pytest.approx(PAPER.closed_loop_den, abs=1e-12)
    assert back.ndo_gain == pytest.approx(PAPER.ndo_gain)
