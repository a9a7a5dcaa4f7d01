r"""The Cramer-Rao bound of the capacitance estimate from the sampled sensing sine.

White Gaussian noise on BOTH channels (errors in variables), C and R_s of the RC series (20)
constant over the window, the sensing frequency known, the voltage phasor (amplitude and
phase) and the offsets unknown (nuisance parameters):

.. math::

    \frac{\sigma_{\hat C}}{C} \ge \sqrt{\frac{2}{N}}\,
    \sqrt{\frac{\sigma_v^2}{|V|^2} + \frac{\sigma_i^2}{|I|^2}}\;\sqrt{1 + (\omega R_s C)^2},
    \qquad |I| = \frac{|V|\,\omega C}{\sqrt{1 + (\omega R_s C)^2}}

for N samples spanning whole sensing periods (:func:`crb_closed_form`; the derivation is in
the error budget study); :func:`crb_numeric` inverts the Fisher matrix of the sampled model,
also with trend nuisances and for a known voltage waveform.  Through the cone's map
d = w sqrt(C/C0 - 1): dd = (w^2 + d^2) / (2 d) dC/C.  Beside the bound, the efficient window
estimator (:func:`sliding_phasor_capacitance`: least-squares phasors of both channels over
the last N samples with offsets and trends) and the cone's stroke map.

Model 2's C_hat is beta C with beta = (w_e T_s / 2) / tan(w_e T_s / 2) = 0.99176 at
1 kHz / 20 kHz on continuous data (:func:`model2_factor`).
"""
from __future__ import annotations

import math

import numpy as np

#: The cone's width [m] (plant r_out - r_in, defaults): C(d) = C0 (1 + d^2 / w^2).
CONE_WIDTH = 5e-3

def effective_noise(rms, lo, hi, bits):
    """RMS of white noise plus the uniform quantization error of a ``bits`` ADC on [lo, hi]."""
    q = (hi - lo) / 2.0 ** bits if bits else 0.0
    return math.sqrt(rms * rms + q * q / 12.0)


def current_amplitude(C, Rs, f_e, amplitude):
    """|I| [A] of the RC series driven by a sine of ``amplitude`` [V] at ``f_e`` [Hz]."""
    wrc = 2.0 * np.pi * f_e * Rs * C
    return amplitude * 2.0 * np.pi * f_e * C / np.sqrt(1.0 + wrc * wrc)


def crb_closed_form(C, Rs, f_e, amplitude, v_noise, i_noise, n):
    """Cramer-Rao bound of the relative std of C and of R_s from ``n`` samples over whole
    sensing periods: ``(sigma_C / C, sigma_Rs / Rs)``.

    Model: v_k = V0 + Re(V e^{j w t_k}) + n_v,k, i_k = I0 + Re(Y V e^{j w t_k}) + n_i,k with
    Y = j w C / (1 + j w R_s C), white Gaussian n_v (RMS ``v_noise``) and n_i (``i_noise``),
    independent; unknown V (amplitude ``amplitude`` [V], any phase), V0, I0, C, R_s.  The
    phasors' least-squares estimates are sufficient and efficient (variance 2 sigma^2 / n per
    component); (V, I) -> (V, Y) is one to one, so the bound is the delta method of
    Y = I / V exactly: the relative error of Y is circular with variance
    s^2 = 2/n (sigma_v^2/|V|^2 + sigma_i^2/|I|^2) per component, and with Z = 1/Y =
    R_s - j/(w C): var(dC/C) = (1 + (w R_s C)^2) s^2, var(dR_s) = |Z|^2 s^2.
    Works elementwise on arrays.
    """
    C, Rs = np.asarray(C, dtype=float), np.asarray(Rs, dtype=float)
    w = 2.0 * np.pi * f_e
    wrc = w * Rs * C
    i_amp = current_amplitude(C, Rs, f_e, amplitude)
    s = np.sqrt(2.0 / n * ((v_noise / amplitude) ** 2 + (i_noise / i_amp) ** 2))
    rel_c = s * np.sqrt(1.0 + wrc * wrc)
    z = np.sqrt(Rs * Rs + 1.0 / (w * C) ** 2)
    return rel_c, z * s / Rs


