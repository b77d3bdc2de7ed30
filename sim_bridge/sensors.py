"""What the emulated autopilot's estimator reports: the true attitude, delayed and noisy if asked.

SIM_DELAY_S holds the report back by whole plant steps (estimator + transport latency);
SIM_NOISE_ATT / SIM_NOISE_RATE add white Gaussian noise (1σ, degrees and degrees per second) to
the Euler angles and to the body rates (gyro). The generator is seeded (SIM_SEED) and drawn once
per plant step, whatever the telemetry rates, so lockstep runs stay bit-reproducible. Defaults:
no delay, no noise — the paper's experiment measures the state exactly. The autopilot's own
inner loops use the true state.
"""

from __future__ import annotations

import math
import random
from collections import deque

from offboard.control.kinematics import body_rates_from_euler_rates
from offboard.control.model import Vec3

__all__ = ["AttitudeSensor"]


class AttitudeSensor:
    def __init__(self, noise_att_deg: float = 0.0, noise_rate_deg_s: float = 0.0, delay_steps: int = 0,
                 seed: int = 1) -> None:
        self._buf: deque[tuple[Vec3, Vec3]] = deque(maxlen=1)
        self.configure(noise_att_deg, noise_rate_deg_s, delay_steps, seed)

    def configure(self, noise_att_deg: float, noise_rate_deg_s: float, delay_steps: int, seed: int) -> None:
        if noise_att_deg < 0 or noise_rate_deg_s < 0 or delay_steps < 0:
            raise ValueError("sensor noise and delay must be >= 0")
        self._sigma_att = math.radians(noise_att_deg)
        self._sigma_rate = math.radians(noise_rate_deg_s)
        self._rng = random.Random(seed)
        old = list(self._buf)
        self._buf = deque(old[-(delay_steps + 1):], maxlen=delay_steps + 1)

    def reset(self) -> None:
        self._buf.clear()

    def sample(self, euler_rad: Vec3, euler_rate_rad_s: Vec3) -> None:
        """Take the true state of this plant step."""
        body = body_rates_from_euler_rates(euler_rad, euler_rate_rad_s)
        sa, sr, g = self._sigma_att, self._sigma_rate, self._rng.gauss
        if sa > 0:
            euler_rad = (euler_rad[0] + g(0.0, sa), euler_rad[1] + g(0.0, sa), euler_rad[2] + g(0.0, sa))
        if sr > 0:
            body = (body[0] + g(0.0, sr), body[1] + g(0.0, sr), body[2] + g(0.0, sr))
        self._buf.append((euler_rad, body))

    def report(self) -> tuple[Vec3, Vec3]:
        """(Euler angles, body rates) as the estimator reports them now (the oldest sample held)."""
        return self._buf[0]

    @property
    def primed(self) -> bool:
        return bool(self._buf)
