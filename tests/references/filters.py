"""Reference filters of Sec. III.C for the tests: F(z) (24)-(26), comb (29), notch (28).

The estimator's kernels and post filter inline this arithmetic (same operation order, so
bit-identical: ``tests/core/test_estimator_references.py``); these classes are the readable
form, checked themselves against scipy (``tests/core/test_filters_scipy.py``).  Each filter
processes one sample per ``step(x)`` call, returns its output and exposes
``get_state``/``set_state``.  :func:`fractional_comb_response` is the frequency response of
the run-time :class:`deasense.core.estimator.filters.FractionalComb`.
"""
from __future__ import annotations

import math

from deasense.core.errors import ParameterError
from deasense.core.estimator.filters import notch_coefficients


class LowPass:
    """First-order unit-gain low pass F(s) = 1 / (tau s + 1), the prefilter of (24)-(26).

    Discretised with its exact pole a = exp(-T_s / tau):
    y_k = a y_{k-1} + (1 - a) x_k.  Its DC gain is exactly 1.  (The zero-order
    hold equivalent has the same pole but multiplies x_{k-1}: a pure extra
    delay, harmless for the regression (applied alike to y and phi) but one
    sample of latency for nothing.)  ``tau`` = 0 disables the filter (a = 0).
    """

    def __init__(self, tau: float, T_s: float, x0: float = 0.0):
        if not (tau >= 0.0 and T_s > 0.0):
            raise ParameterError(f"prefilter tau_f = {tau!r} s must be >= 0 and T_s = {T_s!r} s > 0")
        self.a = math.exp(-T_s / tau) if tau > 0.0 else 0.0
        self.b = 1.0 - self.a
        self.y = float(x0)

    def step(self, x: float) -> float:
        # y + b (x - y) == a y + b x, one multiply fewer
        self.y += self.b * (x - self.y)
        return self.y

    def get_state(self) -> dict:
        return {"y": self.y}

    def set_state(self, state: dict) -> None:
        self.y = float(state["y"])


class Comb:
    """Comb filter (29): H(z) = (1/M)(1 - z^-M)/(1 - z^-1), the mean of the last M samples.

    Unit DC gain, zeros at every multiple of f_s / M, group delay (M - 1) / 2
    samples.  Implemented as a running sum over a ring buffer: O(1) work per
    sample whatever M.  Adding the new and subtracting the oldest sample leaves
    a rounding error each time, which would random-walk for ever; so whenever
    the ring index wraps the sum is recomputed exactly from the buffer (O(M)
    once every M samples, still O(1) per sample on average), which bounds the
    error by that of a single M-term sum.  The buffer starts filled with ``x0``
    (the output starts at x0, not with a ramp from 0).
    """

    def __init__(self, M: int, x0: float = 0.0):
        if isinstance(M, bool) or not isinstance(M, int) or M < 1:
            raise ParameterError(f"comb length M = {M!r} must be a positive integer")
        self.M = M
        self.inv_m = 1.0 / M
        self.ring = [float(x0)] * M
        self.j = 0
        self.sum = math.fsum(self.ring)

    def step(self, x: float) -> float:
        ring, j = self.ring, self.j
        self.sum += x - ring[j]
        ring[j] = x
        j += 1
        if j == self.M:
            j = 0
            self.sum = math.fsum(ring)
        self.j = j
        return self.sum * self.inv_m

    def get_state(self) -> dict:
        return {"ring": list(self.ring), "j": self.j, "sum": self.sum}

    def set_state(self, state: dict) -> None:
        ring = [float(x) for x in state["ring"]]
        if len(ring) != self.M:
            raise ParameterError(f"comb state has {len(ring)} samples, expected M = {self.M}")
        self.ring, self.j, self.sum = ring, int(state["j"]), float(state["sum"])


def fractional_comb_response(m: float, freq: float, T_s: float) -> complex:
    """Complex gain of :class:`FractionalComb` (length m) at ``freq`` [Hz]."""
    import cmath
    n = int(m)
    half = 0.5 * (m - n)
    z = cmath.exp(-1j * 2.0 * math.pi * freq * T_s)
    g = half + half * z ** (n + 1) + sum(z ** k for k in range(1, n + 1))
    return g / m


class Notch:
    """Notch filter (28) at f_e = f_s / M, unit DC gain, pole radius ``rho``.

    Direct form II transposed; the state starts at the steady state of a
    constant input ``x0`` (the output starts at x0).
    """

    def __init__(self, M: int, rho: float = 0.95, x0: float = 0.0):
        self.coef = notch_coefficients(M, rho)
        b0, b1, b2, a1, a2 = self.coef
        self.s2 = (b2 - a2) * x0
        self.s1 = (b1 - a1) * x0 + self.s2

    def step(self, x: float) -> float:
        b0, b1, b2, a1, a2 = self.coef
        y = b0 * x + self.s1
        self.s1 = b1 * x - a1 * y + self.s2
        self.s2 = b2 * x - a2 * y
        return y

    def get_state(self) -> dict:
        return {"s1": self.s1, "s2": self.s2}

    def set_state(self, state: dict) -> None:
        self.s1, self.s2 = float(state["s1"]), float(state["s2"])