def _rc_means(theta, t, f_e, trend):
    """Noise-free v, i of the sampled model for parameters theta = (C, Rs, a, b, offsets...)."""
    C, Rs, a, b = theta[:4]
    w = 2.0 * np.pi * f_e
    y = 1j * w * C / (1.0 + 1j * w * Rs * C)
    ph = (a - 1j * b) * np.exp(1j * w * t)
    v = ph.real
    i = (y * ph).real
    rest = theta[4:]
    k = trend + 1
    for p in range(k):
        v = v + rest[p] * t ** p
        i = i + rest[k + p] * t ** p
    return v, i


def crb_numeric(C, Rs, f_e, T_s, amplitude, v_noise, i_noise, n, trend=0, known_voltage=False,
                phase=0.3):
    """Cramer-Rao bound ``(sigma_C / C, sigma_Rs / Rs)`` by inverting the Fisher matrix of the
    sampled model (the closed form's model, numerically): ``n`` samples at ``T_s``, nuisance
    offsets of both channels with polynomial trends up to ``trend`` (0: offsets only), and
    with ``known_voltage`` the voltage waveform's amplitude, phase and offsets known (then
    the voltage channel carries no information and only the current's noise counts).

    J = G_v^T G_v / sigma_v^2 + G_i^T G_i / sigma_i^2 (G: derivatives of the channels' means
    by the parameters, central differences of relative step 1e-6); bound = inv(J).
    """
    t = (np.arange(n) - 0.5 * (n - 1)) * T_s
    a, b = amplitude * math.cos(phase), amplitude * math.sin(phase)
    theta = np.array([C, Rs, a, b] + [0.0] * (2 * (trend + 1)), dtype=float)
    # scale of each parameter for the difference step (offsets in V and A, trends per s^p)
    span = 0.5 * n * T_s
    scale = np.array([C, Rs, amplitude, amplitude]
                     + [amplitude / span ** p for p in range(trend + 1)]
                     + [1e-6 / span ** p for p in range(trend + 1)])
    cols_v, cols_i = [], []
    for k in range(theta.size):
        dk = 1e-6 * scale[k]
        up, dn = theta.copy(), theta.copy()
        up[k] += dk
        dn[k] -= dk
        vu, iu = _rc_means(up, t, f_e, trend)
        vd, id_ = _rc_means(dn, t, f_e, trend)
        cols_v.append((vu - vd) / (2 * dk) * scale[k])
        cols_i.append((iu - id_) / (2 * dk) * scale[k])
    gv = np.array(cols_v).T
    gi = np.array(cols_i).T
    if known_voltage:
        # the voltage parameters (a, b and the voltage offsets/trends) are known: drop them
        keep = [0, 1] + [4 + trend + 1 + p for p in range(trend + 1)]
        gi = gi[:, keep]
        fisher = gi.T @ gi / i_noise ** 2
    else:
        fisher = gv.T @ gv / v_noise ** 2 + gi.T @ gi / i_noise ** 2
    cov = np.linalg.inv(fisher)
    return float(math.sqrt(cov[0, 0])), float(math.sqrt(cov[1, 1]))


def synthetic_rc(C, Rs, f_e, T_s, amplitude, n, v_noise=0.0, i_noise=0.0, bias=300.0, phase=0.3,
                 rng=None, start=0):
    """Samples (v, i) of an RC series at constant C, R_s in the steady state of
    v = bias + amplitude cos(w t + phase), with white Gaussian noise on both channels
    (``rng`` a numpy Generator, one draw per channel and sample); sample k at (start + k) T_s."""
    w = 2.0 * np.pi * f_e
    t = (start + np.arange(n)) * T_s
    y = 1j * w * C / (1.0 + 1j * w * Rs * C)
    ph = amplitude * np.exp(1j * (w * t + phase))
    v = bias + ph.real
    i = (y * ph).real
    if rng is not None:
        v = v + v_noise * rng.standard_normal(n)
        i = i + i_noise * rng.standard_normal(n)
    return v, i


