"""The flight loop: each ATTITUDE from the vehicle is answered at once by one setpoint computed from it.

Runs inside the datagram callback (no timer between a sample and its answer), so the vehicle's
stream is the clock and our stream is the deadman: no ATTITUDE, no setpoint, and the autopilot's
own offboard-loss failsafe takes over. What each sample does is decided by its ``time_boot_ms``
(:class:`~offboard.service.timing.SampleClock`) and by whether the service is in control:

* **standby** (not in control; PX4 only, since PX4 refuses OFFBOARD without a stream): a level
  attitude setpoint at the current heading with the vertical loop's thrust — what PX4 flies in
  the second between a pilot's switch to OFFBOARD and our seeing it in HEARTBEAT;
* **in control**: NDO + law (24) + pre-controller, the axes not flown by the law held (zero rate /
  level / the heading held at engage), the thrust from the vertical loop;
* **invalid sample** (non-finite, gimbal lock): the last valid command's meaning is held (rates:
  zero body rates, i.e. hold the attitude; attitude and actuator: the last valid setpoint) and the
  controller is reset when valid samples return;
* **taking off**: until the vehicle is ``LIFT_OFF_M`` above where it started, the controller is
  re-engaged every sample, so its integrator and observer do not wind up against the ground;
* **out of the envelope** (tilt or rate) or **diverged**: the supervisor is told (``on_trip``) and
  the sample is answered with the standby setpoint until it hands the vehicle back.

Nothing non-finite or out of limits is ever sent: the encoders clamp, and this loop checks.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from offboard.control.controller import AttitudeController, AttitudeMeasurement
from offboard.control.kinematics import euler_rates_from_body_rates
from offboard.control.model import Vec3
from offboard.link.frames import quat_from_euler
from offboard.link.mavlink import AttitudeFields, MAVLinkMessage, attitude_of
from offboard.service.modes import OutputSetup
from offboard.service.oscillation import OscillationWatch
from offboard.service.output import (
    ATTITUDE_IGNORE,
    NO_ROTATION,
    RATES_IGNORE,
    ZERO_RATES,
    AttitudeOutput,
    AttitudeTarget,
    RatesOutput,
    attitude_target_message,
)
from offboard.service.reference import Reference
from offboard.service.timing import SampleClock
from offboard.service.vertical import VerticalLoop

__all__ = ["Envelope", "FlightLoop", "FlightStats", "StepRecord"]

log = logging.getLogger(__name__)

LIFT_OFF_M = 0.3  # during a take-off, below this height above the start the controller is held reset
_ALL_AXES = (True, True, True)
GIMBAL_LIMIT_RAD = math.radians(85.0)  # |pitch| beyond this: eq. (1) is ill-conditioned, refuse the sample
Trip = Callable[[str], None]
Send = Callable[[MAVLinkMessage], None]
SendAttitudeTarget = Callable[[int, int, tuple[float, float, float, float], Vec3, float], None]
Excitation = Callable[[float], float | None]  # s since it started → the excited axis' setpoint, None = done
ExcitationLog = list[tuple[int, float, float]]  # (time_boot_ms, setpoint sent, response measured)


@dataclass(frozen=True, slots=True)
class Envelope:
    """Where the service flies; outside it, it hands the vehicle back."""

    max_tilt_rad: float = math.radians(45.0)
    max_rate_rad_s: float = math.radians(250.0)
    divergence_error_rad: float = math.radians(30.0)  # |reference − angle| on a flown axis


class StepRecord(NamedTuple):
    """One control step's internals, for telemetry (all rad, rad/s or the mode's units; d̂ in rad/s²)."""

    t_ms: int
    reference: Vec3
    error: Vec3
    v: Vec3
    d_hat: Vec3
    u: Vec3
    saturated: tuple[bool, bool, bool]
    latency_s: float


class StepSink(Protocol):
    """Where a control step's internals go (telemetry): asked first, so a step it skips costs nothing."""

    def due(self, t_ms: int) -> bool: ...

    def on_step(self, rec: StepRecord) -> None: ...


