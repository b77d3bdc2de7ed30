"""Discretized attitude models ``Ξ(k+2) = f_Ξ(k) + g_Ξ·u(k) + d(k)`` (eqs. 8–9).

The control law, the pre-controller and the NDO are written once against
:class:`PlantModel`; each output mode supplies its own f and g. Here: the paper's rigid-body
torque model (Appendix A, eqs. A.2–A.7) with the errata fixed, and the model of an autopilot's
rate loop for the body-rate output mode (real PX4/ArduPilot take no torques over MAVLink).

State convention (eqs. 8–10): ``x1 = Ξ(k)``, ``x2 = Ξ(k+1)``, per axis (roll, pitch, yaw), in rad.
``d(k) = T²·d̄(k)`` is in the same per-step units (rad), d̄ in rad/s².
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from offboard.control.errors import ParameterError
from offboard.control.vehicle import VehicleParams

__all__ = ["AttitudeLoopModel", "PlantModel", "RateLoopModel", "TorqueModel", "Vec3"]

Vec3 = tuple[float, float, float]


class PlantModel(Protocol):
    """What the NDO and the I/O-linearizing law need to know about the loop below them."""

    @property
    def ts_s(self) -> float: ...

    @property
    def g(self) -> Vec3:
        """Input gains g_Ξ of eq. (9), per axis."""
        ...

    def f(self, x1: Vec3, x2: Vec3, omega_r_rad_s: float) -> Vec3:
        """Drift f_Ξ(k) of eq. (9), per axis."""
        ...


def _per_axis(value: float | Sequence[float]) -> tuple[float, ...]:
    """One value for all three axes, or the values given (their count is checked by the caller). Typed as wide
    as what is checked: the compiled build (setup.py) refuses a narrower type before the check could."""
    return (value, value, value) if isinstance(value, int | float) else tuple(value)


def _check_gain(ks: tuple[float, ...], given: object) -> None:
    if len(ks) != 3 or not all(0.2 <= k <= 5.0 for k in ks):
        raise ParameterError(f"inner-loop gain must be in [0.2, 5] (one or three values), got {given!r}")


def _check_ts(ts_s: float) -> None:
    if not ts_s > 0:
        raise ParameterError(f"sampling time must be > 0 s, got {ts_s!r}")


class TorqueModel:
    """Appendix A: moment channels u2, u3 (N) and u4 (N·m) drive the rigid body (eqs. A.2–A.7).

    Errata applied (docs/paper-decisions.md, E1–E4): the gyroscopic term of roll uses the
    pitch rate and that of pitch the roll rate with the opposite sign (A.3/A.5 print the yaw
    rate); the yaw channel is u4 (eq. 7 prints u3); A.3 prints x2(k+2) for x2(k+1).
    """

    __slots__ = ("_drag", "_g", "_gyro", "_inertia_coupling", "_ts")

    def __init__(self, vehicle: VehicleParams, ts_s: float) -> None:
        _check_ts(ts_s)
        v = vehicle
        ix, iy, iz = v.inertia_kg_m2
        k4, k5, k6 = v.k_rot
        self._ts = ts_s
        # T·K·l/I for roll and pitch, T·K/I for yaw (eq. 7 has no l on the drag).
        self._drag = (ts_s * k4 * v.l_m / ix, ts_s * k5 * v.l_m / iy, ts_s * k6 / iz)
        self._inertia_coupling = ((iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz)
        self._gyro = (ts_s * v.jr_kg_m2 / ix, ts_s * v.jr_kg_m2 / iy)
        self._g = (ts_s**2 * v.l_m / ix, ts_s**2 * v.l_m / iy, ts_s**2 / iz)

    @property
    def ts_s(self) -> float:
        return self._ts

    @property
    def g(self) -> Vec3:
        """g_φ = T² l/I_x, g_θ = T² l/I_y, g_ψ = T²/I_z (eqs. A.3, A.5, A.7)."""
        return self._g

    def f(self, x1: Vec3, x2: Vec3, omega_r_rad_s: float) -> Vec3:
        """f_Ξ(k) of eqs. (A.3), (A.5), (A.7)."""
        dphi = x2[0] - x1[0]
        dtheta = x2[1] - x1[1]
        dpsi = x2[2] - x1[2]
        c_r, c_p, c_y = self._drag
        k_r, k_p, k_y = self._inertia_coupling
        gy_r, gy_p = self._gyro
        f_roll = (2.0 - c_r) * x2[0] + (c_r - 1.0) * x1[0] + dtheta * dpsi * k_r + dtheta * gy_r * omega_r_rad_s
        f_pitch = (2.0 - c_p) * x2[1] + (c_p - 1.0) * x1[1] + dphi * dpsi * k_p - dphi * gy_p * omega_r_rad_s
        f_yaw = (2.0 - c_y) * x2[2] + (c_y - 1.0) * x1[2] + dphi * dtheta * k_y
        return (f_roll, f_pitch, f_yaw)


class _LinearLoopModel:
    """Per axis, Ξ(k+2) = a1·x2 + a2·x1 + g·u(k) + d(k): the inner loops of an autopilot, seen from above.

    Ω_r does not enter: the autopilot's own loops absorb the gyroscopic term (the NDO lumps what is left).
    """

    __slots__ = ("_a1", "_a2", "_g", "_ts")

    def __init__(self, ts_s: float, a1: Vec3, a2: Vec3, g: Vec3) -> None:
        self._ts = ts_s
        self._a1 = a1
        self._a2 = a2
        self._g = g

    @property
    def ts_s(self) -> float:
        return self._ts

    @property
    def g(self) -> Vec3:
        return self._g

    def f(self, x1: Vec3, x2: Vec3, omega_r_rad_s: float) -> Vec3:
        a1, a2 = self._a1, self._a2
        return (a1[0] * x2[0] + a2[0] * x1[0], a1[1] * x2[1] + a2[1] * x1[1], a1[2] * x2[2] + a2[2] * x1[2])


class RateLoopModel(_LinearLoopModel):
    """The autopilot's rate loop as seen from above: Ξ̈ = (u − Ξ̇)/τ per axis, u the Euler-rate setpoint.

    Discretized the way eqs. (8)–(9) are (forward differences, x2 = Ξ(k+1)):

        Ξ(k+2) = (2 − T/τ)·x2 + (T/τ − 1)·x1 + (T²/τ)·u(k) + d(k)

    so the law (24), the pre-controller and the NDO carry over unchanged; the NDO lumps into d
    whatever the first-order picture misses (the rate loop's integrator and saturation, external
    torques, couplings). τ is a parameter: ≈ 1/P of the rate loop (1/SIM_RATE_P = 0.05 s on the
    bundled plant; not yet identified from data).
    """

    __slots__ = ()

    def __init__(self, tau_s: float | Sequence[float], ts_s: float, gain: float | Sequence[float] = 1.0) -> None:
        """``gain`` K per axis: the loop answers K·u (identified: ArduCopter's yaw 1.5–1.8, PX4's 0.8–1.1)."""
        taus = _per_axis(tau_s)
        ks = _per_axis(gain)
        _check_ts(ts_s)
        if len(taus) != 3 or not all(t > 0 and t < float("inf") for t in taus):
            raise ParameterError(f"rate-loop time constant must be > 0 s (one or three values), got {tau_s!r}")
        _check_gain(ks, gain)
        a = (ts_s / taus[0], ts_s / taus[1], ts_s / taus[2])
        super().__init__(
            ts_s,
            (2.0 - a[0], 2.0 - a[1], 2.0 - a[2]),
            (a[0] - 1.0, a[1] - 1.0, a[2] - 1.0),
            (ts_s * a[0] * ks[0], ts_s * a[1] * ks[1], ts_s * a[2] * ks[2]),  # K T²/τ
        )


class AttitudeLoopModel(_LinearLoopModel):
    """The autopilot's attitude + rate loops as seen from above: Ξ̈ = ω_n²(u − Ξ) − 2ζω_n Ξ̇, u the angle setpoint.

    Discretized like eqs. (8)–(9):

        Ξ(k+2) = (2 − 2ζω_n T)·x2 + (2ζω_n T − 1 − ω_n² T²)·x1 + ω_n² T²·u(k) + d(k)

    For a P attitude loop (gain K_a) over a first-order rate loop (τ): ω_n² = K_a/τ, 2ζω_n = 1/τ
    (SIM_ATT_P = 6, τ = 0.05 s on the bundled plant: ω_n ≈ 11 rad/s, ζ ≈ 0.91).
    """

    __slots__ = ()

    def __init__(self, omega_n_rad_s: float | Sequence[float], zeta: float | Sequence[float], ts_s: float) -> None:
        """One ω_n, ζ for all axes or one per axis (roll, pitch, yaw: PX4 tunes yaw apart). No gain: a real
        attitude loop holds the angle it is given (its rate loop integrates), so an identified K ≠ 1 stands for
        dynamics a second order misses, and a K in the model would offset every absolute angle (yaw 94° flown
        as 107° for PX4's K 0.875) — the NDO lumps the difference instead."""
        _check_ts(ts_s)
        wn, zt = _per_axis(omega_n_rad_s), _per_axis(zeta)
        if len(wn) != 3 or len(zt) != 3 or not all(
            0 < w < float("inf") and 0 < z < float("inf") for w, z in zip(wn, zt, strict=True)
        ):
            raise ParameterError(f"attitude-loop ω_n and ζ must be > 0, got {omega_n_rad_s!r}, {zeta!r}")
        w2t2 = tuple((w * ts_s) ** 2 for w in wn)
        c = tuple(2.0 * z * w * ts_s for w, z in zip(wn, zt, strict=True))
        super().__init__(
            ts_s,
            (2.0 - c[0], 2.0 - c[1], 2.0 - c[2]),
            (c[0] - 1.0 - w2t2[0], c[1] - 1.0 - w2t2[1], c[2] - 1.0 - w2t2[2]),
            (w2t2[0], w2t2[1], w2t2[2]),
        )
