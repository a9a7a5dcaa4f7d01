"""What the three RLS kernels share: their constants, the refusal of a bad step, state checks.

The estimator's per-sample work is done by one closure per regression size
(:mod:`.capacitor` for models 3/4, :mod:`.rc_series` for 2/5, :mod:`.full_model` for 1),
with its whole state in closure cells: a cell access costs a fraction of an attribute
lookup, and each kernel only contains the arithmetic of its model.  They are written out
per size because every avoided call, branch and lookup counts at ~1 us per sample.  Their
common pieces:

guard
    ``lo <= h <= hi``, ``dt^2 <= tol2 + rt2 tn^2`` (dt = t - tn, tn the time reached by
    the last step) and ``(v - v + i - i) == 0.0`` is True exactly for a step of T_s
    (1 +- 1e-6) from where the last one ended (:func:`deasense.core.params.time_tolerance`;
    the squared form implies the official one) with finite v and i; only when it fails
    does :func:`refuse` call the official checks, which raise (or, at the rounding border,
    accept) before any state changes.
prefilter
    F(z) of (24)-(26) on v and i only: F is linear and time invariant, so
    F(v_k - v_{k-1}) = F(v)_k - F(v)_{k-1} and F(i_{k-1}) = F(i)_{k-1}, whatever the model.
excitation monitor
    per sample the energy of the filtered current regressor; its events (a sensing
    period's end, half a period, a repeated current) go to
    :func:`.excitation.monitor_events`, which may revert theta, P, C and the outputs to the
    last good state; while not excited the RLS and the post filter stand still.
RLS
    eq. (12) with the forgetting factor (13), plain or bounded-covariance form
    (:mod:`.rls`), in the operation order of the reference implementation the tests
    compare against (bit-identical).
post filter
    :func:`.post_filter.post_filter`: comb (29), notch (28), comb + Kalman filter, or none,
    then the calibration map.

Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

import math

from ..errors import ParameterError
from ..params import TIME_TOL_STEP, TIME_TOL_TIME, check_finite, check_step
from .excitation import NO_CLIP, noise_energy
from .filters import notch_coefficients
from .models import C_MAX, R_SCALE, capacitance_gain, theta_of
from .rls import FORM_BOUNDED


def constants(p: dict, M: int) -> dict:
    """The constants every kernel and its post filter read, from the resolved parameters."""
    Ts = p["T_s"]
    tau = p["tau_f"]
    a = math.exp(-Ts / tau) if tau > 0.0 else 0.0
    b = 1.0 - a
    kC = capacitance_gain(p["model"], Ts, p["f_e"])
    notch = notch_coefficients(M, p["notch_rho"]) if M >= 2 else (1.0, 0.0, 0.0, 0.0, 0.0)
    snr = p["excite_snr"]
    e_min = snr * snr * noise_energy(M, b, p["i_noise"], R_SCALE) if snr > 0.0 else -1.0
    tol = TIME_TOL_STEP * Ts
    return dict(Ts=Ts, lo=Ts * (1.0 - 1e-6), hi=Ts * (1.0 + 1e-6), b=b,
                imu=1.0 / p["mu"], bounded=p["rls_form"] == FORM_BOUNDED, p0=p["p0"],
                p_max=p["p_max"], kC=kC, den_min=kC / C_MAX, pf=p["post_filter"],
                notch=notch, icref=1.0 / p["c_ref"],
                calib=(p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]),
                cmap=p["calib_map"], kf_q=p["kf_rate"] ** 3, kf_lead=p["kf_lead"],
                kf_rest=p["kf_rest_rate"], kf_fast=p["kf_rate"], kf_v0=p["kf_motion"],
                kf_floor=p["kf_motion_floor"],
                kf_am=p["T_s"] / p["kf_motion_tau"],
                ah=math.exp(-Ts / p["tau_hp"]) if p["tau_hp"] > 0.0 else 0.0,
                vclean=Ts / p["v_clean_tau"] if p["v_clean_tau"] > 0.0 else 0.0,
                theta=theta_of(p["model"], p["C_init"], p["Rs_init"], p["Rl_init"], Ts, p["f_e"]),
                tol2=tol * tol, rt2=TIME_TOL_TIME * TIME_TOL_TIME, e_min=e_min,
                nclip=p["clip_run"] - 1 if p["clip_run"] > 0 else NO_CLIP)


def refuse(t: float, h: float, v: float, i: float, Ts: float, now: float) -> None:
    """The official checks of a step the kernel's guard did not pass (raises StepError)."""
    check_step(t, h, Ts, now=now, core="estimator")
    check_finite("v", v, t)
    check_finite("i", i, t)


def floats(seq, n: int, what: str) -> list:
    """``seq`` as a list of n floats, or ParameterError naming the state entry ``what``."""
    out = [float(x) for x in seq]
    if len(out) != n:
        raise ParameterError(f"state {what} has {len(out)} entries, expected {n}")
    return out
