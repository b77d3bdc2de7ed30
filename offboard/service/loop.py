"""The per-sample path: ATTITUDE → measurement (eq. 1⁻¹) → controller.step → encoder → datagram.

Driven by the autopilot's ATTITUDE stream: each new ATTITUDE is one sample. The command is
computed and sent inside the datagram callback, so the only latency is the controller step.
Against a lockstep plant (which advances one sample per setpoint and answers with ATTITUDE)
this is exactly the offline zero-order-hold loop. A repeated ATTITUDE (same time_boot_ms) that
arrives more than ``RESEND_AFTER_S`` after our last setpoint means the plant did not hear us
(a lockstep plant repeats its state after 0.2 s of silence): the last setpoint is sent again.
An earlier repeat crossed our setpoint in flight and is ignored — re-sending it would step a
lockstep plant twice. A setpoint that is only late (a stall longer than the plant's 0.2 s) looks
lost too: each setpoint is therefore stamped with the time_boot_ms of the ATTITUDE it answers,
and sim-bridge with SIM_LOCKSTEP_ACK = 1 answers a re-send of a setpoint it already applied
without applying it again.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from offboard.control.controller import AttitudeController, AttitudeMeasurement, ControlOutput
from offboard.control.kinematics import euler_rates_from_body_rates, largest_angle_rad
from offboard.control.model import Vec3
from offboard.link.mavlink import MAVLinkMessage
from offboard.link.session import AutopilotSession
from offboard.service.output import OutputEncoder

__all__ = ["ControlLoop", "LoopResult"]

log = logging.getLogger(__name__)

Recorder = Callable[[int, AttitudeMeasurement, ControlOutput], None]
KnownDisturbance = Callable[[float], Vec3]
RESEND_AFTER_S = 0.15


@dataclass(frozen=True, slots=True)
class LoopResult:
    samples: int
    resent: int
    invalid_samples: int
    diverged_at_s: float | None
    divergence_reason: str | None


def measurement_from_attitude(msg: MAVLinkMessage) -> AttitudeMeasurement:
    """ATTITUDE (#30): ZYX Euler angles and body rates → Euler angles and Euler rates (eq. 1 inverted)."""
    euler = (float(msg.roll), float(msg.pitch), float(msg.yaw))
    body = (float(msg.rollspeed), float(msg.pitchspeed), float(msg.yawspeed))
    try:
        rates = euler_rates_from_body_rates(euler, body)
    except ValueError:
        rates = (math.nan, math.nan, math.nan)  # gimbal lock: the controller refuses the sample
    return AttitudeMeasurement(euler, rates)


class ControlLoop:
    """Run ``controller`` for ``samples`` samples on the session's ATTITUDE stream."""

    def __init__(
        self,
        session: AutopilotSession,
        controller: AttitudeController,
        output: OutputEncoder,
        *,
        samples: int,
        reference_rad: Vec3 = (0.0, 0.0, 0.0),
        known_disturbance: KnownDisturbance | None = None,
        recorder: Recorder | None = None,
        divergence_deg: float = 90.0,
        bumpless: bool = False,
    ) -> None:
        self._session = session
        self._controller = controller
        self._output = output
        self._samples = samples
        self._reference = reference_rad
        self._known = known_disturbance
        self._recorder = recorder
        self._limit_rad = math.radians(divergence_deg)
        self._divergence_deg = divergence_deg
        self._bumpless = bumpless
        self._last_sent_s = 0.0
        self._k = 0
        self._last_time_ms: int | None = None
        self._last_msg: MAVLinkMessage | None = None
        self._resent = 0
        self._invalid = 0
        self._diverged: tuple[float, str] | None = None
        self._done: asyncio.Future[None] | None = None

    async def run(self, first_attitude: Callable[[], None] | None = None, timeout_s: float = 5.0) -> LoopResult:
        """Subscribe, optionally ask for the first ATTITUDE, and return when done or diverged.

        ``timeout_s``: the longest silence of the ATTITUDE stream tolerated before giving up.
        """
        self._done = asyncio.get_running_loop().create_future()
        unsubscribe = self._session.subscribe("ATTITUDE", self._on_attitude)
        try:
            if first_attitude is not None:
                first_attitude()
            last_k = -1
            while not self._done.done():
                try:
                    await asyncio.wait_for(asyncio.shield(self._done), timeout_s)
                except TimeoutError:
                    if self._k == last_k:
                        raise TimeoutError(
                            f"ATTITUDE stream silent for {timeout_s:g} s after {self._k} samples"
                        ) from None
                last_k = self._k
        finally:
            unsubscribe()
        div = self._diverged
        return LoopResult(self._k, self._resent, self._invalid, div[0] if div else None, div[1] if div else None)

    def _finish(self) -> None:
        if self._done is not None and not self._done.done():
            self._done.set_result(None)

    def _on_attitude(self, msg: MAVLinkMessage) -> None:
        if self._done is None or self._done.done():
            return
        try:
            self._sample(msg)
        except Exception as exc:  # a bug here must end the run with its cause, not stall it
            self._done.set_exception(exc)

    def _sample(self, msg: MAVLinkMessage) -> None:
        t_ms = int(msg.time_boot_ms)
        min_step_ms = 0.5 * self._controller.ts_s * 1000.0
        if self._last_time_ms is not None and t_ms - self._last_time_ms < min_step_ms:
            # not a new sample: a repeat (or a streamed ATTITUDE from inside the plant's sample)
            lost = time.monotonic() - self._last_sent_s > RESEND_AFTER_S
            if t_ms == self._last_time_ms and self._last_msg is not None and lost:
                self._session.send_to_autopilot(self._last_msg)  # our setpoint was lost: the plant is still waiting
                self._last_sent_s = time.monotonic()
                self._resent += 1
            return
        self._last_time_ms = t_ms
        k = self._k
        ts = self._controller.ts_s
        t = k * ts
        meas = measurement_from_attitude(msg)
        ang = meas.euler_rad
        if all(math.isfinite(a) for a in ang) and largest_angle_rad(ang) > self._limit_rad:
            self._diverged = (t, f"an angle left ±{self._divergence_deg:g}° at t = {t:.3f} s")
            self._finish()
            return
        if k == 0 and self._bumpless:
            self._controller.engage(meas)
        known = self._known(t) if self._known is not None else None
        out = self._controller.step(meas, self._reference, known)
        if not out.valid:
            self._invalid += 1
        out_msg = self._output.message(out.u, ang, t_ms * 1000, self._session.target)  # the state it answers
        self._session.send_to_autopilot(out_msg)
        self._last_sent_s = time.monotonic()
        self._last_msg = out_msg
        if self._recorder is not None:
            self._recorder(k, meas, out)
        self._k = k + 1
        if self._k >= self._samples:
            self._finish()
