"""The paper's Sec. VI experiment in loopback: the controller flies the bundled plant over MAVLink.

The same three variants as ``offboard simulate``, but every sample crosses real UDP sockets on
127.0.0.1 as MAVLink 2 bytes: sim-bridge (``--lockstep``, PX4- or ArduPilot-like) sends
ATTITUDE, the controller answers — with SET_ACTUATOR_CONTROL_TARGET (``actuator``, the paper's
torque loop), or through the autopilot's own loops with body-rate or attitude setpoints
(``rates`` / ``attitude``, :class:`OutputMode`) — and the plant advances one sample.
Everything the run depends on is set over MAVLink parameters (vehicle, limits, initial state,
disturbance, sampling time), so it also runs against a bridge started by hand (``connect``).
Per variant: disarm, reset the plant, stream setpoints, enter OFFBOARD / GUIDED (confirmed from
HEARTBEAT), arm — the disturbance clock starts at arming, the offline run's t = 0.

What differs from the offline run, on purpose (it is what a real link has): float32 fields,
body rates converted back to Euler rates (eq. 1), and no Ω_r (MAVLink does not carry it, so
the controller's gyroscopic term uses Ω_r = 0).
"""

from __future__ import annotations

import asyncio
import logging
import math
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from offboard.control.controller import AttitudeController, AttitudeMeasurement, ControlOutput
from offboard.control.design import AxisDesigns
from offboard.control.errors import ControlError
from offboard.control.model import Vec3
from offboard.control.params import InnerLoopConfig, ParamSet
from offboard.experiments.experiment import ExperimentResult, run_experiment
from offboard.experiments.runner import VARIANTS, Trace, TraceRecorder
from offboard.experiments.scenario import Scenario
from offboard.link.flavours import AP_GUID_OPTIONS_THRUST, flavour_spec
from offboard.link.frames import ned_from_paper
from offboard.link.mavlink import mavlink
from offboard.link.session import AutopilotSession, LinkTimeoutError
from offboard.service.loop import ControlLoop
from offboard.service.modes import OUTPUT_MODES, output_setup
from offboard.service.output import OutputEncoder
from sim_bridge.disturbance import to_angular_acceleration

__all__ = ["LoopbackError", "LoopbackStats", "OutputMode", "compare_with_offline", "run_loopback"]

log = logging.getLogger(__name__)

M = mavlink
UNSATURATED_U_SCALE = 1e6  # SIM_U_MAX when the scenario has no limit (the largest the plant accepts)
_DIST_TYPE = {"zero": 0, "paper": 2}
_DIST_UNIT = {"torque": 0, "acceleration": 1, "channel": 2}
TILT_LIMIT_RAD = math.radians(45.0)  # attitude mode: the largest roll/pitch setpoint sent
INNER_LOOP_HZ = 500.0  # the bundled autopilot's attitude/rate loops in rates mode, like PX4's
RATE_LIMIT_RAD_S = 3.5  # SIM_RATE_MAX: the autopilot clamps body-rate setpoints here
LOSSY_LINK_RETRIES = 10


@dataclass(frozen=True, slots=True)
class OutputMode:
    """How the controller commands the vehicle: ``actuator`` (torque channels, the paper) or ``rates``."""

    name: str = "actuator"
    tau_s: float = 0.05  # rates, attitude: the rate loop's time constant (1/SIM_RATE_P = 1/20 s here)
    att_gain: float = 6.0  # attitude: the autopilot's attitude P gain (SIM_ATT_P; PX4 MC_ROLL_P is 6.5)

    @property
    def inner_loop(self) -> InnerLoopConfig:
        """The bundled autopilot's loops as the controller models them (attitude: ω_n² = K_a/τ, 2ζω_n = 1/τ)."""
        return InnerLoopConfig.from_tau_and_gain(
            self.tau_s, self.att_gain, rate_limit_rad_s=RATE_LIMIT_RAD_S, tilt_limit_rad=TILT_LIMIT_RAD
        )

    def __post_init__(self) -> None:
        if self.name not in OUTPUT_MODES:
            raise LoopbackError(f"output mode must be one of {', '.join(OUTPUT_MODES)}, got {self.name!r}")
        if not (math.isfinite(self.tau_s) and self.tau_s > 0):
            raise LoopbackError(f"rate-loop time constant must be > 0 s, got {self.tau_s!r}")
        if not (math.isfinite(self.att_gain) and self.att_gain > 0):
            raise LoopbackError(f"attitude gain must be > 0, got {self.att_gain!r}")


