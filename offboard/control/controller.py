"""The per-sample attitude controller: NDO (13–14) → law (24) → saturation → pre-controller (27).

One :meth:`AttitudeController.step` per sample takes the measured Euler angles and Euler
rates at k and returns the three channel commands with the internals (v, d̂, saturation) for
logging. Pure: no I/O, no clock; the same object runs offline and in flight.

Causal state (docs/paper-decisions.md, D1): the model state x2(k) = Ξ(k+1) is predicted from
the measurement by eq. (12) read forward, x2 = Ξ(k) + T·Ξ̇(k); the NDO uses the outcome of
u(k−1) at sample k (see :mod:`offboard.control.ndo`); ``ndo_residual`` says whether it observes x2(k) so
(``"angle"``) or as x2(k−1) + T·Ξ̇(k), the rate equation alone (``"rate"``, D22).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal, NamedTuple

from offboard.control.attitude_filter import AttitudeFilter
from offboard.control.design import AxisDesigns, ControllerDesign
from offboard.control.errors import DesignError, ParameterError
from offboard.control.model import PlantModel, Vec3
from offboard.control.ndo import DisturbanceObserver
from offboard.control.notch import NotchFilter
from offboard.control.precontroller import PreController

__all__ = [
    "LAWS",
    "NDO_RESIDUALS",
    "AttitudeController",
    "AttitudeMeasurement",
    "ControlOutput",
    "Delays",
    "DisturbanceSource",
    "Law",
    "NdoResidual",
    "delays_of",
]

DisturbanceSource = Literal["ndo", "none", "known"]
Law = Literal["paper", "p", "autopilot"]
LAWS: tuple[Law, ...] = ("paper", "p", "autopilot")
NdoResidual = Literal["angle", "rate"]
NDO_RESIDUALS: tuple[NdoResidual, ...] = ("angle", "rate")
Delays = tuple[int, int, int]
_INF3: Vec3 = (math.inf, math.inf, math.inf)
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class AttitudeMeasurement:
    """What the controller needs per sample: ZYX Euler angles and Euler-angle rates at k.

    ``omega_r_rad_s`` is the residual rotor speed Ω_r of the gyroscopic term (0 if unknown).
    """

    euler_rad: Vec3
    euler_rate_rad_s: Vec3
    omega_r_rad_s: float = 0.0


class ControlOutput(NamedTuple):
    """One sample's command and internals. u: u2, u3 in N and u4 in N·m (Sec. II)."""

    u: Vec3  # applied, after saturation
    u_demand: Vec3  # what eq. (24) asked for
    v: Vec3  # pre-controller output, eq. (27)
    d_hat: Vec3  # disturbance used by the law, per-step units (T²·d̄)
    saturated: tuple[bool, bool, bool]
    error_rad: Vec3  # reference − measured angle
    valid: bool  # False: a non-finite input or output was replaced by a zero command


