"""Channel matching (``v_match_tau`` > 0): the voltage samples lagged like the current's.

A current channel whose transimpedance stage and filter lag (a first-order low-pass of time
constant tau_i, the amplifier's ``i_lag_tau``) delays i against v by ``atan(w tau_i)`` at the
sensing frequency.  The regressions of Sec. III take that phase for a resistance
(``R_s - tau_i / C`` at f_e: 5 us at 120 pF is -42 kOhm) and the charge fusion's
C = q / (v - Rs i) takes a lagging q; the calibration absorbs the part that is constant,
but not what varies with C and with the motion.

Any linear time-invariant filter applied to both channels keeps the circuit's relation
between them (v = Rs i + q / C, i = dq/dt, for C and Rs constant between samples), so the
estimator applies to the voltage samples the same low-pass the current has been through,
before anything else reads them::

    tau_i v_m' = v - v_m,

solved exactly for a voltage linear between the samples (first-order hold), the
discretisation the amplifier's current lag uses: with ``v_match_tau`` = tau_i the two
channels are filtered by the same difference equation.  The time constant is the current
sensor's (its datasheet, or the bench's step response); 0 leaves the voltage as measured
(the paper).

The matched voltage starts at the first sample as if the filter had run for ever (at
rest), as the prefilter does.  Per sample: three products and two additions.

Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

import math


def matching_coefficients(tau: float, Ts: float) -> tuple[float, float, float]:
    """(a, b0, b1) of ``y_k = a y_{k-1} + b0 x_k + b1 x_{k-1}``: the exact first-order pole for
    an input linear between the samples (unit DC gain: a + b0 + b1 = 1)."""
    a = math.exp(-Ts / tau)
    r = tau / Ts * (1.0 - a)
    return a, 1.0 - r, r - a


def channel_match(core, p: dict, kernel: tuple) -> tuple:
    """Wrap a kernel (step, get, put): it receives the voltage low-passed by ``v_match_tau``."""
    kstep, kget, kput = kernel
    a, b0, b1 = matching_coefficients(p["v_match_tau"], p["T_s"])
    vm = vp = 0.0                  # matched voltage, last measured voltage [V]
    first = 1

    def step(t, h, v, i):
        nonlocal vm, vp, first
        # committed only once the kernel accepts the sample (it raises before any change)
        m = v if first else a * vm + b1 * vp + b0 * v
        kstep(t, h, m, i)
        vm = m
        vp = v
        first = 0

    def get():
        st = kget()
        st["channel_match"] = [vm, vp, first]
        return st

    def put(st):
        nonlocal vm, vp, first
        cs = [float(x) for x in st["channel_match"]]
        if len(cs) != 3 or not all(math.isfinite(x) for x in cs) or cs[2] not in (0.0, 1.0):
            raise ValueError(f"channel_match state {st['channel_match']!r} is not "
                             "[v_m, v_last, first]")
        kput(st)
        vm, vp, first = cs[0], cs[1], int(cs[2])

    return step, get, put