class LoopbackError(ControlError):
    """The loopback run cannot be set up or the plant stopped answering."""


@dataclass(frozen=True, slots=True)
class LoopbackStats:
    """Per variant: how the link behaved."""

    samples: int
    resent: int
    invalid_samples: int
    wall_s: float


def _u_scale(scenario: Scenario) -> float:
    lim = max(scenario.saturation)
    return UNSATURATED_U_SCALE if math.isinf(lim) else lim


def _plant_params(pset: ParamSet, scenario: Scenario, flavour: str, mode: OutputMode) -> list[tuple[str, float]]:
    v = pset.vehicle
    if len(set(v.k_trans_n_s_m)) != 1 or len(set(v.k_rot)) != 1:
        raise LoopbackError("the bundled plant takes one translational and one rotational drag for all axes")
    if scenario.disturbance not in _DIST_TYPE:
        raise LoopbackError(
            f"loopback runs the 'paper' or 'zero' disturbance (got {scenario.disturbance!r}); "
            "use `offboard simulate` for constant and file profiles"
        )
    if scenario.substeps != 2:
        raise LoopbackError("the bundled plant integrates with 2 RK4 steps per sample (substeps = 2)")
    ts = scenario.ts_s
    if not 0.0002 <= ts <= 0.02:
        raise LoopbackError(f"loopback needs 0.2 ms <= ts <= 20 ms (the plant's SIM_TS range), got {ts:g} s")
    plant_ts, inner_hz = ts, min(INNER_LOOP_HZ, 1.0 / ts)
    if mode.name != "actuator":  # the autopilot's loops run faster than the link, as on a real vehicle
        steps = round(ts / 0.001)
        plant_ts = ts / steps if steps >= 1 and abs(steps * 0.001 - ts) < 1e-12 else ts
        inner_hz = min(INNER_LOOP_HZ, 1.0 / plant_ts)
    deg = [math.degrees(x) for x in ned_from_paper(scenario.initial_euler_rad)]  # the bridge speaks NED
    if any(r != 0.0 for r in scenario.initial_rate_rad_s):
        raise LoopbackError("loopback starts the plant at rest (initial rates must be 0)")
    params = [
        ("SIM_MASS", v.m_kg),
        ("SIM_IXX", v.ix_kg_m2),
        ("SIM_IYY", v.iy_kg_m2),
        ("SIM_IZZ", v.iz_kg_m2),
        ("SIM_ARM_LEN", v.l_m),
        ("SIM_JR", v.jr_kg_m2),
        ("SIM_B", v.b_lift),
        ("SIM_D", v.d_drag),
        ("SIM_KROT", v.k_rot[0]),
        ("SIM_KTRANS", v.k_trans_n_s_m[0]),
        ("SIM_U_MAX", _u_scale(scenario)),
        ("SIM_INNER_HZ", min(inner_hz, 1.0 / ts)),  # valid for the old SIM_TS and the new one
        ("SIM_TS", plant_ts),
        ("SIM_INNER_HZ", inner_hz),
        ("SIM_LOCKSTEP_DT", ts),
        ("SIM_LOCKSTEP_ACK", 1),  # a late setpoint's re-send is answered, not applied twice (service.loop)
        ("SIM_DIST_TYPE", _DIST_TYPE[scenario.disturbance]),
        ("SIM_DIST_SCALE", scenario.disturbance_scale),
        ("SIM_DIST_UNIT", _DIST_UNIT[scenario.disturbance_unit]),
        ("SIM_DIST_AXES", 7),
        ("SIM_INIT_ROLL", deg[0]),
        ("SIM_INIT_PITCH", deg[1]),
        ("SIM_INIT_YAW", deg[2]),
        ("SIM_ARM_TILT", 90.0),  # the experiment starts tilted on purpose
        ("SIM_NOISE_ATT", scenario.noise_att_deg),  # what the estimator reports (drawn per plant step)
        ("SIM_NOISE_RATE", scenario.noise_rate_deg_s),
        ("SIM_DELAY_S", scenario.sensor_delay_s),
        ("SIM_SEED", scenario.noise_seed),
    ]
    if mode.name != "actuator":
        params.append(("SIM_RATE_MAX", RATE_LIMIT_RAD_S))
    if mode.name == "attitude":
        params.append(("SIM_ATT_P", mode.att_gain))
    if flavour == "px4":
        params.append(("COM_OF_LOSS_T", 1.0))
    else:  # thrust is thrust (not a climb rate), like PX4's, so one encoder serves both
        params += [("GUID_TIMEOUT", 3.0), ("GUID_OPTIONS", AP_GUID_OPTIONS_THRUST)]
    return params