class AttitudeController:
    """Three-axis discrete NDO + I/O-linearizing controller of the paper.

    ``design``: one :class:`ControllerDesign` for all three axes (the paper's case) or an
    :class:`AxisDesigns`, one per axis (D16: a real autopilot's yaw loop is much slower than its roll loop).
    ``disturbance`` selects what the law uses for d̂: ``"ndo"`` (the paper's proposal),
    ``"none"`` (d̂ = 0, "without NDO") or ``"known"`` (the true disturbance is passed to
    :meth:`step`, "full information").
    """

    __slots__ = (
        "_b0",
        "_delay",
        "_design",
        "_filter",
        "_g",
        "_history",
        "_hold_zero",
        "_last_u",
        "_law",
        "_limits",
        "_match_u",
        "_model",
        "_ndo",
        "_ndo_residual",
        "_nmax",
        "_notch",
        "_p_gain",
        "_pre",
        "_rho",
        "_source",
        "_ts",
        "_u_limit",
    )

    def __init__(
        self,
        design: ControllerDesign | AxisDesigns,
        model: PlantModel,
        *,
        u_limit: Vec3 = _INF3,
        d_hat_bound_rad_s2: Vec3 = _INF3,
        disturbance: DisturbanceSource = "ndo",
        delay_samples: int | tuple[object, ...] = 0,  # as wide as delays_of checks (the compiled build)
        attitude_filter_s: float = 0.0,
        law: Law = "paper",
        p_gain: Vec3 = (0.0, 0.0, 0.0),
        attitude_bias: bool = True,
        ndo_residual: NdoResidual = "angle",
    ) -> None:
        """``law``: ``"paper"`` flies the NDO + I/O-linearizing law; the baselines it is compared with
        (:mod:`offboard.control.baseline`) fly through the same service: ``"p"``, u = K_p ⊙ (r − Ξ) (a
        classical proportional attitude loop on the rate setpoint), ``"autopilot"``, u = r (the reference
        angles sent as the setpoint: the autopilot's own attitude controller). Both clamp to ``u_limit``.
        ``delay_samples`` n > 0 (one for all axes, or roll, pitch, yaw): the command reaches the loop below
        n samples late (link + autopilot); the law then acts on the state predicted n samples ahead (a
        predictor, see :meth:`step`). ``attitude_filter_s`` > 0: the measured angles pass a complementary filter
        with that time constant before the law and the NDO see them (:mod:`offboard.control.attitude_filter`, D14);
        ``attitude_bias``: that filter also learns the reported rates' bias (False: it does not).
        ``ndo_residual``: what the NDO compares with its prediction, the new angle and rate (``"angle"``, D1 as
        the paper reproduction flies it) or the new rate alone (``"rate"``, D22: an estimator's angle
        corrections are not read as torque)."""
        designs = AxisDesigns.of(design)
        if abs(designs.ts_s - model.ts_s) > 1e-12 * designs.ts_s:
            raise DesignError(
                f"design is stated at T = {designs.ts_s} s but the model at {model.ts_s} s; "
                "re-discretize the design first (offboard.control.design.rediscretize)"
            )
        if any(not (lim > 0) for lim in u_limit):
            raise ParameterError(f"saturation limits must be > 0 (inf for none), got {u_limit!r}")
        if disturbance not in ("ndo", "none", "known"):
            raise ParameterError(f"disturbance source must be ndo, none or known, got {disturbance!r}")
        if ndo_residual not in NDO_RESIDUALS:
            raise ParameterError(f"ndo_residual must be one of {', '.join(NDO_RESIDUALS)}, got {ndo_residual!r}")
        if law not in LAWS:
            raise ParameterError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
        if law == "p" and not all(math.isfinite(k) and k > 0.0 for k in p_gain):
            raise ParameterError(f"the P law needs a finite gain > 0 per axis, got {p_gain!r}")
        self._law: Law = law
        self._ndo_residual: NdoResidual = ndo_residual
        self._p_gain: Vec3 = p_gain
        delays = delays_of(delay_samples)
        self._delay = delays
        self._nmax = max(delays)
        # the commands computed at k−nmax … k−1, oldest first (axis a's acting one is nmax − n_a from the left)
        self._history: deque[Vec3] = deque([(0.0, 0.0, 0.0)] * self._nmax)
        ts = designs.ts_s
        self._design = designs
        self._model = model
        self._ts = ts
        self._rho = tuple(d.spec.rho for d in designs.axes)
        b0 = [d.spec.model_numerator for d in designs.axes]
        self._b0: Vec3 = (b0[0], b0[1], b0[2])
        self._g = model.g
        self._u_limit = u_limit
        self._source = disturbance
        bound = tuple(b * ts * ts for b in d_hat_bound_rad_s2)
        gains = [d.spec.ndo_gain for d in designs.axes]
        self._ndo = DisturbanceObserver((gains[0], gains[1], gains[2]), bound)  # type: ignore[arg-type]
        notches = [(d.spec.ndo_notch_hz, d.spec.ndo_notch_bw_hz) for d in designs.axes]
        self._notch = NotchFilter((notches[0], notches[1], notches[2]), ts)  # on the d̂ the law uses (D21)
        self._pre = PreController(designs)
        self._hold_zero = (False, False, False)
        self._filter = AttitudeFilter(attitude_filter_s, ts, learn_bias=attitude_bias)
        self._last_u: Vec3 | None = None  # the last command applied (for a bumpless retune)
        self._match_u: Vec3 | None = None  # set by retuned(): the next step continues from this command
        self._limits = (u_limit, d_hat_bound_rad_s2, disturbance, delays, attitude_filter_s, attitude_bias,
                        ndo_residual)

    @property
    def law(self) -> Law:
        return self._law

    @property
    def p_gain(self) -> Vec3:
        return self._p_gain

    @property
    def design(self) -> AxisDesigns:
        return self._design

    @property
    def ts_s(self) -> float:
        return self._ts

    @property
    def precontroller(self) -> PreController:
        return self._pre

    @property
    def observer(self) -> DisturbanceObserver:
        return self._ndo

    @property
    def delay_samples(self) -> Delays:
        """The delay the predictor assumes per axis (roll, pitch, yaw), in samples."""
        return self._delay

    @property
    def disturbance(self) -> DisturbanceSource:
        return self._source

    @property
    def ndo_residual(self) -> NdoResidual:
        return self._ndo_residual

    @property
    def attitude_filter(self) -> AttitudeFilter:
        return self._filter

    def reset(self) -> None:
        """Zero the integrator, the pre-controller lag, the disturbance estimate, the pending commands
        and the attitude filter."""
        self._filter.reset()
        self._ndo.reset()
        self._notch.reset()
        self._pre.reset()
        self._history = deque([(0.0, 0.0, 0.0)] * self._nmax)
        self._last_u = None
        self._match_u = None

    def engage(self, meas: AttitudeMeasurement) -> None:
        """Bumpless start from the measured attitude (docs/paper-decisions.md, D7).

        Resets the NDO and preloads the pre-controller's integrator with the v that holds the
        current angles at rest under the linearized model: v_hold = (ρ1 + ρ2 + ρ3)·Ξ/b0. A
        reference step from there then follows G_C(z) = N_C/D_C(z), instead of the overshoot
        an integrator started at zero adds to the initial-condition response.
        """
        self._ndo.reset()
        self._notch.reset()
        self._filter.reset()
        ang = meas.euler_rad
        if not all(math.isfinite(a) for a in ang):
            self._pre.reset()
            return
        k = [sum(self._rho[a]) / self._b0[a] for a in range(3)]
        self._pre.preload((k[0] * ang[0], k[1] * ang[1], k[2] * ang[2]))
        if self._nmax:
            # The commands "already on their way" are the ones that hold this attitude at rest, u = (Ξ − f(Ξ, Ξ))/g:
            # zero rates under rates output, but the angles themselves under attitude output — zeros there are a
            # yaw setpoint of north, and the predictor flew the first sample 52° off on PX4 SIH (2026-12-21).
            f = self._model.f(ang, ang, meas.omega_r_rad_s)
            g = self._g
            rest = ((ang[0] - f[0]) / g[0], (ang[1] - f[1]) / g[1], (ang[2] - f[2]) / g[2])
            if all(math.isfinite(x) for x in rest):
                self._history = deque([rest] * self._nmax)

    def retuned(
        self,
        design: ControllerDesign | AxisDesigns | None = None,
        model: PlantModel | None = None,
        *,
        u_limit: Vec3 | None = None,
        d_hat_bound_rad_s2: Vec3 | None = None,
        disturbance: DisturbanceSource | None = None,
        delay_samples: int | tuple[object, ...] | None = None,
        attitude_filter_s: float | None = None,
        attitude_bias: bool | None = None,
        ndo_residual: NdoResidual | None = None,
    ) -> AttitudeController:
        """A controller with some of this one's design changed, taking over its state bumplessly.

        Built (and so checked) now; the caller swaps it in between two steps. It keeps the disturbance
        estimate and the NDO's pending prediction (the sampling time does not change in flight, so d̂'s
        per-step units carry over), the attitude filter and the commands on their way (the newest n of
        them for a new delay of n). At its first step it solves eq. (24) backwards for the v that gives
        the last command under the *new* law and model, and sets the pre-controller's integrator so that
        its output is that v: the command does not jump, whatever changed (bumpless transfer) — the NDO
        switched on or off included; the new dynamics take over from there. Unchanged arguments keep this
        controller's values.
        """
        design = design or self._design
        model = model or self._model
        old_lim, old_bound, old_src, old_delay, old_filter, old_bias, old_residual = self._limits
        new = AttitudeController(
            design,
            model,
            u_limit=old_lim if u_limit is None else u_limit,
            d_hat_bound_rad_s2=old_bound if d_hat_bound_rad_s2 is None else d_hat_bound_rad_s2,
            disturbance=old_src if disturbance is None else disturbance,
            delay_samples=old_delay if delay_samples is None else delay_samples,
            attitude_filter_s=old_filter if attitude_filter_s is None else attitude_filter_s,
            law=self._law,
            p_gain=self._p_gain,
            attitude_bias=old_bias if attitude_bias is None else attitude_bias,
            ndo_residual=old_residual if ndo_residual is None else ndo_residual,
        )
        if abs(new._ts - self._ts) > 1e-12 * self._ts:
            raise DesignError("the sampling time cannot change by a retune; build a new controller")
        new._ndo.take_state(self._ndo)
        new._notch.take_state(self._notch, new._ndo.estimate)
        new._filter.take_state(self._filter)
        old = list(self._history)
        n = new._nmax
        fill = old[0] if old else (self._last_u or (0.0, 0.0, 0.0))
        new._history = deque(([fill] * max(0, n - len(old)) + old)[-n:] if n else [])
        new._last_u = self._last_u
        new._match_u = self._last_u
        return new

    def step(
        self,
        meas: AttitudeMeasurement,
        reference_rad: Vec3 = (0.0, 0.0, 0.0),
        known_disturbance_rad_s2: Vec3 | None = None,
    ) -> ControlOutput:
        if self._law != "paper":
            return self._baseline(meas, reference_rad)
        ts = self._ts
        rate = meas.euler_rate_rad_s
        ang = self._filter.update(meas.euler_rad, rate)
        rate = self._filter.unbiased(rate)  # the reported rates' bias, as the filter estimates it (0 when off)
        # x1 = Ξ(k), relative to the reference on the circle so yaw never jumps by 2π.
        x1 = (
            reference_rad[0] + ((ang[0] - reference_rad[0] + math.pi) % _TWO_PI - math.pi),
            reference_rad[1] + ((ang[1] - reference_rad[1] + math.pi) % _TWO_PI - math.pi),
            reference_rad[2] + ((ang[2] - reference_rad[2] + math.pi) % _TWO_PI - math.pi),
        )
        x2 = (x1[0] + ts * rate[0], x1[1] + ts * rate[1], x1[2] + ts * rate[2])  # eq. (12)
        ang_wrapped = x1
        error = (reference_rad[0] - x1[0], reference_rad[1] - x1[1], reference_rad[2] - x1[2])
        # all finite: NaN and ±inf survive a sum; finite angles, rates and references cannot overflow it (a sum
        # that overflowed anyway would be refused as invalid: the safe side). One call per sample, not eight.
        if not math.isfinite(x2[0] + x2[1] + x2[2] + meas.omega_r_rad_s + reference_rad[0] + reference_rad[1]
                             + reference_rad[2]):
            return self._invalid(error)

        x2_meas = x2
        t_rate = (ts * rate[0], ts * rate[1], ts * rate[2]) if self._ndo_residual == "rate" else None
        d_ndo = self._ndo.update(x2, t_rate)
        if self._notch.active:  # run whatever the source: switched back on (NDO_ON), its state is current
            d_ndo = self._notch.update(d_ndo)
        if self._source == "ndo":
            d_hat = d_ndo
        elif self._source == "known":
            if known_disturbance_rad_s2 is None:
                raise ParameterError("disturbance='known' needs known_disturbance_rad_s2 at every step")
            t2 = ts * ts
            kd = known_disturbance_rad_s2
            d_hat = (kd[0] * t2, kd[1] * t2, kd[2] * t2)
        else:
            d_hat = (0.0, 0.0, 0.0)

        f = self._model.f(x1, x2, meas.omega_r_rad_s)
        f_meas = f
        nmax = self._nmax
        hist = self._history
        if nmax:
            # Predictor: the command computed now acts n_a samples from now on axis a, so the law (24) and the
            # pre-controller act on Ξ(k+n_a), Ξ(k+n_a+1), propagated from the measurement through the model with
            # the commands already on their way (and d̂); the NDO keeps comparing the measurement with the
            # command that is acting now (computed n_a samples ago). An axis already predicted far enough holds
            # its newest command for the others (it matters only where the model couples the axes).
            n = self._delay
            g0 = self._g
            p1, p2, pf = list(x1), list(x2), list(f)
            for j in range(nmax):
                u_j = [hist[nmax - n[a] + j][a] if j < n[a] else hist[-1][a] for a in range(3)]
                x1, x2 = x2, (
                    f[0] + g0[0] * u_j[0] + d_hat[0],
                    f[1] + g0[1] * u_j[1] + d_hat[1],
                    f[2] + g0[2] * u_j[2] + d_hat[2],
                )
                f = self._model.f(x1, x2, meas.omega_r_rad_s)
                for a in range(3):
                    if n[a] == j + 1:
                        p1[a], p2[a], pf[a] = x1[a], x2[a], f[a]
            x1, x2, f = (p1[0], p1[1], p1[2]), (p2[0], p2[1], p2[2]), (pf[0], pf[1], pf[2])
            error = (reference_rad[0] - x1[0], reference_rad[1] - x1[1], reference_rad[2] - x1[2])
        rho = self._rho
        b0 = self._b0
        g = self._g
        if self._match_u is not None:  # first step after a retune: continue from the last command
            um = self._match_u
            self._match_u = None
            v_match = tuple(
                (um[a] * g[a] * rho[a][0] + rho[a][0] * (f[a] + d_hat[a]) + rho[a][1] * x2[a] + rho[a][2] * x1[a])
                / b0[a] for a in range(3)
            )
            if all(math.isfinite(x) for x in v_match):
                self._pre.match_output(error, (v_match[0], v_match[1], v_match[2]))
        v = self._pre.output(error)
        lim = self._u_limit
        u_dem = [0.0, 0.0, 0.0]
        u = [0.0, 0.0, 0.0]
        sat = [False, False, False]
        hold = [False, False, False]
        ki = self._pre.integrator_gain  # ∂v/∂I per axis
        for a in range(3):
            r1, r2, r3 = rho[a]
            # eq. (24)
            ud = (b0[a] * v[a] - r1 * (f[a] + d_hat[a]) - r2 * x2[a] - r3 * x1[a]) / (g[a] * r1)
            u_dem[a] = ud
            la = lim[a]
            if ud > la:
                u[a] = la
                sat[a] = True
            elif ud < -la:
                u[a] = -la
                sat[a] = True
            else:
                u[a] = ud
            if sat[a]:
                # Anti-windup: do not integrate in the direction that deepens the saturation.
                du_di = ki[a] * b0[a] / (g[a] * r1)
                hold[a] = du_di * error[a] * ud > 0.0
        if not (math.isfinite(u_dem[0]) and math.isfinite(u_dem[1]) and math.isfinite(u_dem[2])):
            return self._invalid(error)
        u_applied = (u[0], u[1], u[2])
        self._last_u = u_applied
        if nmax:
            n = self._delay
            acting = tuple(u_applied[a] if n[a] == 0 else hist[nmax - n[a]][a] for a in range(3))
            hist.append(u_applied)
            hist.popleft()
            self._ndo.record(f_meas, g, (acting[0], acting[1], acting[2]), x2_meas)  # what acts on the vehicle now
            measured_error = (reference_rad[0] - ang_wrapped[0], reference_rad[1] - ang_wrapped[1],
                              reference_rad[2] - ang_wrapped[2])
        else:
            self._ndo.record(f, g, u_applied, x2_meas)
            measured_error = error
        self._pre.advance(error, (hold[0], hold[1], hold[2]))
        return ControlOutput(
            u_applied,
            (u_dem[0], u_dem[1], u_dem[2]),
            v,
            d_hat,
            (sat[0], sat[1], sat[2]),
            measured_error,
            True,
        )

    def _baseline(self, meas: AttitudeMeasurement, reference_rad: Vec3) -> ControlOutput:
        """The baselines (``law`` "p" or "autopilot"): no model, no observer, the raw measurement."""
        ang = meas.euler_rad
        error = (
            (reference_rad[0] - ang[0] + math.pi) % _TWO_PI - math.pi,
            (reference_rad[1] - ang[1] + math.pi) % _TWO_PI - math.pi,
            (reference_rad[2] - ang[2] + math.pi) % _TWO_PI - math.pi,
        )
        if not math.isfinite(error[0] + error[1] + error[2]):
            return self._invalid(error)
        k = self._p_gain
        dem = ((k[0] * error[0], k[1] * error[1], k[2] * error[2]) if self._law == "p" else reference_rad)
        lim = self._u_limit
        u = [0.0, 0.0, 0.0]
        sat = [False, False, False]
        for a in range(3):
            u[a] = max(-lim[a], min(lim[a], dem[a]))
            sat[a] = u[a] != dem[a]
        applied = (u[0], u[1], u[2])
        self._last_u = applied
        zero = (0.0, 0.0, 0.0)
        return ControlOutput(applied, dem, zero, zero, (sat[0], sat[1], sat[2]), error, True)

    def _invalid(self, error: Vec3) -> ControlOutput:
        zero = (0.0, 0.0, 0.0)
        self._ndo.forget()
        return ControlOutput(zero, zero, zero, self._ndo.estimate, self._hold_zero, error, False)


def delays_of(value: int | tuple[object, ...]) -> Delays:
    """One delay for all axes or (roll, pitch, yaw), whole samples 0..100; ParameterError otherwise."""
    vals = (value, value, value) if isinstance(value, int) and not isinstance(value, bool) else value
    ints = [n for n in vals if isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= 100] \
        if isinstance(vals, tuple) and len(vals) == 3 else []
    if len(ints) != 3:
        raise ParameterError(f"delay must be 0..100 whole samples (one, or roll, pitch, yaw), got {value!r}")
    return (ints[0], ints[1], ints[2])
