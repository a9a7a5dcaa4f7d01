"""What the estimator's filters of Sec. III.C need at run time: the comb length M (27),
the notch (28) coefficients and the fractional-tap comb.

The prefilter F(z) (24)-(26), the comb (29) and the notch (28) themselves run inlined in
the kernels (:mod:`.kernel_common`, :mod:`.post_filter`); their readable reference
classes, which the tests compose and compare the kernels with, are in
``tests/references/filters.py``.  Standard library only: this module runs inside the
estimator FMU.
"""
from __future__ import annotations

import math

from ..errors import ParameterError


def comb_ratio(T_s: float, f_e: float) -> float:
    """m = f_s / f_e = 1 / (T_s f_e), possibly non-integer (600 Hz at 20 kHz: 33.33)."""
    if not (T_s > 0.0 and f_e > 0.0):
        raise ParameterError(f"T_s = {T_s!r} s and f_e = {f_e!r} Hz must be positive")
    m = 1.0 / (T_s * f_e)
    if m < 2.0 - 1e-9:
        raise ParameterError(
            f"parameters T_s = {T_s:g} s and f_e = {f_e:g} Hz give M = {m:.9g}: f_e must be at most "
            f"half the sampling frequency {0.5 / T_s:g} Hz")
    return m


def is_integer_ratio(m: float, rel: float = 1e-9) -> bool:
    """True when m is an integer to the relative tolerance ``rel``."""
    return abs(m - round(m)) <= rel * m


def comb_length(T_s: float, f_e: float, rel: float = 1e-9) -> int:
    """M = f_s / f_e = 1 / (T_s f_e) of (27), which must be an integer >= 2.

    The comb (29) only has its zeros at the multiples of f_e when M is an
    integer, and f_e must stay below the Nyquist frequency (M >= 2).
    """
    if not (T_s > 0.0 and f_e > 0.0):
        raise ParameterError(f"T_s = {T_s!r} s and f_e = {f_e!r} Hz must be positive")
    m = 1.0 / (T_s * f_e)
    M = round(m)
    if abs(m - M) > rel * m:
        raise ParameterError(
            f"parameters T_s = {T_s:g} s and f_e = {f_e:g} Hz give M = 1/(T_s f_e) = {m:.9g}, "
            f"not an integer: choose f_e = f_s / M, e.g. {1.0 / (T_s * max(M, 2)):.9g} Hz (M = {max(M, 2)})")
    if M < 2:
        raise ParameterError(
            f"parameters T_s = {T_s:g} s and f_e = {f_e:g} Hz give M = {M}: f_e must be at most "
            f"half the sampling frequency {0.5 / T_s:g} Hz")
    return M


class FractionalComb:
    """Comb for a non-integer M = m = N + f (0 < f < 1): the mean over m sample periods.

    Taps (1/m) [f/2, 1, ..., 1, f/2] on x_k, x_{k-1} .. x_{k-N}, x_{k-N-1}: N unit taps
    between two end taps of half the fractional part, total weight m (unit DC gain).  It is
    the trapezoidal-rule mean of the signal over a window of m periods whose ends fall
    between samples, i.e. the comb (29) with its last tap split fractionally and placed
    symmetrically, so the filter stays linear-phase (group delay (N + 1) / 2 samples).
    For f -> 0 it is the comb (29) of length N delayed by half a sample on each side.

    Its zeros are not exactly at the multiples of f_e = f_s / m, but close: at 20 kHz and
    f_e = 600 Hz (m = 33.33) it attenuates the line at f_e by 90 dB and every harmonic below
    the Nyquist frequency by at least 40.8 dB (the 16th, 9.6 kHz)
    (its response: ``tests/references/filters.py``; tests/core/test_filters.py).  A plain
    comb rounded to M = 33 leaves the 600 Hz line at -30 dB.  Running sum of the N inner
    samples over a ring of N + 1, recomputed exactly at every wrap like the comb (29) of the
    post filter.
    """

    def __init__(self, m: float, x0: float = 0.0):
        if not (m >= 2.0) or m != m:
            raise ParameterError(f"fractional comb length m = {m!r} must be >= 2")
        n = int(m)
        f = m - n
        self.m, self.N, self.half = float(m), n, 0.5 * f
        self.inv_m = 1.0 / m
        self.ring = [float(x0)] * (n + 1)   # x_{k-1} .. x_{k-N-1}; ring[j] the oldest
        self.j = 0
        self.inner = math.fsum(self.ring[1:])

    def step(self, x: float) -> float:
        ring, j = self.ring, self.j
        y = (self.half * (x + ring[j]) + self.inner) * self.inv_m
        ring[j] = x
        j += 1
        if j > self.N:
            j = 0
        self.j = j
        self.inner += x - ring[j]
        if j == 0:
            self.inner = sum(ring) - ring[0]
        return y

    def get_state(self) -> dict:
        return {"ring": list(self.ring), "j": self.j, "inner": self.inner}

    def set_state(self, state: dict) -> None:
        ring = [float(x) for x in state["ring"]]
        if len(ring) != self.N + 1:
            raise ParameterError(f"fractional comb state has {len(ring)} samples, expected "
                                 f"{self.N + 1}")
        self.ring, self.j, self.inner = ring, int(state["j"]), float(state["inner"])


def notch_coefficients(M: int, rho: float):
    """(b0, b1, b2, a1, a2) of the notch (28) with its zero pair at f_s / M and unit DC gain.

    H(1) = b0 (2 - 2 cos w0) / (1 - 2 rho cos w0 + rho^2) = 1 fixes
    b0 = (1 - 2 rho cos w0 + rho^2) / (2 - 2 cos w0), w0 = 2 pi / M.
    """
    if isinstance(M, bool) or not isinstance(M, int) or M < 2:
        raise ParameterError(f"notch: M = {M!r} must be an integer >= 2 (f_e below Nyquist)")
    if not (0.0 <= rho < 1.0):
        raise ParameterError(f"parameter notch_rho = {rho!r} must satisfy 0 <= rho < 1")
    c = math.cos(2.0 * math.pi / M)
    b0 = (1.0 - 2.0 * rho * c + rho * rho) / (2.0 - 2.0 * c)
    return b0, -2.0 * c * b0, b0, -2.0 * rho * c, rho * rho