async def _prepare(session: AutopilotSession, params: list[tuple[str, float]]) -> None:
    for name, value in params:
        await session.set_param(name, value)
    # in lockstep every sample is answered with ATTITUDE: the periodic streams would only add
    # messages from inside a sample (PX4 streams ATTITUDE at 50 Hz of simulated time by default)
    for msgid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
        await session.command_ok(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, -1)


async def _reset_plant(session: AutopilotSession) -> None:
    """Disarm and put the plant back at SIM_INIT_* (SIM_RESET is a trigger: it reads back 0)."""
    await session.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)  # HEARTBEAT may lag: always ask
    # confirmed by the set's own answer: a read answers 0 whether the set arrived or not, and a lost
    # reset flew the next variant from wherever the last one ended (CI, 12-22, 1 % loss)
    await session.trigger_param("SIM_RESET", 1)


async def _stream_and_engage(session: AutopilotSession, output: OutputEncoder, euler0: Vec3) -> None:
    """Prove life with zero-moment setpoints (the plant is frozen while disarmed), enter the external
    mode (confirmed from HEARTBEAT), then arm."""
    got: asyncio.Queue[None] = asyncio.Queue()
    unsubscribe = session.subscribe("ATTITUDE", lambda m: got.put_nowait(None))
    try:
        for _ in range(5):
            session.send_to_autopilot(output.message((0.0, 0.0, 0.0), euler0, 0, session.target))
            await asyncio.wait_for(got.get(), 2.0)
    except TimeoutError:
        raise LoopbackError("the plant does not answer setpoints: is sim-bridge running with --lockstep?") from None
    finally:
        unsubscribe()
    spec = flavour_spec(session.flavour or "px4")
    want = spec.external_mode
    mode = spec.mode_by_name(want)
    assert mode is not None
    await session.command_ok(M.MAV_CMD_DO_SET_MODE, *spec.set_mode_params(mode))
    await session.wait_until(lambda: session.mode == want, 5.0, f"mode {want}")
    await session.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def _in_paper_frame(meas: AttitudeMeasurement, out: ControlOutput) -> tuple[AttitudeMeasurement, ControlOutput]:
    """A sample flown in NED/FRD, in the paper's frames (pitch and yaw flip: offboard.link.frames)."""
    f = ned_from_paper
    return (
        AttitudeMeasurement(f(meas.euler_rad), f(meas.euler_rate_rad_s), meas.omega_r_rad_s),
        out._replace(
            u=f(out.u), u_demand=f(out.u_demand), v=f(out.v), d_hat=f(out.d_hat), error_rad=f(out.error_rad)
        ),
    )