@dataclass(slots=True)
class FlightStats:
    samples: int = 0
    answered: int = 0
    controlled: int = 0
    standby: int = 0
    early: int = 0
    invalid: int = 0
    ignored: int = 0
    gaps: int = 0
    reboots: int = 0
    errors: int = 0
    last_latency_s: float = 0.0
    max_latency_s: float = 0.0


def _finite6(att: AttitudeFields) -> bool:
    """ATTITUDE's six angles and rates all finite (one isfinite on their sum: NaN and ±inf propagate, and
    float32 fields cannot overflow a double's sum; a sum that overflows anyway is refused, which is safe)."""
    return math.isfinite(att[1] + att[2] + att[3] + att[4] + att[5] + att[6])


class FlightLoop:
    def __init__(
        self,
        setup: OutputSetup,
        controller: AttitudeController,
        vertical: VerticalLoop,
        reference: Reference,
        *,
        send: Send,
        target: Callable[[], tuple[int, int]],
        send_attitude_target: SendAttitudeTarget | None = None,
        axes: tuple[bool, bool, bool] = (True, True, True),
        envelope: Envelope | None = None,
        standby: bool = True,
        on_trip: Trip | None = None,
        link_losses: Callable[[], int] | None = None,
    ) -> None:
        self.setup = setup
        self.controller = controller
        self.vertical = vertical
        self.reference = reference
        self.axes = axes
        self.envelope = envelope or Envelope()
        self.standby_enabled = standby
        self._send = send
        self._target = target
        self._send_attitude_target = send_attitude_target  # (time_boot_ms, type_mask, q, rates, thrust): packed
        self._on_trip = on_trip
        self.clock = SampleClock(controller.ts_s)
        self._link_losses = link_losses  # the link's count of the autopilot's frames lost (sequence gaps)
        self._losses_seen = 0
        self.stats = FlightStats()
        self.in_control = False
        self.tripped: str | None = None
        self._engage_ms: int | None = None
        self._heading = 0.0
        self._last_u: Vec3 | None = None
        self._last_msg: MAVLinkMessage | None = None
        self._last_setpoint: AttitudeTarget | None = None  # the last valid answer, when packed without a message
        self._last_thrust = vertical.hover_thrust
        self._needs_reset = True
        self._climb_to_m: float | None = None
        self._on_ground_below_m: float | None = None
        self._excitation: tuple[int, Excitation, ExcitationLog, Callable[[], None]] | None = None
        self._excite_ms: int | None = None
        self.last_sample_monotonic = -math.inf
        self.reference_offset: Vec3 = (0.0, 0.0, 0.0)  # added to the reference (live tuning: REF_*)
        self.telemetry: StepSink | None = None  # controller internals, built only for the steps it wants
        self._staged: tuple[OutputSetup, Callable[[AttitudeController], AttitudeController]] | None = None
        self.retunes = 0
        self.oscillation = OscillationWatch()  # every axis, yaw included: a limit cycle is a trip
        # each controlled sample's error of the autopilot's ATTITUDE (reference − angle, rad; yaw wrapped),
        # for a mission that measures the hold (identify's still-air check)
        self.error_tap: Callable[[int, Vec3], None] | None = None

    # -- supervisor's side ------------------------------------------------------------------
    def take_control(self, climb_to_m: float | None = None) -> None:
        """Engage bumplessly at the next sample (integrator preloaded, NDO reset, heading held); hold the
        altitude of that sample, or climb to ``climb_to_m`` (m up, LOCAL_POSITION_NED's origin)."""
        self._climb_to_m = climb_to_m
        self.in_control = True
        self.tripped = None
        self._needs_reset = True
        self._engage_ms = None

    def release(self) -> None:
        """Stop flying the law (the vehicle left the mode, or we hand it back); state is reset."""
        self.in_control = False
        self._excitation = None
        self._needs_reset = True
        self._last_u = None
        self.controller.reset()

    def excite(self, axis: int, signal: Excitation, log: ExcitationLog, on_done: Callable[[], None]) -> None:
        """Identification (``offboard identify``): instead of the law, fly ``signal`` on ``axis`` — a body rate
        (rates output) or an angle offset from level / the held heading (attitude output), the other axes
        held at zero rate / level — logging what was sent and what the vehicle did, until ``signal`` says
        None; then the law holds the vehicle again (reset) and ``on_done`` is called."""
        self._excitation = (axis, signal, log, on_done)
        self._excite_ms = None

    def replace_controller(self, setup: OutputSetup, controller: AttitudeController) -> None:
        """A new design (the rate flown changed); only while not in control."""
        if self.in_control:
            raise RuntimeError("the design cannot change while in control")
        self.setup = setup
        self.controller = controller
        self.clock.period_s = controller.ts_s
        self._needs_reset = True

    def stage(self, setup: OutputSetup, recipe: Callable[[AttitudeController], AttitudeController]) -> None:
        """A live retune: at the start of the next sample (between two control steps) the controller
        becomes ``recipe(controller)``, which continues bumplessly from the one flying."""
        self._staged = (setup, recipe)

    # -- the per-sample path ----------------------------------------------------------------
    def on_attitude(self, msg: MAVLinkMessage) -> None:
        """One ATTITUDE message (#30)."""
        self.on_sample(attitude_of(msg))

    def on_sample(self, att: AttitudeFields) -> None:
        """One ATTITUDE as its fields (what the session's fast lane delivers)."""
        t0 = time.perf_counter()
        try:
            self._sample(att)
        except Exception:  # never crash in flight: count it, tell the supervisor, keep answering
            self.stats.errors += 1
            log.exception("flight loop: sample failed")
            self._trip("an exception in the control loop")
        dt = time.perf_counter() - t0
        st = self.stats
        st.last_latency_s = dt
        st.max_latency_s = max(st.max_latency_s, dt)

    def _sample(self, att: AttitudeFields) -> None:
        st = self.stats
        st.samples += 1
        t_ms = att[0]
        lost = 0
        if self._link_losses is not None:
            n = self._link_losses()
            lost, self._losses_seen = n - self._losses_seen, n
        kind = self.clock.classify(t_ms, lost)  # the clock counts the kinds
        if kind in ("duplicate", "late"):
            st.ignored += 1
            return
        if self._staged is not None:
            setup, recipe = self._staged
            self._staged = None
            self.controller = recipe(self.controller)
            self.setup = setup
            self.retunes += 1
        self.last_sample_monotonic = time.monotonic()
        if kind == "reboot":
            st.reboots += 1
            self._needs_reset = True
            self._engage_ms = None
        euler = (att[1], att[2], att[3])
        body = (att[4], att[5], att[6])
        now_s = t_ms / 1000.0
        valid = _finite6(att) and abs(euler[1]) < GIMBAL_LIMIT_RAD
        if not self.in_control or self.tripped is not None:
            if valid and self.standby_enabled:
                self._send_standby(euler, now_s, t_ms)
            return
        if not valid:
            st.invalid += 1
            self._needs_reset = True
            self._send_hold(t_ms)
            return
        env = self.envelope
        # tilt (the angle between body z and the vertical) = acos(cos φ cos θ): compared through its cosine
        tilted = math.cos(euler[0]) * math.cos(euler[1]) < math.cos(env.max_tilt_rad)
        lim = env.max_rate_rad_s
        if tilted or abs(body[0]) > lim or abs(body[1]) > lim or abs(body[2]) > lim:
            tilt = math.acos(max(-1.0, min(1.0, math.cos(euler[0]) * math.cos(euler[1]))))
            self._trip(
                f"left the envelope (tilt {math.degrees(tilt):.1f}° > {math.degrees(env.max_tilt_rad):.0f}°"
                if tilted
                else f"left the envelope (body rate > {math.degrees(lim):.0f}°/s"
            )
            self._send_standby(euler, now_s, t_ms)
            return
        meas = AttitudeMeasurement(euler, euler_rates_from_body_rates(euler, body))
        if self._on_ground_below_m is not None:  # taking off: no integrating against the ground
            if self.vertical.altitude_m < self._on_ground_below_m:
                self._needs_reset = True
            else:
                self._on_ground_below_m = None
        if self._needs_reset or self._engage_ms is None:
            self._engage(meas, t_ms, now_s)
        if self._excitation is not None:  # a function of time: an early sample gets its value too
            self._send_excitation(euler, body, now_s, t_ms)
            return
        elif kind == "early":
            st.early += 1
            self._send_u(self._last_u or (0.0, 0.0, 0.0), euler, now_s, t_ms)
            return
        elif kind == "gap":
            st.gaps += 1
            self.controller.observer.forget()  # the last prediction was for one period, not this gap
        assert self._engage_ms is not None
        t_rel = (t_ms - self._engage_ms) / 1000.0
        ref = self.reference.at(t_rel, self._heading)
        off = self.reference_offset
        if off != (0.0, 0.0, 0.0):
            ref = (ref[0] + off[0], ref[1] + off[1], math.remainder(ref[2] + off[2], 2.0 * math.pi))
        out = self.controller.step(meas, ref)
        if not out.valid:
            st.invalid += 1
            self._needs_reset = True
            self._send_hold(t_ms)
            return
        u = self._mask_axes(out.u)
        err, ax = out.error_rad, self.axes
        worst = max(abs(err[0]) if ax[0] else 0.0, abs(err[1]) if ax[1] else 0.0, abs(err[2]) if ax[2] else 0.0)
        if worst > env.divergence_error_rad:
            self._trip(f"diverged (attitude error {math.degrees(worst):.1f}° on a flown axis)")
        sines = self.reference.sines  # an axis asked to follow a sine has a periodic error of its own: not watched
        if sines:
            on_sine = {sn.axis for sn in sines}
            w = (ax[0] and 0 not in on_sine, ax[1] and 1 not in on_sine, ax[2] and 2 not in on_sine)
        else:
            w = ax
        osc = self.oscillation.update(now_s, (err[0] if w[0] else 0.0, err[1] if w[1] else 0.0,
                                              err[2] if w[2] else 0.0))
        if osc is not None:
            self._trip(osc.describe())
        st.controlled += 1
        self._send_u(u, euler, now_s, t_ms)
        if self.error_tap is not None:
            yaw_err = math.remainder(ref[2] - euler[2], 2.0 * math.pi)
            self.error_tap(t_ms, (ref[0] - euler[0], ref[1] - euler[1], yaw_err))
        sink = self.telemetry
        if sink is not None and sink.due(t_ms):
            t2 = self.controller.ts_s ** 2
            d = out.d_hat
            sink.on_step(StepRecord(t_ms, ref, out.error_rad, out.v, (d[0] / t2, d[1] / t2, d[2] / t2), u,
                                    out.saturated, self.stats.last_latency_s))

    # -- helpers ----------------------------------------------------------------------------
    def _engage(self, meas: AttitudeMeasurement, t_ms: int, now_s: float) -> None:
        if self._engage_ms is None:  # a new engagement, not a recovery: hold this heading and altitude
            self._heading = meas.euler_rad[2]
            self.vertical.hold_here(now_s)
            if self._climb_to_m is not None:
                self.vertical.climb_to(self._climb_to_m)
                alt = self.vertical.altitude_m
                self._on_ground_below_m = alt + LIFT_OFF_M if math.isfinite(alt) else None
                self._climb_to_m = None
            self._engage_ms = t_ms
            self.oscillation.reset()
        self.controller.reset()
        self.controller.engage(meas)
        self._needs_reset = False

    def _send_excitation(self, euler: Vec3, body: Vec3, now_s: float, t_ms: int) -> None:
        assert self._excitation is not None
        axis, signal, log, on_done = self._excitation
        if self._excite_ms is None:
            self._excite_ms = t_ms
        value = signal((t_ms - self._excite_ms) / 1000.0)
        if value is None:
            self._excitation = None
            self._needs_reset = True  # the law takes over from here, bumplessly
            on_done()
            return
        thrust = self._thrust(euler, now_s)
        if self.setup.name == "attitude":
            sp = [0.0, 0.0, self._heading]
            sp[axis] += value
            lim = self.setup.encoder.tilt_limit_rad if isinstance(self.setup.encoder, AttitudeOutput) else 0.6
            q = quat_from_euler(max(-lim, min(lim, sp[0])), max(-lim, min(lim, sp[1])), sp[2])
            target = AttitudeTarget(RATES_IGNORE, q, ZERO_RATES, thrust)
            y = euler[axis] if axis < 2 else math.remainder(euler[2] - self._heading, 2.0 * math.pi)
        else:
            lim = self.setup.u_limit[axis]
            rates = [0.0, 0.0, 0.0]
            rates[axis] = max(-lim, min(lim, value))
            target = AttitudeTarget(ATTITUDE_IGNORE, NO_ROTATION, (rates[0], rates[1], rates[2]), thrust)
            value, y = rates[axis], body[axis]
        log.append((t_ms, value, y))
        self._send_target(t_ms, target)
        self.stats.answered += 1

    def _mask_axes(self, u: Vec3) -> Vec3:
        """Axes the law does not fly: rates → 0 rate; attitude → level / held heading; actuator → 0."""
        if self.axes == _ALL_AXES:
            return u
        name = self.setup.name
        hold = (0.0, 0.0, self._heading) if name == "attitude" else (0.0, 0.0, 0.0)
        return (
            u[0] if self.axes[0] else hold[0],
            u[1] if self.axes[1] else hold[1],
            u[2] if self.axes[2] else hold[2],
        )

    def _thrust(self, euler: Vec3, now_s: float) -> float:
        t = self.vertical.thrust(euler, now_s)
        self._last_thrust = t
        return t

    def _send_u(self, u: Vec3, euler: Vec3, now_s: float, t_ms: int) -> None:
        thrust = self._thrust(euler, now_s)
        enc = self.setup.encoder
        self._last_u = u
        if isinstance(enc, RatesOutput | AttitudeOutput):
            sp = enc.setpoint(u, euler, thrust)
            self._last_setpoint = sp
            self._send_target(t_ms, sp)
        else:
            msg = enc.message(u, euler, t_ms * 1000, self._target(), thrust)
            self._last_msg = msg
            self._send(msg)
        self.stats.answered += 1

    def _send_target(self, t_ms: int, sp: AttitudeTarget) -> None:
        """SET_ATTITUDE_TARGET: packed straight to bytes where the session can (``send_attitude_target``)."""
        fast = self._send_attitude_target
        if fast is not None:
            fast(t_ms & 0xFFFFFFFF, sp.type_mask, sp.q, sp.rates, sp.thrust)
            return
        self._send(attitude_target_message(sp, (t_ms & 0xFFFFFFFF) * 1000, self._target()))

    def _send_hold(self, t_ms: int) -> None:
        """An invalid sample: keep the last valid command's meaning (rates: zero rates; attitude: the last
        setpoint, stamped with this sample; actuator: the last message)."""
        name = self.setup.name
        if name == "attitude" and self._last_setpoint is not None:
            self._send_target(t_ms, self._last_setpoint)
        elif name == "actuator" and self._last_msg is not None:
            self._send(self._last_msg)
        else:
            self._send_target(t_ms, AttitudeTarget(ATTITUDE_IGNORE, NO_ROTATION, ZERO_RATES, self._last_thrust))
        self.stats.answered += 1

    def _send_standby(self, euler: Vec3, now_s: float, t_ms: int) -> None:
        if not self.in_control:
            self.vertical.hold_here(now_s)  # so a switch to OFFBOARD holds this altitude
        thrust = self._thrust(euler, now_s)
        self._send_target(t_ms, AttitudeTarget(RATES_IGNORE, quat_from_euler(0.0, 0.0, euler[2]), ZERO_RATES, thrust))
        self.stats.standby += 1
        self.stats.answered += 1

    def _trip(self, why: str) -> None:
        if self.tripped is None and self.in_control:
            self.tripped = why
            log.warning("hand-back requested: %s", why)
            if self._on_trip is not None:
                self._on_trip(why)
