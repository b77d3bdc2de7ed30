"""A campaign run's figures of merit per variant: the columns, and the one definition of their values that
the reference (``campaign.run``) and the fast path (``campaign.fast``) both reduce their runs with."""

from __future__ import annotations

from typing import Any

__all__ = ["METRICS", "variant_metrics"]

METRICS = ("stable", "diverged", "peak_deg", "rms_deg", "growth", "saturated_fraction", "diverged_at_s")


def variant_metrics(
    v: str, *, diverged_at_s: float | None, window_ok: bool, peak: float | None, rms: float | None,
    first_quarter: float | None, last_quarter: float | None, saturated_fraction: float | None,
    tolerance_deg: float | None,
) -> dict[str, Any]:
    """One variant's columns, defined once for the reference and the fast path: stable = not diverged,
    a non-empty metric window and (with a tolerance) the peak within it; growth = the last quarter's peak
    over the first's (> 1: still growing at the end); missing values are nulls, not NaN."""
    within = tolerance_deg is None or (peak is not None and peak <= tolerance_deg)
    growth = (last_quarter / first_quarter if window_ok and first_quarter and last_quarter is not None
              else None)
    return {
        f"{v}_diverged": diverged_at_s is not None,
        f"{v}_stable": window_ok and within,
        f"{v}_peak_deg": peak if window_ok else None,
        f"{v}_rms_deg": rms if window_ok else None,
        f"{v}_growth": growth,
        f"{v}_saturated_fraction": saturated_fraction,
        f"{v}_diverged_at_s": diverged_at_s,
    }
