"""Actuation waveforms and sensing injections as pure functions of time.

The FPGA of the paper's bench (Sec. IV) generates an actuation voltage and
superimposes a small high-frequency sensing signal on it (Sec. III, 100 V at
1 kHz in all self-sensing runs, Sec. IV.B).  Every function here is a pure
function of the time ``t`` [s]: the amplifier evaluates it exactly at the
instant it needs (``t + h``), so no phase is accumulated step by step and a
run of any length has no phase drift, and a restored state needs nothing from
this module.

Actuation waveforms (parameter ``waveform`` of the amplifier):

* 1 :func:`constant`;
* 2 :func:`unipolar_sine`, the 0.5 Hz calibration run of Sec. IV.B, Fig. 11;
* 3 :func:`increasing_square`, the filtered increasing-amplitude square wave of
  Fig. 12 (its low-pass filter is evaluated in closed form, see there);
* 4 :func:`sinesweep`, the 0-2 Hz and 0-10 Hz linear sweeps of Fig. 13 and 14.

All unipolar waveforms start at ``v_low`` at ``t = 0`` with zero slope (2, 4) or
through the filter (3), so the actuator is not kicked at the start of a run, and
they stay inside ``[v_low, v_high]``.  Before ``t = 0`` they hold ``v_low``.

Sensing injections: the sine (inlined in the amplifier's step) and :func:`multisine` (Sec. V asks
for excitation of a higher persistent order than a single sine).

Standard library only: this module runs inside the Amplifier FMU.
"""
from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi

# Truncation of the closed-form filter response, in time constants: beyond it
# an edge's remaining contribution is below 1e-16 of its height (e^-40 = 4e-18;
# (1 + 45) e^-45 = 1.3e-18), i.e. below the rounding of the level itself.
_WINDOW = {1: 40.0, 2: 45.0}


def unipolar_sine(t: float, v_low: float, v_high: float, freq: float) -> float:
    """Unipolar sine between ``v_low`` and ``v_high`` [V] at ``freq`` [Hz] (waveform 2).

    ``v = v_low + (v_high - v_low) * (1 - cos(2 pi f t)) / 2``: the calibration run of
    Sec. IV.B (Fig. 11, 0.5 Hz), starting at ``v_low`` with zero slope.
    """
    if t <= 0.0:
        return v_low
    return v_low + (v_high - v_low) * 0.5 * (1.0 - math.cos(TWO_PI * freq * t))


def square_level(m: int, v_low: float, v_high: float, steps: int) -> float:
    """Level [V] of half-period ``m`` of the unfiltered increasing square wave.

    Even half-periods are high, odd ones low (``v_low``).  The high level of
    period ``k`` is ``v_low + (k mod steps + 1) / steps * (v_high - v_low)``: a
    staircase of ``steps`` increasing amplitudes that repeats (Fig. 12).  Before
    the start (``m < 0``) the level is ``v_low``.
    """
    if m < 0 or m & 1:
        return v_low
    return v_low + ((m >> 1) % steps + 1) * (v_high - v_low) / steps


def increasing_square_raw(t: float, v_low: float, v_high: float, period: float,
                          steps: int) -> float:
    """The unfiltered increasing-amplitude square wave (``period`` [s] per high/low pair)."""
    if t < 0.0:
        return v_low
    return square_level(int(t / (0.5 * period)), v_low, v_high, steps)


