"""The estimator FMU through a 1 s gap of the sensing injection, driven by fmpy's FMU2Slave
with an independent RC circuit (scipy.signal.lsim) and the amplifier's measurement noise.

Two losses: the current channel dropping abruptly (i = 0, v held at 300 V, exactly as in
the original probe) and the injection simply switched off (v = 300 V, the RC current
decaying with Rs C = 0.19 ms into noise).  Checked: finite outputs throughout, C_hat within
2 % of its last good value from 5 ms after the loss to the end of the gap, excited = 0
there, C_hat within 2 % of the true C from 20 ms after the return, and the two warnings in
the FMU log.

How far C_hat strays in the first milliseconds, and why (measured, printed with -s):
abrupt loss: 3.8 % for two samples - the clip test (3 identical samples of i) holds at
once, and the two samples before it went through the RLS and the comb; injection off:
22 % for 1.5 ms - the current decays smoothly (Rs C = 0.19 ms, then the prefilter), the
RLS follows the decaying, then noise-only regression until the half-period energy test
(excite_drop) fires 1.5 sensing periods after the loss; then the state reverts to the last
good one, taken at least one period before the loss (excitation.py).
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from fmu_driver import FMUDriver

H = 50e-6
C0, RS, RL = 0.12e-9, 1.6e6, 10e9
V_BIAS, V_AMP, F_E = 300.0, 100.0, 1000.0
T_LOSS, T_GAP, T_AFTER = 0.3, 1.0, 0.1          # loss and return at zero crossings of the sine
K_LOSS = int(round(T_LOSS / H))
K_BACK = int(round((T_LOSS + T_GAP) / H))
N = int(round((T_LOSS + T_GAP + T_AFTER) / H))


OVERSAMPLE = 10


@functools.lru_cache(maxsize=None)
def circuit(injection_off: bool):
    """(v, i) of the RC at the samples k H, injection on throughout or off during the gap.

    scipy.signal.lsim (exact matrix exponential for a piecewise-linear input) on a grid ten
    times finer than the samples: the sine's interpolation error is (w H / 10)^2 / 12 ~ 1e-5
    relative, far below the 2 % checked.  The run starts 5 ms early at the DC operating
    point, so the RC transient (Rs C = 0.19 ms) has died out at t = 0.
    """
    from scipy.signal import lsim
    w = 2.0 * math.pi * F_E
    dt = H / OVERSAMPLE
    t = -5e-3 + dt * np.arange(int(round((N * H + 5e-3) / dt)))
    gate = np.ones_like(t)
    if injection_off:
        gate[(t >= T_LOSS - 1e-12) & (t < T_LOSS + T_GAP - 1e-12)] = 0.0
    v = V_BIAS + V_AMP * np.sin(w * t) * gate
    a = -(1.0 / RS + 1.0 / RL) / C0              # dq/dt = a q + v / Rs,  i = (v - q / C) / Rs
    q0 = C0 * v[0] * RL / (RL + RS)
    _, _, q = lsim(([[a]], [[1.0 / RS]], [[1.0]], [[0.0]]), v, t - t[0], X0=[q0])
    i = (v - q / C0) / RS
    k0 = int(round(5e-3 / dt))
    return v[k0::OVERSAMPLE][:N], i[k0::OVERSAMPLE][:N]


def measured(injection_off: bool):
    """The circuit through the amplifier's measurement chain (0.3 V / 0.2 uA noise, 16 bit);
    the abrupt case then replaces the gap by the probe's i = 0, v = 300 V."""
    from deasense.core.amplifier.measurement import MeasurementChain
    v, i = circuit(injection_off)
    chain = MeasurementChain(5, 0.3, 0.2e-6, 16, -3000.0, 3000.0, -200e-6, 200e-6, 0.0)
    vm, im = map(np.array, zip(*[chain.measure(a, b)[:2] for a, b in zip(v, i)]))
    if not injection_off:
        vm[K_LOSS:K_BACK] = V_BIAS
        im[K_LOSS:K_BACK] = 0.0
    return vm, im


def drive(path, v, i):
    fmu = FMUDriver(path)
    out = np.empty((len(v), 3))
    try:
        for k in range(len(v)):
            fmu.step(k * H, H, v=float(v[k]), i=float(i[k]))
            out[k] = fmu.get("C_hat", "d_hat", "excited")
        return out, list(fmu.messages)
    finally:
        fmu.close()


@pytest.mark.parametrize("case", ["abrupt", "injection_off"])
def test_estimator_fmu_holds_through_a_1_s_gap(built, case):
    v, i = measured(case == "injection_off")
    out, log = drive(built["fmus"]["SelfSensingEstimator"], v, i)
    c_hat, excited = out[:, 0], out[:, 2]
    assert np.all(np.isfinite(out))
    last_good = c_hat[K_LOSS - 1]
    assert abs(last_good / C0 - 1) < 0.02
    first = np.max(np.abs(c_hat[K_LOSS:K_LOSS + 100] / last_good - 1))
    held = np.max(np.abs(c_hat[K_LOSS + 100:K_BACK] / last_good - 1))
    verdict = K_LOSS + int(np.argmax(excited[K_LOSS:] == 0.0))
    back = K_BACK + int(np.argmax(excited[K_BACK:] == 1.0))
    late = np.nonzero(np.abs(c_hat[K_BACK:] / C0 - 1) > 0.02)[0]
    recovered = (late.max() + 1) * H * 1e3 if late.size else 0.0
    print(f"\n{case}: first 5 ms strays {100 * first:.2f} %, held within {100 * held:.2g} % of "
          f"the last good C_hat, excited = 0 {(verdict - K_LOSS) * H * 1e3:.2f} ms after the loss, "
          f"1 again {(back - K_BACK) * H * 1e3:.2f} ms after the return, within 2 % of C "
          f"{recovered:.2f} ms after the return")
    assert held < 0.02
    assert first < (0.05 if case == "abrupt" else 0.3)
    assert np.all(excited[K_LOSS + 100:K_BACK] == 0.0)
    assert recovered <= 20.0
    assert np.all(excited[K_BACK + 400:] == 1.0)
    warnings = [m for s, m in log if s == 1]
    assert any("excitation lost" in m for m in warnings), log
    assert any("excitation back" in m for m in warnings), log
