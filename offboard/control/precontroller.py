"""The digital PI-like pre-controller G_P(z) = V(z)/E(z) (eqs. 27–29) with anti-windup.

Runtime form (partial fractions of the design, :class:`ControllerDesign`):

    v(k)   = K·(e(k) + c_int·I(k) + c_pole·P(k))
    I(k+1) = I(k) + e(k)              integrator, the pole at z = 1 (offset-free tracking)
    P(k+1) = p·P(k) + e(k)            the second pole, p = −(1 + α1)

so that V/E = K·[1 + c_int/(z − 1) + c_pole/(z − p)], identical to eq. (27)'s ratio of
polynomials. Keeping the integrator as its own state makes anti-windup exact: while the
channel is saturated, the integrator is not advanced in the direction that would deepen the
saturation (conditional integration, as PX4's rate controller does).
"""

from __future__ import annotations

from offboard.control.design import ControllerDesign
from offboard.control.model import Vec3

__all__ = ["PreController"]


class PreController:
    """Three-axis pre-controller sharing one design."""

    __slots__ = ("_c_int", "_c_pole", "_gain", "_int", "_lag", "_pole")

    def __init__(self, design: ControllerDesign) -> None:
        self._gain = design.precontroller_gain
        self._pole = design.precontroller_pole
        self._c_int = design.c_int
        self._c_pole = design.c_pole
        self._int = [0.0, 0.0, 0.0]
        self._lag = [0.0, 0.0, 0.0]

    @property
    def integrator(self) -> Vec3:
        i = self._int
        return (i[0], i[1], i[2])

    @property
    def integrator_gain(self) -> float:
        """∂v/∂I = K·c_int: how the integrator state moves v."""
        return self._gain * self._c_int

    def reset(self) -> None:
        self._int = [0.0, 0.0, 0.0]
        self._lag = [0.0, 0.0, 0.0]

    def preload(self, v_hold: Vec3) -> None:
        """Bumpless start: set the states as if the loop had long been at rest with v = ``v_hold``
        and zero error (I = v/(K·c_int), P = 0)."""
        ki = self._gain * self._c_int
        self._int = [v_hold[0] / ki, v_hold[1] / ki, v_hold[2] / ki]
        self._lag = [0.0, 0.0, 0.0]

    def match_output(self, error: Vec3, v: Vec3) -> None:
        """Set the integrator so that :meth:`output` gives ``v`` for ``error`` (bumpless transfer after a
        retune); the second pole's state is kept."""
        K, ci, cp = self._gain, self._c_int, self._c_pole
        for a in range(3):
            self._int[a] = (v[a] / K - error[a] - cp * self._lag[a]) / ci

    def output(self, error: Vec3) -> Vec3:
        """v(k) from e(k) and the current states (does not advance them)."""
        K, ci, cp = self._gain, self._c_int, self._c_pole
        i, p = self._int, self._lag
        return (
            K * (error[0] + ci * i[0] + cp * p[0]),
            K * (error[1] + ci * i[1] + cp * p[1]),
            K * (error[2] + ci * i[2] + cp * p[2]),
        )

    def advance(self, error: Vec3, hold_integrator: tuple[bool, bool, bool] = (False, False, False)) -> None:
        """Move the states to k+1; an axis with ``hold_integrator`` keeps I(k+1) = I(k)."""
        pole = self._pole
        for a in range(3):
            e = error[a]
            if not hold_integrator[a]:
                self._int[a] += e
            self._lag[a] = pole * self._lag[a] + e