def increasing_square(t: float, v_low: float, v_high: float, period: float, steps: int,
                      tau: float, order: int = 2) -> float:
    """Filtered increasing-amplitude square wave (waveform 3, Fig. 12).

    The raw wave (:func:`increasing_square_raw`) passes through a low-pass of
    ``order`` 1 (``1 / (1 + s tau)``) or 2 (``1 / (1 + s tau)^2``, critically damped,
    continuous slope so the membrane's resonance is not kicked).  Since the raw wave
    is piecewise constant, the filtered value is exactly

        y(t) = u(t) + sum_j  D_j * (s(t - t_j) - 1)

    over the edges ``t_j`` (height ``D_j``), with the step response ``s``:
    ``1 - e^-x`` (order 1) or ``1 - (1 + x) e^-x`` (order 2), ``x = (t - t_j) / tau``.
    Edges older than 40 (45) tau contribute below 1e-16 of their height and are
    dropped, so a step costs one to three exponentials with the defaults and the
    value is a pure function of time.  ``tau = 0`` gives the raw wave.  The filter
    starts at rest at ``v_low`` (the first edge, at ``t = 0``, rises from it).
    """
    if t < 0.0:
        return v_low
    half = 0.5 * period
    m = int(t / half)
    level = square_level(m, v_low, v_high, steps)
    if tau <= 0.0:
        return level
    window = _WINDOW[order] * tau
    y = level
    prev = level
    j = m
    while j >= 0:
        x = t - j * half
        if x > window:
            break
        before = square_level(j - 1, v_low, v_high, steps)
        jump = prev - before
        if jump != 0.0:
            x /= tau
            if order == 1:
                y -= jump * math.exp(-x)
            else:
                y -= jump * (1.0 + x) * math.exp(-x)
        prev = before
        j -= 1
    return y


def sweep_phase(t: float, f0: float, f1: float, duration: float) -> float:
    """Phase [rad] of a linear chirp from ``f0`` to ``f1`` [Hz] over ``duration`` [s].

    ``phi = 2 pi (f0 t + (f1 - f0) t^2 / (2 T))`` for ``0 <= t <= T``; after ``T`` the
    sweep continues at ``f1`` with a continuous phase (a run longer than the sweep
    keeps a steady sine at the final frequency instead of a jump).
    """
    if t <= 0.0:
        return 0.0
    if t <= duration:
        return TWO_PI * t * (f0 + 0.5 * (f1 - f0) * t / duration)
    return TWO_PI * (0.5 * (f0 + f1) * duration + f1 * (t - duration))


def sinesweep(t: float, v_low: float, v_high: float, f0: float, f1: float,
              duration: float) -> float:
    """Unipolar linear sinesweep between ``v_low`` and ``v_high`` (waveform 4, Fig. 13, 14).

    ``v = v_low + (v_high - v_low) * (1 - cos(phi(t))) / 2`` with ``phi`` of
    :func:`sweep_phase`; the paper's runs sweep 0-2 Hz and 0-10 Hz.
    """
    return v_low + (v_high - v_low) * 0.5 * (1.0 - math.cos(sweep_phase(t, f0, f1, duration)))


def schroeder_phases(n: int) -> list[float]:
    """Schroeder phases ``-pi k (k - 1) / n`` [rad], k = 1..n.

    For components of equal amplitude on a harmonic grid they keep the crest
    factor of the multisine low (about sqrt(2) times the RMS instead of the sum of
    the amplitudes), so more excitation fits between 0 V and ``v_max``.
    """
    return [-math.pi * k * (k - 1) / n for k in range(1, n + 1)]


def multisine(t: float, freqs, amps, phases) -> float:
    """Sum of sines ``sum_k a_k sin(2 pi f_k t + p_k)`` [V] (sensing mode 2).

    A richer excitation than the single sine: the regressors of the RLS (Sec.
    III) are persistently exciting of a higher order (Sec. V).
    """
    s = 0.0
    for f, a, p in zip(freqs, amps, phases):
        s += a * math.sin(TWO_PI * f * t + p)
    return s