def phasor_weights(n, f_e, T_s, trend=0):
    """Least-squares weights (w_cos, w_sin) of the sensing line over a window of ``n``
    samples, with nuisance offset and polynomial trend up to ``trend``: the line's phasor of
    samples x_0 .. x_{n-1} is sum_k (w_cos[k] - j w_sin[k]) x_k, referred to the window's
    start (the same reference for both channels, so it cancels in I / V)."""
    k = np.arange(n)
    w = 2.0 * np.pi * f_e * T_s
    tc = (k - 0.5 * (n - 1)) / max(n - 1, 1)
    cols = [np.cos(w * k), np.sin(w * k)] + [tc ** p for p in range(trend + 1)]
    pinv = np.linalg.pinv(np.array(cols).T)
    return pinv[0], pinv[1]


def capacitance_of_phasors(pv, pi, f_e):
    """C and R_s of the RC series from the voltage and current phasors (Z = V / I)."""
    z = pv / pi
    return -1.0 / (2.0 * np.pi * f_e * z.imag), z.real


def window_estimate(v, i, f_e, T_s, trend=0):
    """The efficient (ML) estimate of C, R_s from one window of samples: least-squares phasors
    of both channels (with offsets and trends up to ``trend``), then Z = V / I."""
    wc, ws = phasor_weights(len(v), f_e, T_s, trend)
    pv = wc @ v - 1j * (ws @ v)
    pi = wc @ i - 1j * (ws @ i)
    return capacitance_of_phasors(pv, pi, f_e)


def sliding_phasor_capacitance(v, i, n, f_e, T_s, trend=1):
    """Causal C estimate from the last ``n`` samples at every sample (the window estimate of
    :func:`window_estimate` slid along the record): element k uses samples k-n+1 .. k; the
    first n-1 elements are NaN.  Returns (C, R_s)."""
    wc, ws = phasor_weights(n, f_e, T_s, trend)
    kern = (wc - 1j * ws)[::-1]
    pv = np.convolve(np.asarray(v, dtype=float), kern, mode="valid")
    pi = np.convolve(np.asarray(i, dtype=float), kern, mode="valid")
    C, R = capacitance_of_phasors(pv, pi, f_e)
    pad = np.full(n - 1, np.nan)
    return np.concatenate([pad, C]), np.concatenate([pad, R])


def stroke_sensitivity(d, w=CONE_WIDTH):
    """dd / (dC/C) [m] of the cone C = C0 (1 + d^2/w^2): (w^2 + d^2) / (2 d)."""
    d = np.asarray(d, dtype=float)
    return (w * w + d * d) / (2.0 * d)


def cone_stroke(C, C0, w=CONE_WIDTH):
    """The physical map d = w sqrt(C/C0 - 1) (NaN where C < C0)."""
    x = np.asarray(C, dtype=float) / C0 - 1.0
    with np.errstate(invalid="ignore"):
        return w * np.sqrt(np.where(x >= 0.0, x, np.nan))


def model2_factor(f_e, T_s):
    """beta = (w T_s / 2) / tan(w T_s / 2): model 2's C_hat / C on continuous data."""
    x = math.pi * f_e * T_s
    return x / math.tan(x)


def equivalent_samples(rel_std, C, Rs, f_e, amplitude, v_noise, i_noise):
    """N for which the closed-form bound equals ``rel_std``: the samples an efficient
    estimator needs for the same noise."""
    one, _ = crb_closed_form(C, Rs, f_e, amplitude, v_noise, i_noise, 1)
    return float(one ** 2 / rel_std ** 2)
