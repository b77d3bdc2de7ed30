"""Discrete-time stability tests: the Jury criterion the paper uses (Sec. VIII) and pole mapping."""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence

import numpy as np

__all__ = ["jury_stable", "map_pole", "pole_to_s", "quadratic_roots"]

_SQUARABLE = (1e-150, 1e150)  # |x| for which x² and 4xy stay normal floats


def jury_stable(coeffs: Sequence[float], *, margin: float = 0.0) -> bool:
    """True when every root of ``coeffs`` (descending powers of z) lies strictly inside |z| < 1 − margin.

    This is the Jury table in its recursive (Schur–Cohn) form: at each stage the constant
    coefficient must be smaller in magnitude than the leading one, and the polynomial is
    reduced by one degree with ``b_k = a_0 a_k − a_n a_{n−k}``. No roots are computed, so the
    answer is exact up to rounding for ill-conditioned polynomials too. ``margin`` tests the
    scaled polynomial p((1 − margin) z), i.e. a stability radius of 1 − margin.
    """
    a = [float(c) for c in coeffs]
    while a and a[0] == 0.0:
        a.pop(0)
    if not a:
        raise ValueError("the zero polynomial has no roots to test")
    if not all(math.isfinite(c) for c in a):
        return False
    n = len(a) - 1
    radius = 1.0 - margin
    # p(radius·z): coefficient of z^(n-k) gets radius^(n-k)
    a = [c * radius ** (n - k) for k, c in enumerate(a)]
    while n > 0:
        scale = max(abs(c) for c in a)
        a = [c / scale for c in a]
        if abs(a[n]) >= abs(a[0]):
            return False
        a = [a[0] * a[k] - a[n] * a[n - k] for k in range(n)]
        n -= 1
    return True


def quadratic_roots(a: float, b: float, c: float) -> tuple[complex, complex]:
    """The roots of a z² + b z + c (a ≠ 0), by the quadratic formula in its cancellation-free form.

    Real roots: q = −(b + sign(b)·√Δ)/2, roots q/a and c/q (neither is a difference of near-equal
    numbers); complex ones: −b/2a ± j√−Δ/2a. What every design check of the live tuner needs, ~30× faster
    than ``numpy.roots`` (an eigenvalue problem), which is checked against it (tests/control/test_stability.py)
    and which takes over for coefficients beyond 1e±150 (there b² or 4ac leave the floats).
    """
    if a == 0.0:
        raise ValueError("not a quadratic: the leading coefficient is 0")
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f"coefficients must be finite, got {a!r}, {b!r}, {c!r}")
    if not all(x == 0.0 or _SQUARABLE[0] <= abs(x) <= _SQUARABLE[1] for x in (a, b, c)):
        r = np.roots([a, b, c])  # b² or 4ac would leave the floats: numpy's eigenvalues scale
        return (complex(r[0]), complex(r[1]))
    disc = b * b - 4.0 * a * c
    if disc >= 0.0:
        q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
        if q == 0.0:  # b = 0 and Δ = 0, so c = 0: a double root at 0
            return (0j, 0j)
        return (complex(q / a), complex(c / q))
    re, im = -b / (2.0 * a), math.sqrt(-disc) / (2.0 * abs(a))
    return (complex(re, im), complex(re, -im))


def pole_to_s(z: complex, ts_s: float) -> complex:
    """Continuous-time equivalent ``s = ln(z)/T`` of a discrete pole (principal branch)."""
    if z == 0:
        raise ValueError("a pole at z = 0 (deadbeat) has no continuous-time equivalent")
    return cmath.log(z) / ts_s


def map_pole(z: complex, ts_from_s: float, ts_to_s: float) -> complex:
    """Carry a pole to another sampling time keeping its continuous location: ``z' = e^{sT'}``.

    A pole on the negative real axis (the paper's −0.0217 and −0.1) is a Nyquist-rate mode
    with no continuous counterpart; it is kept on the negative axis with the same decay
    per second: ``z' = −|z|^(T'/T)``. A complex pole whose frequency would exceed the new
    Nyquist frequency cannot be carried and raises ValueError.
    """
    ratio = ts_to_s / ts_from_s
    if z == 0:
        return 0j
    if abs(z.imag) <= 1e-12 * max(1.0, abs(z)) and z.real < 0:
        return complex(-(abs(z) ** ratio), 0.0)
    s = cmath.log(z)
    if abs(s.imag * ratio) >= math.pi:
        raise ValueError(
            f"pole {z:.6g} oscillates at {abs(s.imag) / (2 * math.pi * ts_from_s):.4g} Hz, above the "
            f"Nyquist frequency {1 / (2 * ts_to_s):.4g} Hz of the new sampling time {ts_to_s} s"
        )
    return cmath.exp(s * ratio)