def make_actuation(waveform: int, p: dict):
    """A function ``f(t)`` of the actuation waveform ``waveform`` with parameters ``p`` bound.

    Returns None for waveform 0 (the external ``v_ref`` input).  The closures bind
    the parameters as default arguments, so a call costs a single function call
    (hot path of the amplifier).  ``p['wave_delay']`` shifts the waveform: before it
    the waveform holds its start value.
    """
    d = p["wave_delay"]
    lo, hi = p["v_low"], p["v_high"]
    if waveform == 0:
        return None
    if waveform == 1:
        c = p["v_const"]
        return lambda t, c=c: c
    if waveform == 2:
        w = TWO_PI * p["sine_freq"]
        a = 0.5 * (hi - lo)
        cos = math.cos

        def f(t, d=d, lo=lo, a=a, w=w, cos=cos):
            t -= d
            if t <= 0.0:
                return lo
            return lo + a * (1.0 - cos(w * t))
        return f
    if waveform == 3:
        return _square_closure(d, lo, hi, p["square_period"], p["square_steps"],
                               p["square_tau"], p["square_order"])
    if waveform == 4:
        f0, f1, dur = p["sweep_f0"], p["sweep_f1"], p["sweep_duration"]
        a = 0.5 * (hi - lo)
        k = 0.5 * (f1 - f0) / dur
        phi_end = TWO_PI * 0.5 * (f0 + f1) * dur
        cos = math.cos

        def f(t, d=d, lo=lo, a=a, f0=f0, f1=f1, dur=dur, k=k, phi_end=phi_end, cos=cos,
              TWO_PI=TWO_PI):
            # sinesweep() inlined: same formulas, one call less per step.
            t -= d
            if t <= 0.0:
                return lo
            if t <= dur:
                return lo + a * (1.0 - cos(TWO_PI * t * (f0 + k * t)))
            return lo + a * (1.0 - cos(phi_end + TWO_PI * f1 * (t - dur)))
        return f
    raise ValueError(f"unknown waveform {waveform}")


def _square_closure(d, lo, hi, period, steps, tau, order):
    """Fast form of :func:`increasing_square` for the amplifier's hot path.

    Inside half-period ``m`` (start ``t_m``, ``x = (t - t_m) / tau``) the sum over
    the edges factors as ``e^-x (A_m + B_m x)`` with, over the edges ``j`` within the
    window and ``d_j = (t_m - t_j) / tau``:
    order 1: ``A_m = sum D_j e^-d_j``, ``B_m = 0``;
    order 2: ``A_m = sum D_j (1 + d_j) e^-d_j``, ``B_m = sum D_j e^-d_j``.
    ``A_m, B_m`` are computed once per half-period (memoised by ``m``), so a step
    costs one exponential.  The edges kept are those within the window of ``t_m``;
    the ones :func:`increasing_square` drops during the half-period contribute
    below 1e-16 of their height, so the two agree to rounding.
    """
    half = 0.5 * period
    if tau <= 0.0:
        def raw(t, d=d, lo=lo, half=half):
            t -= d
            if t < 0.0:
                return lo
            return square_level(int(t / half), lo, hi, steps)
        return raw
    window = _WINDOW[order] * tau
    exp = math.exp
    cache = {}

    def coefficients(m):
        level = square_level(m, lo, hi, steps)
        a = b = 0.0
        prev = level
        j = m
        while j >= 0 and (m - j) * half <= window:
            before = square_level(j - 1, lo, hi, steps)
            jump = prev - before
            if jump != 0.0:
                dj = (m - j) * half / tau
                e = jump * exp(-dj)
                if order == 1:
                    a += e
                else:
                    a += e * (1.0 + dj)
                    b += e
            prev = before
            j -= 1
        cache.clear()  # one half-period at a time: the memo never grows
        cache[m] = c = (level, a, b, m * half)
        return c

    def f(t, d=d, lo=lo, half=half, tau=tau, exp=exp, cache=cache, coefficients=coefficients):
        t -= d
        if t < 0.0:
            return lo
        m = int(t / half)
        c = cache.get(m)
        if c is None:
            c = coefficients(m)
        x = (t - c[3]) / tau
        return c[0] - exp(-x) * (c[1] + c[2] * x)
    return f
