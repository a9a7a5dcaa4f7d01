"""Independent reference data: the DEA's RC circuit integrated tightly with scipy.

Circuit (Fig. 2, eq. (3)): source v(t) -> series resistance Rs -> capacitor C(t)
with the leakage Rl in parallel.  The state is the charge q on C, so
v_C = q / C(t) and

    i = (v - q / C) / Rs,        dq/dt = i - (q / C) / Rl.

Because q (not v_C) is the state, the motional current is included exactly:
dq/dt = d(C v_C)/dt = C dv_C/dt + v_C dC/dt.  The integration (DOP853,
rtol 1e-12, atol 1e-24 C on a charge of ~4e-8 C) starts t_pre before the first
sample from the DC operating point, so the RC transient (tau = Rs C ~ 0.2 ms)
has died out to ~1e-11 by t = 0.  v and i are returned at the sampling
instants k / f_s.
"""
from __future__ import annotations

import functools
import math

import numpy as np
from scipy.integrate import solve_ivp

C0 = 0.12e-9       # F
RS = 1.6e6         # Ohm
RL = 10e9          # Ohm
V_BIAS = 300.0     # V
V_AMP = 100.0      # V
F_S = 20e3         # Hz


@functools.lru_cache(maxsize=None)
def rc_samples(f_e: float = 1000.0, n: int = 2000, f_s: float = F_S, C0: float = C0,
               Rs: float = RS, Rl: float = RL, v_bias: float = V_BIAS, v_amp: float = V_AMP,
               dC: float = 0.0, f_m: float = 10.0, t_pre: float = 5e-3):
    """Samples of (t, v, i, C) for C(t) = C0 (1 + dC sin(2 pi f_m t)); arrays are read-only."""
    we = 2.0 * math.pi * f_e
    wm = 2.0 * math.pi * f_m

    def v_of(t):
        return v_bias + v_amp * np.sin(we * t)

    def c_of(t):
        return C0 * (1.0 + dC * np.sin(wm * t))

    def rhs(t, q):
        vc = q[0] / c_of(t)
        return [(v_of(t) - vc) / Rs - vc / Rl]

    t_start = -t_pre
    q0 = c_of(t_start) * v_of(t_start) * Rl / (Rl + Rs)
    t = np.arange(n) / f_s
    sol = solve_ivp(rhs, (t_start, t[-1]), [q0], method="DOP853", t_eval=t,
                    rtol=1e-12, atol=1e-24, max_step=0.05 / f_e)
    assert sol.success, sol.message
    q = sol.y[0]
    C = c_of(t)
    v = v_of(t)
    i = (v - q / C) / Rs
    out = (t, v, i, C)
    for a in out:
        a.setflags(write=False)
    return out
