"""A recorded flight (`offboard run --tlog`), read back with pymavlink and drawn like the paper's figures.

What is read: the autopilot's ATTITUDE (the vehicle's attitude, NED ZYX Euler angles as flown) and the
service's DEBUG_FLOAT_ARRAY ``OFB_CTL`` (reference, error, v, d̂, u per axis: :mod:`offboard.service.
telemetry`), each on the time axis of its own timestamp (time_boot_ms / time_usec of the vehicle's clock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from offboard.errors import UsageError

__all__ = ["FlightRecord", "plot_flight", "read_flight"]

FloatArray = npt.NDArray[np.float64]
SERVICE_COMPID = 191


@dataclass(frozen=True, slots=True)
class FlightRecord:
    t_att_s: FloatArray  # ATTITUDE time_boot_ms / 1000
    attitude_deg: FloatArray  # rows: roll, pitch, yaw (deg)
    t_ctl_s: FloatArray  # OFB_CTL time_usec / 1e6
    reference_deg: FloatArray
    error_deg: FloatArray
    d_hat: FloatArray  # rad/s²
    u: FloatArray
    counts: dict[str, int]

    def summary(self) -> dict[str, Any]:
        att, err = self.attitude_deg, self.error_deg
        return {
            "attitude_samples": int(att.shape[0]),
            "controller_samples": int(err.shape[0]),
            "t_s": [float(self.t_att_s[0]), float(self.t_att_s[-1])] if att.shape[0] else None,
            "peak_abs_deg": {a: float(np.abs(att[:, i]).max()) if att.shape[0] else None
                             for i, a in enumerate(("roll", "pitch"))},
            "peak_abs_error_deg": {a: float(np.abs(err[:, i]).max()) if err.shape[0] else None
                                   for i, a in enumerate(("roll", "pitch", "yaw"))},
            "messages": self.counts,
        }


def read_flight(path: Path) -> FlightRecord:
    """Every ATTITUDE of the vehicle and every OFB_CTL of the service in a .tlog."""
    from pymavlink import mavutil

    if not path.is_file():
        raise UsageError(f"{path}: no such file")
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega", robust_parsing=True)
    att: list[tuple[float, ...]] = []
    ctl: list[tuple[float, ...]] = []
    counts: dict[str, int] = {}
    try:
        while (m := log.recv_match(blocking=False)) is not None:
            mtype = m.get_type()
            counts[mtype] = counts.get(mtype, 0) + 1
            if mtype == "ATTITUDE" and m.get_srcComponent() != SERVICE_COMPID:
                att.append((m.time_boot_ms / 1000.0, math.degrees(m.roll), math.degrees(m.pitch), math.degrees(m.yaw)))
            elif mtype == "DEBUG_FLOAT_ARRAY" and m.name == "OFB_CTL":
                ctl.append((m.time_usec / 1e6, *m.data[:15]))
    finally:
        log.close()
    a = np.asarray(att, dtype=np.float64).reshape(-1, 4)
    c = np.asarray(ctl, dtype=np.float64).reshape(-1, 16)
    return FlightRecord(
        t_att_s=a[:, 0], attitude_deg=a[:, 1:4], t_ctl_s=c[:, 0], reference_deg=c[:, 1:4], error_deg=c[:, 4:7],
        d_hat=c[:, 10:13], u=c[:, 13:16], counts=counts,
    )


def plot_flight(rec: FlightRecord, out: Path, title: str = "") -> Path:
    """Attitude with its reference (left) and the NDO's estimate d̂ (right), one row per axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if rec.attitude_deg.shape[0] == 0:
        raise UsageError("the record holds no ATTITUDE: nothing to draw")
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    t0 = float(rec.t_att_s[0])
    for i, name in enumerate(("roll φ", "pitch θ", "yaw ψ")):
        ax = axes[i][0]
        ax.plot(rec.t_att_s - t0, rec.attitude_deg[:, i], lw=1.0, label="measured (ATTITUDE)")
        if rec.t_ctl_s.shape[0]:
            ax.plot(rec.t_ctl_s - t0, rec.reference_deg[:, i], "--", lw=1.0, label="reference")
        ax.set_ylabel(f"{name} (deg)")
        ax.grid(alpha=0.3)
        ax2 = axes[i][1]
        if rec.t_ctl_s.shape[0]:
            ax2.plot(rec.t_ctl_s - t0, rec.d_hat[:, i], lw=1.0, color="tab:red")
        ax2.set_ylabel("d̂ (rad/s²)")
        ax2.grid(alpha=0.3)
    axes[0][0].legend(loc="best", fontsize=8)
    axes[2][0].set_xlabel("time (s, vehicle clock)")
    axes[2][1].set_xlabel("time (s, vehicle clock)")
    fig.suptitle(title or "recorded flight: attitude (NED, as flown) and the NDO's estimate")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
