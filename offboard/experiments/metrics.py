"""Figures of merit of the Sec. VI experiment, per axis, from a :class:`~offboard.experiments.runner.Trace`.

Windows follow the disturbance schedule: constant step at 5 s, eq. (30) from 8 s. Eq. (30)
jumps from 10 to ≈17.6 at 8 s, so the [8, 20] s peak is set by that jump; the [8.5, 20] s
peak shows the response to the time-varying part alone.

Settling times after the 5 s step are measured on [5, 8): the time from 5 s until the error
enters the band and stays in it for the rest of the window; 0 if it never leaves the band,
``None`` if it is outside the band at the end of the window.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from offboard.experiments.runner import Trace

__all__ = ["AXES", "METRIC_NAMES", "axis_metrics", "settle_time"]

AXES = ("roll", "pitch", "yaw")
METRIC_NAMES = (
    "peak_8_20_deg",
    "peak_8p5_20_deg",
    "p2p_8_20_deg",
    "rms_8_20_deg",
    "settle_0p5deg_after_5s_s",
    "settle_0p1deg_after_5s_s",
    "reject_10pct_after_5s_s",
    "err_at_4p99_deg",
    "err_at_7p99_deg",
    "u_max_abs",
    "saturated_fraction",
    "diverged",
)

STEP_S = 5.0
EQ30_S = 8.0


def settle_time(
    t: npt.NDArray[np.float64], err: npt.NDArray[np.float64], start: float, end: float, band: float
) -> float | None:
    """Time after ``start`` until |err| stays within ``band`` up to ``end`` (see module doc)."""
    sel = (t >= start - 1e-12) & (t < end - 1e-12)
    tw, ew = t[sel], np.abs(err[sel])
    if tw.size == 0:
        return None
    outside = np.nonzero(ew > band)[0]
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == tw.size - 1:
        return None
    return float(tw[last + 1] - start)


def _window(t: npt.NDArray[np.float64], lo: float, hi: float) -> npt.NDArray[np.bool_]:
    return (t >= lo - 1e-12) & (t <= hi + 1e-12)


def _value_at(t: npt.NDArray[np.float64], x: npt.NDArray[np.float64], when: float) -> float | None:
    if t.size == 0 or when > t[-1] + 1e-9:
        return None
    return float(x[int(np.argmin(np.abs(t - when)))])


def _complete(t: npt.NDArray[np.float64], hi: float, ts: float) -> bool:
    """Whether the trace covers the window up to ``hi`` (a diverged run may stop earlier)."""
    return t.size > 0 and t[-1] >= hi - 1.5 * ts


def axis_metrics(trace: Trace, axis: int, ts_s: float, duration_s: float) -> dict[str, Any]:
    """The metrics of METRIC_NAMES for one axis; windows a diverged run did not reach are ``None``."""
    t = trace.t_s
    e = trace.error_deg[:, axis]
    end = duration_s
    out: dict[str, Any] = {}
    w = _window(t, EQ30_S, end)
    w85 = _window(t, EQ30_S + 0.5, end)
    full = _complete(t, end, ts_s) and not trace.diverged
    if full and w.any():
        ew = e[w]
        out["peak_8_20_deg"] = float(np.max(np.abs(ew)))
        out["peak_8p5_20_deg"] = float(np.max(np.abs(e[w85]))) if w85.any() else None
        out["p2p_8_20_deg"] = float(np.max(ew) - np.min(ew))
        out["rms_8_20_deg"] = float(math.sqrt(float(np.mean(ew * ew))))
    else:
        out.update(peak_8_20_deg=None, peak_8p5_20_deg=None, p2p_8_20_deg=None, rms_8_20_deg=None)
    reached_8 = _complete(t, EQ30_S - ts_s, ts_s)
    if reached_8:
        out["settle_0p5deg_after_5s_s"] = settle_time(t, e, STEP_S, EQ30_S, 0.5)
        out["settle_0p1deg_after_5s_s"] = settle_time(t, e, STEP_S, EQ30_S, 0.1)
        sel = (t >= STEP_S - 1e-12) & (t < EQ30_S - 1e-12)
        peak = float(np.max(np.abs(e[sel]))) if sel.any() else 0.0
        out["reject_10pct_after_5s_s"] = settle_time(t, e, STEP_S, EQ30_S, 0.1 * peak) if peak > 0 else 0.0
    else:
        out.update(settle_0p5deg_after_5s_s=None, settle_0p1deg_after_5s_s=None, reject_10pct_after_5s_s=None)
    out["err_at_4p99_deg"] = _value_at(t, e, 4.99)
    out["err_at_7p99_deg"] = _value_at(t, e, 7.99)
    u = trace.u[:, axis]
    out["u_max_abs"] = float(np.max(np.abs(u))) if u.size else None
    out["u_demand_max_abs"] = float(np.max(np.abs(trace.u_demand[:, axis]))) if u.size else None
    out["saturated_fraction"] = float(np.mean(trace.saturated[:, axis])) if u.size else None
    out["diverged"] = trace.diverged
    return out
