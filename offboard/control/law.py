"""The input/output-linearizing control law, eq. (24), with the explicit model numerator b0.

    u(k) = (b0·v(k) − ρ1·(f(k) + d̂(k)) − ρ2·x2(k) − ρ3·x1(k)) / (g·ρ1)

Applied to eqs. (8)–(9) with d̂ = d this gives ρ1 y(k+2) + ρ2 y(k+1) + ρ3 y(k) = b0·v(k),
i.e. G(z) = b0/(ρ1 z² + ρ2 z + ρ3) — eq. (26) for b0 = 1.
"""

from __future__ import annotations

__all__ = ["linearizing_input"]


def linearizing_input(
    v: float,
    f: float,
    d_hat: float,
    x1: float,
    x2: float,
    g: float,
    rho: tuple[float, float, float],
    b0: float = 1.0,
) -> float:
    """Eq. (24) for one axis: the channel input that makes the axis follow the linear model."""
    r1, r2, r3 = rho
    return (b0 * v - r1 * (f + d_hat) - r2 * x2 - r3 * x1) / (g * r1)
