"""The plant's MAVLink parameters: SIM_* (vehicle, disturbance, inner loops) and the flavour's failsafe ones.

Defaults come from the parameter set given with ``--params`` (Table I by default). Names are
fixed at start-up (clients cache them by index).
"""

from __future__ import annotations

import math
from dataclasses import replace

from offboard.control.params import ParamSet
from offboard.link.frames import ned_from_paper
from offboard.link.params import Flavour, ParamSpec, ParamTable

__all__ = ["DIST_TYPES", "DIST_UNITS", "build_param_table"]

DIST_TYPES = {0: "zero", 1: "constant", 2: "paper", 3: "eq30"}
DIST_UNITS = {0: "torque", 1: "acceleration", 2: "channel"}
_UNIT_CODE = {v: k for k, v in DIST_UNITS.items()}
_TYPE_CODE = {"zero": 0, "constant": 1, "paper": 2, "file": 0}


def build_param_table(pset: ParamSet, flavour: Flavour, defaults: dict[str, float] | None = None) -> ParamTable:
    """The bridge's parameters; ``defaults`` replaces the defaults of the names it holds (``--calibrated``)."""
    v = pset.vehicle
    sc = pset.scenario
    init = ned_from_paper(tuple(sc.get("initial_euler_deg", [0.0, 0.0, 0.0])))
    sat = pset.limits.saturation[0]
    u_max = 24.0 if math.isinf(sat) else sat
    dist = str(sc.get("disturbance", "zero"))
    specs = [
        ParamSpec("SIM_MASS", v.m_kg, 0.05, 100.0, description="vehicle mass m, kg (Table I)"),
        ParamSpec("SIM_IXX", v.ix_kg_m2, 1e-4, 100.0, description="inertia I_x, kg m^2"),
        ParamSpec("SIM_IYY", v.iy_kg_m2, 1e-4, 100.0, description="inertia I_y, kg m^2"),
        ParamSpec("SIM_IZZ", v.iz_kg_m2, 1e-4, 100.0, description="inertia I_z, kg m^2"),
        ParamSpec("SIM_ARM_LEN", v.l_m, 0.01, 5.0, description="rotor arm l, m"),
        ParamSpec("SIM_JR", v.jr_kg_m2, 0.0, 10.0, description="rotor inertia J_r"),
        ParamSpec("SIM_B", v.b_lift, 1e-4, 100.0, description="lift coefficient b (F = b Omega^2)"),
        ParamSpec("SIM_D", v.d_drag, 1e-4, 100.0, description="drag coefficient d (yaw moment)"),
        ParamSpec("SIM_KROT", v.k_rot[0], 0.0, 10.0, description="rotational drag K4 = K5 = K6"),
        ParamSpec("SIM_KTRANS", v.k_trans_n_s_m[0], 0.0, 10.0, description="translational drag K1 = K2 = K3"),
        ParamSpec("SIM_U_MAX", u_max, 0.1, 1e6, description="per-channel moment limit, N (N m on yaw)"),
        ParamSpec("SIM_TS", 0.001, 0.0002, 0.02, description="plant step, s (RK4, ZOH input)"),
        ParamSpec("SIM_LOCKSTEP_DT", pset.ts_s, 0.0002, 0.1, description="lockstep: sim time per command, s"),
        ParamSpec(
            "SIM_LOCKSTEP_ACK", 0, 0, 1, "int32",
            "lockstep: 1 = setpoints carry the time_boot_ms of the ATTITUDE they answer; an older one is a "
            "re-send of a setpoint already applied: answered, not applied again",
        ),
        ParamSpec("SIM_INNER_HZ", 500.0, 50.0, 5000.0, description="inner attitude/rate loop rate, Hz"),
        ParamSpec("SIM_ATT_P", 6.0, 0.0, 50.0, description="attitude loop P, (rad/s)/rad"),
        ParamSpec("SIM_RATE_P", 20.0, 0.0, 500.0, description="rate loop P, (rad/s^2)/(rad/s)"),
        ParamSpec("SIM_RATE_I", 10.0, 0.0, 500.0, description="rate loop I, (rad/s^2)/rad"),
        ParamSpec("SIM_RATE_D", 0.0, 0.0, 10.0, description="rate loop D, (rad/s^2)/(rad/s^2)"),
        ParamSpec("SIM_RATE_MAX", 3.5, 0.1, 20.0, description="largest body-rate setpoint, rad/s"),
        ParamSpec("SIM_YAW_ATT_P", 0.0, 0.0, 50.0, description="yaw attitude P (0: SIM_ATT_P), like PX4 MC_YAW_P"),
        ParamSpec("SIM_YAW_RATE_P", 0.0, 0.0, 500.0, description="yaw rate P (0: SIM_RATE_P), like PX4 MC_YAWRATE_P"),
        ParamSpec("SIM_YAW_RATE_I", -1.0, -1.0, 500.0, description="yaw rate I (-1: SIM_RATE_I), as PX4 MC_YAWRATE_I"),
        ParamSpec("SIM_YAW_LAG_S", 0.0, 0.0, 0.3,
                  description="yaw rate setpoint lag inside the rate loop, every mode, s (PX4: yaw is rotor speed)"),
        ParamSpec("SIM_YAW_SP_LAG_S", 0.0, 0.0, 0.3,
                  description="lag of an offboard yaw-rate setpoint only, s (ArduPilot shapes guided rate targets)"),
        ParamSpec(
            "SIM_DIST_TYPE",
            _TYPE_CODE.get(dist, 0),
            0,
            3,
            "int32",
            "disturbance: 0 none, 1 constant, 2 paper schedule 0/10/eq.30, 3 eq. (30) only",
        ),
        ParamSpec(
            "SIM_DIST_AMP",
            float(sc.get("disturbance_value", 10.0)),
            -1e4,
            1e4,
            description="constant disturbance value (type 1)",
        ),
        ParamSpec(
            "SIM_DIST_SCALE",
            float(sc.get("disturbance_scale", 1.0)),
            -100.0,
            100.0,
            description="multiplies the disturbance profile",
        ),
        ParamSpec(
            "SIM_DIST_UNIT",
            _UNIT_CODE.get(str(sc.get("disturbance_unit", "torque")), 0),
            0,
            2,
            "int32",
            "disturbance unit: 0 torque N m, 1 angular acceleration rad/s^2, 2 channel N",
        ),
        ParamSpec("SIM_DIST_AXES", 7, 0, 7, "int32", "disturbed axes bitmask: 1 roll, 2 pitch, 4 yaw"),
        ParamSpec("SIM_INIT_ROLL", float(init[0]), -80.0, 80.0, description="initial roll, deg, NED (on reset)"),
        ParamSpec("SIM_INIT_PITCH", float(init[1]), -80.0, 80.0, description="initial pitch, deg, NED (on reset)"),
        ParamSpec("SIM_INIT_YAW", float(init[2]), -180.0, 180.0, description="initial yaw, deg, NED (on reset)"),
        ParamSpec("SIM_ARM_TILT", 45.0, 0.0, 90.0, description="arming refused beyond this tilt, deg"),
        ParamSpec(
            "SIM_ARM_DELAY", 0.0, 0.0, 600.0, description="arming refused until this long after boot, s (EKF/GPS)"
        ),
        ParamSpec("SIM_RESET", 0, 0, 1, "int32", "set 1 (disarmed) to reset the plant to SIM_INIT_*"),
        ParamSpec("SIM_GYRO_LPF_HZ", 0.0, 0.0, 200.0,
                  description="gyro low-pass (2nd-order Butterworth) the rate loop reads and ATTITUDE reports, Hz; "
                  "0 off (ArduCopter INS_GYRO_FILTER 20, PX4 IMU_GYRO_CUTOFF 40)"),
        ParamSpec("SIM_NOISE_ATT", 0.0, 0.0, 10.0, description="reported Euler-angle noise, deg (1 sigma)"),
        ParamSpec("SIM_NOISE_RATE", 0.0, 0.0, 100.0, description="reported body-rate noise, deg/s (1 sigma)"),
        ParamSpec("SIM_DELAY_S", 0.0, 0.0, 0.2, description="attitude report latency, s (whole plant steps)"),
        ParamSpec("SIM_SEED", 1, 0, 2**31 - 1, "int32", "seed of the sensor noise (runs are reproducible)"),
    ]
    if flavour == "px4":
        specs += [
            ParamSpec("COM_OF_LOSS_T", 1.0, 0.0, 60.0, description="offboard loss timeout, s"),
            ParamSpec(
                "COM_OBL_RC_ACT",
                0,
                0,
                7,
                "int32",
                "offboard loss action (PX4 default 0): 0 Position, 1 Altitude, 2 Stabilized, 3 RTL, 4 Land, "
                "5 Hold, 6 Terminate, 7 Disarm; 0-2 need RC, which the simulated vehicle has not",
            ),
            ParamSpec("COM_RCL_EXCEPT", 0, 0, 31, "int32", "RC loss exceptions: bit 2 (4) = Offboard"),
            ParamSpec(
                "SIM_PX4_GRID", 0, 0, 1, "int32",
                "1: ATTITUDE as PX4 SITL streams it (4 ms grid, slots without a sample: 100 Hz as 4/8/12/16 ms "
                "gaps, 200 asked -> ~125 Hz, 250 -> ~197 Hz); 0: every interval exactly (real time only)",
            ),
            ParamSpec(
                "NAV_RCL_ACT", 2, 0, 6, "int32",
                "RC loss action: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm (0: none); also what a stick-mode "
                "COM_OBL_RC_ACT becomes without RC",
            ),
            ParamSpec("MPC_THR_HOVER", 0.5, 0.1, 0.8, description="hover thrust (normalized)"),
        ]
    else:
        specs += [
            ParamSpec("GUID_TIMEOUT", 3.0, 0.1, 5.0, description="guided attitude-target timeout, s"),
            ParamSpec("GUID_OPTIONS", 0, 0, 4095, "int32", "bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust"),
            ParamSpec("MOT_THST_HOVER", 0.37, 0.125, 0.6875, description="hover thrust (normalized)"),
        ]

    if defaults:
        known = {s.name for s in specs}
        unknown = sorted(set(defaults) - known)
        if unknown:
            raise ValueError(f"no such bridge parameter: {', '.join(unknown)}")
        specs = [replace(s, default=defaults[s.name]) if s.name in defaults else s for s in specs]

    def validate(name: str, value: float) -> str | None:
        if name in {"SIM_INNER_HZ", "SIM_TS"}:
            ts = value if name == "SIM_TS" else table["SIM_TS"]
            hz = value if name == "SIM_INNER_HZ" else table["SIM_INNER_HZ"]
            if hz * ts > 1.0 + 1e-9:
                return f"inner loop {hz:g} Hz faster than the plant step {ts:g} s"
        if name in {"SIM_GYRO_LPF_HZ", "SIM_TS"}:
            ts = value if name == "SIM_TS" else table["SIM_TS"]
            lpf = value if name == "SIM_GYRO_LPF_HZ" else table["SIM_GYRO_LPF_HZ"]
            if lpf * ts >= 0.45:
                return f"gyro low-pass {lpf:g} Hz beyond the plant step's band ({0.45 / ts:g} Hz at {ts:g} s)"
        return None

    table = ParamTable(specs, flavour, validate)
    return table
