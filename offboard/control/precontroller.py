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

from offboard.control.design import AxisDesigns, ControllerDesign
from offboard.control.model import Vec3

__all__ = ["PreController"]


def _v3(x: list[float]) -> Vec3:
    return (x[0], x[1], x[2])


class PreController:
    """Three-axis pre-controller, one design per axis (a single design: the same on all three)."""

    __slots__ = ("_c_int", "_c_pole", "_gain", "_int", "_lag", "_pole")

    def __init__(self, design: ControllerDesign | AxisDesigns) -> None:
        axes = AxisDesigns.of(design).axes
        self._gain = [d.precontroller_gain for d in axes]
        self._pole = [d.precontroller_pole for d in axes]
        self._c_int = [d.c_int for d in axes]
        self._c_pole = [d.c_pole for d in axes]
        self._int = [0.0, 0.0, 0.0]
        self._lag = [0.0, 0.0, 0.0]

    @property
    def integrator(self) -> Vec3:
        return _v3(self._int)

    @property
    def integrator_gain(self) -> Vec3:
        """∂v/∂I = K·c_int per axis: how the integrator state moves v."""
        g, c = self._gain, self._c_int
        return (g[0] * c[0], g[1] * c[1], g[2] * c[2])

    def reset(self) -> None:
        self._int = [0.0, 0.0, 0.0]
        self._lag = [0.0, 0.0, 0.0]

    def preload(self, v_hold: Vec3) -> None:
        """Bumpless start: set the states as if the loop had long been at rest with v = ``v_hold``
        and zero error (I = v/(K·c_int), P = 0)."""
        ki = self.integrator_gain
        self._int = [v_hold[0] / ki[0], v_hold[1] / ki[1], v_hold[2] / ki[2]]
        self._lag = [0.0, 0.0, 0.0]

    def match_output(self, error: Vec3, v: Vec3) -> None:
        """Set the integrator so that :meth:`output` gives ``v`` for ``error`` (bumpless transfer after a
        retune); the second pole's state is kept."""
        K, ci, cp = self._gain, self._c_int, self._c_pole
        for a in range(3):
            self._int[a] = (v[a] / K[a] - error[a] - cp[a] * self._lag[a]) / ci[a]

    def output(self, error: Vec3) -> Vec3:
        """v(k) from e(k) and the current states (does not advance them)."""
        K, ci, cp = self._gain, self._c_int, self._c_pole
        i, p = self._int, self._lag
        return (
            K[0] * (error[0] + ci[0] * i[0] + cp[0] * p[0]),
            K[1] * (error[1] + ci[1] * i[1] + cp[1] * p[1]),
            K[2] * (error[2] + ci[2] * i[2] + cp[2] * p[2]),
        )

    def advance(self, error: Vec3, hold_integrator: tuple[bool, bool, bool] = (False, False, False)) -> None:
        """Move the states to k+1; an axis with ``hold_integrator`` keeps I(k+1) = I(k)."""
        pole = self._pole
        for a in range(3):
            e = error[a]
            if not hold_integrator[a]:
                self._int[a] += e
            self._lag[a] = pole[a] * self._lag[a] + e