async def _fly_variant(
    session: AutopilotSession,
    pset: ParamSet,
    scenario: Scenario,
    design: AxisDesigns,
    variant: str,
    hover_thrust: float,
    mode: OutputMode,
    progress: Callable[[int], None] | None,
) -> tuple[Trace, LoopbackStats]:
    ts = scenario.ts_s
    believed = scenario.believed(pset.vehicle)
    # rates: u is an Euler-rate setpoint limited where the autopilot clamps it; attitude: a ZYX
    # Euler-angle setpoint, tilt-limited, yaw free; actuator: the plant cannot take more than
    # SIM_U_MAX, so an "unsaturated" run is limited there and the controller knows it (its NDO and
    # anti-windup see the command actually applied)
    setup = output_setup(
        mode.name,
        mode.inner_loop,
        ts,
        vehicle=believed,
        u_scale=_u_scale(scenario),
        u_limit=tuple(min(s, UNSATURATED_U_SCALE) for s in scenario.saturation)  # type: ignore[arg-type]
        if mode.name == "actuator"
        else None,
        hover_thrust=hover_thrust,
    )
    output = setup.encoder
    controller = AttitudeController(
        design,
        setup.model,
        u_limit=setup.u_limit,
        d_hat_bound_rad_s2=scenario.d_hat_bound_rad_s2,
        disturbance=VARIANTS[variant],
        attitude_filter_s=pset.attitude_filter_s,
        attitude_bias=pset.rate_bias,
        ndo_residual=pset.ndo_residual,
    )
    profile = scenario.profile()
    conv_true = to_angular_acceleration(scenario.disturbance_unit, pset.vehicle)

    def known(t: float) -> Vec3:  # the controller flies NED angles; the profile acts on the paper's
        d = profile(t)
        return ned_from_paper((d[0] * conv_true[0], d[1] * conv_true[1], d[2] * conv_true[2]))

    recorder = TraceRecorder(ts, profile, to_angular_acceleration(scenario.disturbance_unit, believed))
    n = scenario.n_samples
    report_every = max(1, n // 100)

    def record(k: int, meas: AttitudeMeasurement, out: ControlOutput) -> None:
        recorder.record(k, *_in_paper_frame(meas, out))  # traces compare with the offline run
        if progress is not None and (k + 1) % report_every == 0:
            progress(report_every)

    await _reset_plant(session)
    await _stream_and_engage(session, output, ned_from_paper(scenario.initial_euler_rad))
    loop = ControlLoop(
        session,
        controller,
        output,
        samples=n,
        known_disturbance=known if VARIANTS[variant] == "known" else None,
        recorder=record,
        divergence_deg=scenario.divergence_deg,
        bumpless=pset.bumpless_start,
    )
    request = M.MAVLink_command_long_message(
        *session.target, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0
    )
    t0 = asyncio.get_running_loop().time()
    try:
        result = await loop.run(first_attitude=lambda: session.send_to_autopilot(request))
    except TimeoutError as exc:
        raise LoopbackError(f"{variant}: {exc}") from None
    wall = asyncio.get_running_loop().time() - t0
    await session.command_ok(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    stats = LoopbackStats(result.samples, result.resent, result.invalid_samples, wall)
    return recorder.trace(variant, result.diverged_at_s, result.divergence_reason), stats


async def _wait_for_bridge(session: AutopilotSession, proc: subprocess.Popen[bytes] | None) -> None:
    """The first HEARTBEAT, or a clear error if the bridge we started died first."""
    for _ in range(30):
        try:
            await session.wait_heartbeat(0.5)
            return
        except LinkTimeoutError:
            if proc is not None and proc.poll() is not None:
                raise LoopbackError(f"sim-bridge exited with code {proc.returncode} before it spoke") from None
    raise LoopbackError(f"no HEARTBEAT from an autopilot on {session.link.url} within 15 s")


async def _run(
    pset: ParamSet,
    scenario: Scenario,
    variants: Sequence[str],
    flavour: str,
    connect: str | None,
    mode: OutputMode,
    progress: Callable[[int], None] | None,
) -> tuple[ExperimentResult, dict[str, LoopbackStats]]:
    design = pset.design_at(scenario.ts_s)
    # 0: any free port, told to the bridge. Ten tries per command and parameter (all idempotent): a HIL link
    # made lossy on purpose (20 % each way fails one round trip in three) must not end the run in its setup
    session = AutopilotSession(connect or "udpin:127.0.0.1:0", retries=LOSSY_LINK_RETRIES)
    proc: subprocess.Popen[bytes] | None = None
    await session.open()
    try:
        if connect is None:
            port = session.link.local_port
            proc = subprocess.Popen(
                [sys.executable, "-m", "sim_bridge.cli", "--lockstep", "--flavour", flavour,
                 "--connect", f"udpout:127.0.0.1:{port}", "--log-level", "WARNING"],
            )
        try:
            await _wait_for_bridge(session, proc)
        except LinkTimeoutError as exc:
            raise LoopbackError(str(exc)) from None
        actual = session.flavour or flavour
        if await session.command(M.MAV_CMD_USER_1, 0) != M.MAV_RESULT_ACCEPTED:
            raise LoopbackError("the plant at the other end does not run in lockstep (start sim-bridge --lockstep)")
        await _prepare(session, _plant_params(pset, scenario, actual, mode))
        # thrust is normalized to the autopilot's own hover estimate (u1 = m g / (cos φ cos θ) as offline)
        hover = await session.get_param(flavour_spec(actual).hover_param)
        traces: dict[str, Trace] = {}
        stats: dict[str, LoopbackStats] = {}
        for v in variants:
            traces[v], stats[v] = await _fly_variant(session, pset, scenario, design, v, hover, mode, progress)
        return ExperimentResult(pset=pset, scenario=scenario, design=design, traces=traces), stats
    finally:
        await session.close()
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def run_loopback(
    pset: ParamSet,
    scenario: Scenario,
    variants: Sequence[str] = tuple(VARIANTS),
    *,
    flavour: str = "px4",
    connect: str | None = None,
    output: OutputMode | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[ExperimentResult, dict[str, LoopbackStats]]:
    """Run the variants over MAVLink against sim-bridge (spawned in lockstep unless ``connect`` is given)."""
    mode = output or OutputMode()
    for v in variants:
        if v not in VARIANTS:
            raise LoopbackError(f"unknown variant {v!r} (choose from {', '.join(VARIANTS)})")
    _plant_params(pset, scenario, flavour, mode)  # refuse an unsupported scenario before starting anything
    scenario = scenario.with_overrides(omega_r_feedback=False)  # MAVLink carries no rotor speeds
    return asyncio.run(_run(pset, scenario, variants, flavour, connect, mode, progress))


def compare_with_offline(result: ExperimentResult, workers: int = 1) -> dict[str, dict[str, float]]:
    """Largest |angle difference| (deg) per variant and axis between a loopback run and the same scenario
    offline — with the controller equally blind to Ω_r, so what remains is the wire."""
    offline = run_experiment(result.pset, result.scenario, list(result.traces), workers=workers)
    diff: dict[str, dict[str, float]] = {}
    for v, tr in result.traces.items():
        ref = offline.traces[v]
        n = min(len(tr.t_s), len(ref.t_s))
        d = np.degrees(np.abs(tr.euler_rad[:n] - ref.euler_rad[:n])).max(axis=0) if n else np.full(3, np.nan)
        diff[v] = {ax: float(x) for ax, x in zip(("roll", "pitch", "yaw"), d, strict=True)}
    return diff
