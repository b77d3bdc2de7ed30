"""Autopilot emulation, without sockets: arming, modes, setpoints, offboard failsafe, inner loops.

Time is the simulation clock (seconds), passed in by the caller, so the same object runs in
real time and in lockstep. Events for the ground (STATUSTEXT) are queued in ``events``.

Semantics imitated (docs in shared/design/notes.md §2, checked against PX4/ArduPilot sources):

* PX4: OFFBOARD is refused (TEMPORARILY_REJECTED) unless a setpoint that counts as proof of life
  arrived within COM_OF_LOSS_T; in OFFBOARD, a stream gap longer than COM_OF_LOSS_T switches to
  the COM_OBL_RC_ACT mode, with a STATUSTEXT and system_status CRITICAL until the next mode change;
  a stick-mode action (0-2, PX4's default 0 Position) has no RC to fly it here, and PX4 then takes
  NAV_RCL_ACT's action instead (default 2, Return: PX4 SITL with every default entered AUTO.RTL).
* ArduPilot: attitude targets are followed only in GUIDED / GUIDED_NOGPS; after GUID_TIMEOUT
  without a target the vehicle levels and holds climb rate 0, staying in the guided mode.
* Arming is refused when the tilt exceeds SIM_ARM_TILT or the state is not finite; disarmed,
  the plant is held still (a vehicle on its stand), and the disturbance clock restarts at arming.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal

from offboard.control.model import Vec3
from offboard.control.vehicle import VehicleParams
from offboard.link.flavours import (
    AP_GUID_OPTIONS_THRUST,
    PX4_LOSS_ACTIONS_WITHOUT_PILOT,
    PX4_OFFBOARD_LOSS_ACTIONS,
    PX4_RCL_ACTIONS,
    Behaviour,
    FlavourSpec,
    Mode,
)
from offboard.link.frames import Quat, euler_from_quat, ned_from_paper, quat_from_euler, quat_is_unit, quat_normalized
from offboard.link.mavlink import mavlink
from offboard.link.params import ParamTable
from sim_bridge.disturbance import Profile, constant_profile, eq30, paper_profile, zero_profile
from sim_bridge.dynamics import QuadrotorPlant
from sim_bridge.gyro_lowpass import GyroLowPass
from sim_bridge.inner_loops import Gains, InnerLoops, delayed
from sim_bridge.sensors import AttitudeSensor
from sim_bridge.sim_params import DIST_UNITS

__all__ = ["Autopilot", "Event", "Setpoint"]

SEV_INFO: int = int(mavlink.MAV_SEVERITY_INFO)
SEV_WARNING: int = int(mavlink.MAV_SEVERITY_WARNING)
SEV_CRITICAL: int = int(mavlink.MAV_SEVERITY_CRITICAL)
ACCEPTED: int = int(mavlink.MAV_RESULT_ACCEPTED)
TEMP_REJECTED: int = int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
DENIED: int = int(mavlink.MAV_RESULT_DENIED)
FAILED: int = int(mavlink.MAV_RESULT_FAILED)
FORCE_ARM_MAGIC = 21196
LAND_DISARM_S = 2.0
RK4_SUBSTEPS = 2  # per plant step (SIM_TS); converged, see tests/sim/test_closed_loop.py


@dataclass(frozen=True, slots=True)
class Event:
    severity: int
    text: str


@dataclass(slots=True)
class Setpoint:
    """The latest external setpoint; ``kind`` decides which fields are used."""

    kind: Literal["attitude", "rates", "actuator"] = "attitude"
    q: Quat = (1.0, 0.0, 0.0, 0.0)
    rates: Vec3 = (0.0, 0.0, 0.0)
    thrust: float = 0.5
    moments_norm: Vec3 = (0.0, 0.0, 0.0)
    received_s: float = -math.inf


@dataclass(slots=True)
class _Counters:
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    failsafes: int = 0


class Autopilot:
    def __init__(self, flavour: FlavourSpec, params: ParamTable, vehicle: VehicleParams) -> None:
        self.flavour = flavour
        self.params = params
        self.vehicle = vehicle
        self.events: deque[Event] = deque(maxlen=64)
        self.armed = False
        mode = flavour.mode_by_name(flavour.boot_mode)
        assert mode is not None
        self.mode: Mode = mode
        self.failsafe = False
        self.guided_levelled = False
        self.takeoff_alt_m: float | None = None
        self._landed_since_s: float | None = None
        self.setpoint = Setpoint()
        self.last_proof_of_life_s = -math.inf
        self.armed_at_s = 0.0
        self.hold_yaw = 0.0
        self.counters = _Counters()
        self.loops = InnerLoops()
        self.plant = self._new_plant()
        self.sensor = AttitudeSensor()
        self._gyro: GyroLowPass | None = None
        self._gyro_rate: Vec3 | None = None
        self._configure_gyro()
        self._configure_sensor()
        self.u_applied: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.rate_sp: Vec3 = (0.0, 0.0, 0.0)
        self.att_sp: Quat = (1.0, 0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        self._inner_accum = 0.0
        self._moments: Vec3 = (0.0, 0.0, 0.0)
        self._u1 = 0.0
        self._yaw_sp_line: deque[float] = deque()
        params.on_change(self._param_changed)

    # -- configuration -----------------------------------------------------------------------
    def _vehicle_from_params(self) -> VehicleParams:
        p = self.params
        return VehicleParams(
            m_kg=p["SIM_MASS"],
            ix_kg_m2=p["SIM_IXX"],
            iy_kg_m2=p["SIM_IYY"],
            iz_kg_m2=p["SIM_IZZ"],
            k_trans_n_s_m=(p["SIM_KTRANS"],) * 3,
            k_rot=(p["SIM_KROT"],) * 3,
            l_m=p["SIM_ARM_LEN"],
            jr_kg_m2=max(p["SIM_JR"], 1e-12),
            b_lift=p["SIM_B"],
            d_drag=p["SIM_D"],
            g_m_s2=self.vehicle.g_m_s2,
        )

    def _new_plant(self) -> QuadrotorPlant:
        p = self.params
        self.vehicle = self._vehicle_from_params()
        u = p["SIM_U_MAX"]
        init = ned_from_paper(  # SIM_INIT_* are NED angles, as the vehicle reports them
            (math.radians(p["SIM_INIT_ROLL"]), math.radians(p["SIM_INIT_PITCH"]), math.radians(p["SIM_INIT_YAW"]))
        )
        plant = QuadrotorPlant(self.vehicle, u_limit=(u, u, u), euler0_rad=init)
        self._apply_disturbance(plant)
        self.hold_yaw = init[2]
        return plant

    def _disturbance_profile(self) -> Profile:
        p = self.params
        kind = int(p["SIM_DIST_TYPE"])
        scale = p["SIM_DIST_SCALE"]
        axes = int(p["SIM_DIST_AXES"])
        mask = (1.0 if axes & 1 else 0.0, 1.0 if axes & 2 else 0.0, 1.0 if axes & 4 else 0.0)
        base: Profile
        if kind == 1:
            base = constant_profile(p["SIM_DIST_AMP"] * scale)
        elif kind == 2:
            base = paper_profile(scale=scale)
        elif kind == 3:

            def base(t: float) -> Vec3:
                d = scale * eq30(t)
                return (d, d, d)
        else:
            return zero_profile
        t0 = self.armed_at_s

        def profile(t: float) -> Vec3:
            d = base(t - t0)
            return (d[0] * mask[0], d[1] * mask[1], d[2] * mask[2])

        return profile

    def _apply_disturbance(self, plant: QuadrotorPlant) -> None:
        unit = DIST_UNITS[int(self.params["SIM_DIST_UNIT"])]
        plant.set_disturbance(self._disturbance_profile(), unit)  # type: ignore[arg-type]

    def _configure_gyro(self) -> None:
        """SIM_GYRO_LPF_HZ: the gyro low-pass the rate loop reads and ATTITUDE reports (0: none)."""
        hz, ts = self.params["SIM_GYRO_LPF_HZ"], self.params["SIM_TS"]
        self._gyro_rate = None
        self._gyro = None
        if hz <= 0:
            return
        if hz >= 0.45 / ts:  # at or beyond Nyquist of the plant step: no filter at all
            self.events.append(Event(SEV_WARNING, f"SIM: gyro low-pass {hz:g} Hz above the plant step's band: off"))
            return
        self._gyro = GyroLowPass(hz, ts)

    @property
    def gyro_rate(self) -> Vec3:
        """The Euler rates as the autopilot's filtered gyro has them (the true ones without a low-pass)."""
        return self._gyro_rate if self._gyro_rate is not None else self.euler_rate

    def _sample_gyro(self) -> None:
        if self._gyro is not None:
            self._gyro_rate = self._gyro.step(self.euler_rate)

    def _configure_sensor(self) -> None:
        p = self.params
        steps = round(p["SIM_DELAY_S"] / p["SIM_TS"])
        self.sensor.configure(p["SIM_NOISE_ATT"], p["SIM_NOISE_RATE"], steps, int(p["SIM_SEED"]))
        if not self.sensor.primed:
            self.sensor.sample(self.euler, self.gyro_rate)

    def measured(self) -> tuple[Vec3, Vec3]:
        """(Euler angles, body rates) as the autopilot's estimator reports them (see sim_bridge.sensors)."""
        return self.sensor.report()

    def _param_changed(self, name: str, value: float) -> None:
        if name in ("SIM_GYRO_LPF_HZ", "SIM_TS"):
            self._configure_gyro()
        if name in ("SIM_NOISE_ATT", "SIM_NOISE_RATE", "SIM_DELAY_S", "SIM_SEED", "SIM_TS"):
            self._configure_sensor()
        if name.startswith("SIM_DIST_"):
            self._apply_disturbance(self.plant)
        elif name == "SIM_RESET" and value == 1:
            if not self.armed:
                self.reset()
                self.events.append(Event(SEV_INFO, "SIM: plant reset to SIM_INIT_*"))
            self.params.set("SIM_RESET", 0)
        elif name in (
            "SIM_MASS",
            "SIM_IXX",
            "SIM_IYY",
            "SIM_IZZ",
            "SIM_ARM_LEN",
            "SIM_JR",
            "SIM_B",
            "SIM_D",
            "SIM_KROT",
            "SIM_KTRANS",
        ):
            self.vehicle = self._vehicle_from_params()
            state, t, omega = self.plant.state, self.plant.t_s, self.plant.omega_r_rad_s
            u = self.params["SIM_U_MAX"]
            self.plant = QuadrotorPlant(self.vehicle, u_limit=(u, u, u))
            self.plant.state, self.plant.t_s, self.plant.omega_r_rad_s = state, t, omega
            self._apply_disturbance(self.plant)
        elif name == "SIM_U_MAX":
            self.plant.u_limit = (value, value, value)

    def reset(self) -> None:
        t = self.plant.t_s
        self.plant = self._new_plant()
        self.plant.t_s = t
        self._reset_loops()
        self._configure_gyro()
        self.sensor.reset()
        self._configure_sensor()

    def _reset_loops(self) -> None:
        self.loops.reset()
        self._yaw_sp_line.clear()

    # -- gains -------------------------------------------------------------------------------
    def gains(self) -> Gains:
        p = self.params
        return Gains(
            p["SIM_ATT_P"], p["SIM_RATE_P"], p["SIM_RATE_I"], p["SIM_RATE_D"], p["SIM_RATE_MAX"], p["SIM_U_MAX"],
            yaw_att_p=p["SIM_YAW_ATT_P"] or p["SIM_ATT_P"], yaw_rate_p=p["SIM_YAW_RATE_P"] or p["SIM_RATE_P"],
            yaw_rate_i=p["SIM_YAW_RATE_I"] if p["SIM_YAW_RATE_I"] >= 0 else p["SIM_RATE_I"],
            yaw_lag_s=p["SIM_YAW_LAG_S"],
        )

    @property
    def offboard_timeout_s(self) -> float:
        return self.params[self.flavour.loss_timeout_param]

    @property
    def hover_thrust(self) -> float:
        return self.params[self.flavour.hover_param]

    # -- state for telemetry -----------------------------------------------------------------
    @property
    def euler(self) -> Vec3:
        s = self.plant.state
        return (s[6], s[7], s[8])

    @property
    def euler_rate(self) -> Vec3:
        s = self.plant.state
        return (s[9], s[10], s[11])

    @property
    def tilt_deg(self) -> float:
        r, p, _ = self.euler
        c = math.cos(r) * math.cos(p)
        return math.degrees(math.acos(max(-1.0, min(1.0, c))))

    @property
    def system_status(self) -> int:
        if self.failsafe:
            return int(mavlink.MAV_STATE_CRITICAL)
        return int(mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY)

    # -- commands ----------------------------------------------------------------------------
    def arm(self, arm: bool, force: bool, now: float) -> tuple[int, str]:
        if not arm:
            if self.armed:
                self.armed = False
                self._reset_loops()
                self.events.append(Event(SEV_INFO, "Disarmed"))
            return ACCEPTED, "disarmed"
        if self.armed:
            return ACCEPTED, "already armed"
        if not force:
            if not all(math.isfinite(x) for x in self.plant.state):
                return DENIED, "Arming denied: state not finite"
            if now < self.params["SIM_ARM_DELAY"]:
                msg = f"Arming denied: estimator not ready ({self.params['SIM_ARM_DELAY'] - now:.0f} s)"
                self.events.append(Event(SEV_CRITICAL, msg))
                return DENIED, msg
            if self.tilt_deg > self.params["SIM_ARM_TILT"]:
                msg = f"Arming denied: tilt {self.tilt_deg:.0f} deg > SIM_ARM_TILT {self.params['SIM_ARM_TILT']:.0f}"
                self.events.append(Event(SEV_CRITICAL, msg))
                return DENIED, msg
            if self.mode.behaviour is Behaviour.EXTERNAL and self.flavour.name == "px4" and not self._stream_alive(now):
                msg = "Arming denied: no offboard setpoints"
                self.events.append(Event(SEV_CRITICAL, msg))
                return DENIED, msg
        self.armed = True
        self.armed_at_s = now
        self.hold_yaw = self.euler[2]
        self._apply_disturbance(self.plant)
        self._reset_loops()
        self.events.append(Event(SEV_INFO, "Armed" + (" (forced)" if force else "")))
        return ACCEPTED, "armed"

    def _stream_alive(self, now: float) -> bool:
        return now - self.last_proof_of_life_s <= self.offboard_timeout_s

    def set_mode(self, mode: Mode | None, now: float) -> tuple[int, str]:
        if mode is None:
            return DENIED, "mode not supported by this vehicle"
        if mode.behaviour is Behaviour.EXTERNAL and self.flavour.name == "px4" and not self._stream_alive(now):
            self.events.append(Event(SEV_WARNING, "Offboard denied: no setpoint stream"))
            return TEMP_REJECTED, "no setpoint stream"
        self._enter(mode)
        return ACCEPTED, mode.name

    def _enter(self, mode: Mode) -> None:
        if mode != self.mode:
            self._reset_loops()
            self.takeoff_alt_m = None
        self.mode = mode
        self.failsafe = False
        self.guided_levelled = False
        self.hold_yaw = self.euler[2]

    def takeoff(self, alt_m: float) -> tuple[int, str]:
        """ArduPilot's MAV_CMD_NAV_TAKEOFF: in GUIDED, armed, climb level to ``alt_m`` above here and hold."""
        if self.flavour.name != "ardupilot" or self.mode.name != "GUIDED":
            return DENIED, "take-off only in GUIDED"
        if not self.armed:
            return DENIED, "take-off needs the vehicle armed"
        if not (math.isfinite(alt_m) and 0.0 < alt_m <= 100.0):
            return DENIED, "take-off altitude must be in (0, 100] m"
        self.takeoff_alt_m = self.plant.state[2] + alt_m
        self.hold_yaw = self.euler[2]
        self.events.append(Event(SEV_INFO, f"Takeoff to {alt_m:.1f} m"))
        return ACCEPTED, "taking off"

    @property
    def landed(self) -> bool:
        s = self.plant.state
        return s[2] <= 1e-3 and s[5] <= 1e-3

    # -- setpoints ---------------------------------------------------------------------------
    def on_attitude_target(
        self, type_mask: int, q: Quat, rates: Vec3, thrust: float, thrust_body: Vec3, now: float
    ) -> str | None:
        """Take a SET_ATTITUDE_TARGET; return None if followed, else why it was dropped."""
        kind = self.flavour.classify_setpoint(type_mask)
        if kind is None:
            self.counters.setpoints_rejected += 1
            return f"type_mask {type_mask} not supported by {self.flavour.name}"
        use_thrust_body = bool(type_mask & 32)
        thr = -thrust_body[2] if use_thrust_body else thrust
        if type_mask & 64 and not use_thrust_body:
            thr = self.setpoint.thrust  # throttle ignored: keep the last one
        if kind in ("attitude",) and not quat_is_unit(q, 1e-2 if self.flavour.name == "px4" else 1e-3):
            self.counters.setpoints_rejected += 1
            return "quaternion not finite or not unit"
        if kind == "rates" and not all(math.isfinite(r) for r in rates):
            self.counters.setpoints_rejected += 1
            return "body rates not finite"
        if not math.isfinite(thr):
            self.counters.setpoints_rejected += 1
            return "thrust not finite"
        sp = self.setpoint
        if kind == "attitude":
            sp.kind, sp.q = "attitude", quat_normalized(q)
            sp.rates = tuple(r if math.isfinite(r) else 0.0 for r in rates)  # type: ignore[assignment]
        elif kind == "rates":
            lim = self.params["SIM_RATE_MAX"]
            sp.kind = "rates"
            sp.rates = (
                max(-lim, min(lim, rates[0])),
                max(-lim, min(lim, rates[1])),
                max(-lim, min(lim, rates[2])) if not type_mask & 4 else 0.0,
            )
        sp.thrust = max(0.0, min(1.0, thr))
        sp.received_s = now
        self.takeoff_alt_m = None  # ArduPilot: an attitude target ends a GUIDED take-off
        self.counters.setpoints_accepted += 1
        if self.flavour.proof_of_life(type_mask):
            self.last_proof_of_life_s = now
        self.guided_levelled = False
        return None

    def on_actuator_target(self, group: int, controls: list[float], now: float) -> str | None:
        """SET_ACTUATOR_CONTROL_TARGET group 0: normalized roll, pitch, yaw moment and thrust."""
        if group != 0:
            self.counters.setpoints_rejected += 1
            return f"actuator group {group} not supported (use 0)"
        c = controls[:4]
        if not all(math.isfinite(x) for x in c):
            self.counters.setpoints_rejected += 1
            return "actuator controls not finite"
        sp = self.setpoint
        sp.kind = "actuator"
        sp.moments_norm = (max(-1.0, min(1.0, c[0])), max(-1.0, min(1.0, c[1])), max(-1.0, min(1.0, c[2])))
        sp.thrust = max(0.0, min(1.0, c[3]))
        sp.received_s = now
        self.last_proof_of_life_s = now
        self.counters.setpoints_accepted += 1
        self.guided_levelled = False
        return None

    # -- time --------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        """Failsafe supervision at the current time."""
        if self.mode.behaviour is not Behaviour.EXTERNAL:
            return
        stale = now - self.setpoint.received_s > self.offboard_timeout_s
        if self.flavour.name == "px4":
            stale = now - self.last_proof_of_life_s > self.offboard_timeout_s
            if stale:
                code = int(self.params["COM_OBL_RC_ACT"])
                action = PX4_OFFBOARD_LOSS_ACTIONS.get(code, "POSCTL")
                age = now - self.last_proof_of_life_s
                if code not in PX4_LOSS_ACTIONS_WITHOUT_PILOT and action != "DISARM":
                    # a stick mode, and the simulated vehicle has no RC: PX4 takes NAV_RCL_ACT's action
                    # (default Return), as PX4 SITL does with every default (notes.md §2)
                    action = PX4_RCL_ACTIONS.get(int(self.params["NAV_RCL_ACT"]), "RTL")
                self.counters.failsafes += 1
                self.events.append(Event(SEV_CRITICAL, f"Failsafe activated: offboard signal lost ({age:.2f} s)"))
                if action == "DISARM":
                    self._enter(self.flavour.mode_by_name(self.flavour.level_mode))  # type: ignore[arg-type]
                    self.arm(False, False, now)
                else:
                    self._enter(self.flavour.mode_by_name(action))  # type: ignore[arg-type]
                self.failsafe = True
        elif stale and not self.guided_levelled and self.armed:
            self.guided_levelled = True
            self.counters.failsafes += 1
            self.hold_yaw = self.euler[2]
            self.events.append(Event(SEV_WARNING, "Guided: attitude target timeout, levelling"))

    def _thrust_to_u1(self, thrust: float) -> float:
        weight = self.vehicle.m_kg * self.vehicle.g_m_s2
        return max(0.0, thrust) * weight / self.hover_thrust

    def _climb_to_u1(self, climb_rate_m_s: float) -> float:
        r, p, _ = self.euler
        vz = self.plant.state[5]
        weight = self.vehicle.m_kg * self.vehicle.g_m_s2
        tilt = max(0.3, math.cos(r) * math.cos(p))
        u1 = (weight + self.vehicle.m_kg * 2.0 * (climb_rate_m_s - vz)) / tilt
        return max(0.0, min(2.5 * weight, u1))

    def _compute_inputs(self, dt_inner: float) -> None:
        gains = self.gains()
        v = self.vehicle
        inertia = v.inertia_kg_m2
        arm = v.moment_arm_m
        behaviour = self.mode.behaviour
        sp = self.setpoint
        if behaviour is Behaviour.EXTERNAL and self.guided_levelled:
            behaviour = Behaviour.LEVEL_HOLD
        if behaviour is Behaviour.EXTERNAL and (sp.received_s == -math.inf or self.takeoff_alt_m is not None):
            behaviour = Behaviour.LEVEL_HOLD
        if behaviour is Behaviour.EXTERNAL and sp.kind == "actuator":
            lim = gains.u_max
            self._moments = (sp.moments_norm[0] * lim, sp.moments_norm[1] * lim, sp.moments_norm[2] * lim)
            self._u1 = self._thrust_to_u1(sp.thrust)  # normalized like PX4 thrust: hover at the hover thrust
            self.rate_sp = (0.0, 0.0, 0.0)
            return
        if behaviour is Behaviour.EXTERNAL:
            if sp.kind == "rates":  # ArduPilot shapes a guided yaw-rate target (SIM_YAW_SP_LAG_S)
                yaw = delayed(self._yaw_sp_line, sp.rates[2], dt_inner, self.params["SIM_YAW_SP_LAG_S"])
                self.rate_sp = (sp.rates[0], sp.rates[1], yaw)
            else:
                self._yaw_sp_line.clear()  # a rates target after this one starts its own line
                self.att_sp = sp.q
                self.rate_sp = InnerLoops.attitude_to_rates(sp.q, self.euler, gains)
            if self.flavour.name == "ardupilot" and not int(self.params["GUID_OPTIONS"]) & AP_GUID_OPTIONS_THRUST:
                self._u1 = self._climb_to_u1((sp.thrust - 0.5) * 2.0 * 2.5)
            else:
                self._u1 = self._thrust_to_u1(sp.thrust)
            self.thrust_sp = sp.thrust
        else:
            self.att_sp = quat_from_euler(0.0, 0.0, self.hold_yaw)
            self.rate_sp = InnerLoops.attitude_to_rates(self.att_sp, self.euler, gains)
            climb = -0.7 if behaviour is Behaviour.LAND else 0.0
            if self.takeoff_alt_m is not None:
                climb = max(-1.0, min(1.0, self.takeoff_alt_m - self.plant.state[2]))
            self._u1 = self._climb_to_u1(climb)
            self.thrust_sp = self._u1 / (self.vehicle.m_kg * self.vehicle.g_m_s2) * self.hover_thrust
        self._moments = self.loops.rates_to_moments(
            self.rate_sp, self.euler, self.gyro_rate, dt_inner, gains, inertia, arm
        )

    def step(self, dt: float, now: float) -> None:
        """Advance the plant by one plant step (inner loops at SIM_INNER_HZ)."""
        self.tick(now)
        if not self.armed:
            self.plant.t_s += dt
            self.u_applied = (0.0, 0.0, 0.0, 0.0)
            self._sample_gyro()
            self.sensor.sample(self.euler, self.gyro_rate)  # sensors work on the stand too
            return
        inner_dt = 1.0 / self.params["SIM_INNER_HZ"]
        self._inner_accum += dt
        if self._inner_accum >= inner_dt - 1e-12 or self.setpoint.kind == "actuator":
            self._compute_inputs(max(self._inner_accum, dt))
            self._inner_accum = 0.0
        self.plant.advance(dt, self._u1, self._moments, RK4_SUBSTEPS)
        self._ground()
        self._land_detector(now)
        self.u_applied = self.plant.u_applied
        if not all(math.isfinite(x) for x in self.plant.state):
            self.events.append(Event(SEV_CRITICAL, "SIM: state became non-finite; plant reset"))
            self.armed = False
            self.reset()
            return
        self._sample_gyro()
        self.sensor.sample(self.euler, self.gyro_rate)

    def _land_detector(self, now: float) -> None:
        """In LAND, on the ground for LAND_DISARM_S: disarm, as PX4 (COM_DISARM_LAND) and ArduPilot do."""
        if self.mode.behaviour is not Behaviour.LAND or not self.landed:
            self._landed_since_s = None
            return
        if self._landed_since_s is None:
            self._landed_since_s = now
        elif now - self._landed_since_s >= LAND_DISARM_S:
            self.events.append(Event(SEV_INFO, "Landing detected: disarming"))
            self.arm(False, False, now)
            self._landed_since_s = None

    def _ground(self) -> None:
        """The ground at z = 0: the vehicle rests on it (no sinking through, no sliding)."""
        s = self.plant.state
        if s[2] < 0.0:
            s[2] = 0.0
            s[3] = s[4] = 0.0
            s[5] = max(0.0, s[5])

    def attitude_target_euler(self) -> Vec3:
        return euler_from_quat(self.att_sp)
