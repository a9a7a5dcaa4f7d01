"""The estimator's parameters: their declarations and the checks of their combinations.

Each parameter is declared once (:class:`deasense.core.params.Param`: name, default, unit,
description, range); the FMU's model description, the SSV files and the variable tables
are generated from :data:`PARAMETERS`.  :func:`check_combination` refuses, with one line
naming the parameter and its value, the combinations the estimator cannot run (an option
that needs another, a non-integer comb length M = 1/(T_s f_e) where an integer is needed).

Standard library only: this module runs inside the estimator FMU.
"""
from __future__ import annotations

from ..errors import ParameterError
from ..params import Param
from .calibration import MAPS
from .filters import comb_length, comb_ratio, is_integer_ratio, notch_coefficients
from .models import C_MAX, MODELS, RL_MAX
from .rls import FORM_BOUNDED, FORMS

POST_FILTERS = {0: "none", 1: "comb (29), M = 1/(T_s f_e)", 2: "notch (28) at f_e, unit DC gain",
                3: "comb (29), then a constant-velocity Kalman filter with lead kf_lead"}

#: The estimator's parameters, in the order of the model description.
PARAMETERS = (
    Param("model", 2, "", "estimator model: 1 full model (7); 2 RC series, forward Euler (20); "
          "3 pure capacitor, forward Euler (23); 4 pure capacitor, backward Euler; "
          "5 RC series, trapezoidal rule prewarped at f_e", 1, 5, integer=True, choices=MODELS),
    Param("mu", 0.7, "", "RLS forgetting factor (13), mu = 1 - 1/W for a memory of W samples",
          1e-3, 1.0),
    Param("tau_f", 250e-6, "s", "time constant of the first-order unit-gain prefilter F(z) "
          "(24)-(26); 0 disables it", 0.0, 1.0),
    Param("f_e", 1000.0, "Hz", "sensing frequency; comb length M = 1/(T_s f_e) must be an integer "
          ">= 2; also the prewarping frequency of model 5 and the notch frequency", 1e-3, 1e6),
    Param("T_s", 50e-6, "s", "sampling period; the communication step must equal it", 1e-9, 1.0),
    Param("post_filter", 1, "", "post filter of the capacitance: 0 none; 1 comb (29); 2 notch (28); "
          "3 comb (29) then a constant-velocity Kalman filter whose output is led by kf_lead",
          0, 3, integer=True, choices=POST_FILTERS),
    Param("tau_hp", 0.0, "s", "time constant of a first-order high-pass on v and i ahead of the "
          "prefilter (models 2 and 5): removes the slow actuation current and the "
          "C-dot v current that the constant-C regression (20) misreads as capacitance; "
          "0 disables it (the paper)", 0.0, 1.0),
    Param("v_clean_tau", 0.0, "s", "with tau_hp > 0: the voltage regressor is the sensing "
          "injection alone, its phasor at f_e averaged over this time (the second difference "
          "of v demodulated; a cumulative average until then), instead of the measured "
          "voltage: the injection's amplitude and phase are stationary, so this removes the "
          "voltage channel's noise; 0 uses the measured voltage (the paper).  Experimental: no "
          "shipped configuration uses it (the charge fusion refuses it)", 0.0, 10.0),
    Param("v_match_tau", 0.0, "s", "channel matching: the voltage samples are low-passed "
          "with this time constant (first-order, exact for a voltage linear between samples) "
          "before the estimator reads them, to match a current channel that lags by the same "
          "first-order low-pass (the current sensor's time constant; the amplifier's "
          "i_lag_tau); 0 uses the measured voltage (the paper)", 0.0, 1e-3),
    Param("kf_rate", 241.0, "1/s", "post_filter 3: the Kalman filter's motion model: the "
          "random acceleration of C has the spectral density kf_rate^3 times the variance of the "
          "comb output it filters (only that ratio sets the gains; larger follows faster, "
          "smooths less)", 1e-3, 1e6),
    Param("kf_lead", 0.475e-3, "s", "post_filter 3: the output is the Kalman filter's C plus "
          "kf_lead times its rate, compensating the delay of the chain ahead of it (the comb's "
          "group delay (M - 1) T_s / 2 is 0.475 ms at the defaults)", 0.0, 0.1),
    Param("kf_rest_rate", 0.0, "1/s", "post_filter 3: adaptive motion model: "
          "the Kalman filter's rate is kf_rest_rate while C is at rest and rises linearly to "
          "kf_rate with the motion indicator (kf_motion); it averages longer at rest and keeps "
          "kf_rate's bandwidth in the snap-through; 0 disables it (the fixed rate kf_rate)",
          0.0, 1e6),
    Param("kf_motion", 3.0, "1/s", "kf_rest_rate > 0: the motion indicator at which the "
          "rate reaches kf_rate; the indicator is the magnitude of dC/dt over C from a second "
          "Kalman filter at the fixed rate kf_rate on the same comb output, averaged over "
          "kf_motion_tau",
          1e-6, 1e6),
    Param("kf_motion_tau", 5e-3, "s", "kf_rest_rate > 0: time constant of the first-order "
          "average of the motion indicator (at least T_s)", 1e-9, 10.0),
    Param("kf_motion_floor", 0.0, "1/s", "kf_rest_rate > 0: the indicator's noise floor: "
          "below it C counts as at rest (the rate is kf_rest_rate), from it to kf_motion the "
          "rate rises linearly to kf_rate; the measurement noise alone keeps the indicator "
          "near 0.5 1/s at the paper's injection, which with 0 (no floor) holds the rate "
          "well above kf_rest_rate at rest; must be below kf_motion", 0.0, 1e6),
    Param("charge_fusion", 0, "", "1: C_hat from the charge the measured current carries, "
          "C = q / (v - Rs i) with q the integrated current, its offset anchored by the "
          "post-filtered RLS estimate or its comb output (cf_comb_lag; a Kalman filter on "
          "the offset and the leakage rate, "
          "blended with the anchor by voltage; needs model 5, without v_clean_tau; "
          ":mod:`deasense.core.estimator.charge`); 0 off (the paper)", 0, 1, integer=True,
          choices={0: "off (the paper)", 1: "charge fusion anchored by the RLS"}),
    Param("cf_tau_l", 2.479, "s", "charge_fusion: the film's Rl C = rho_l eps0 eps_r assumed "
          "by the charge integral (the leakage current is q / cf_tau_l); its error is "
          "estimated online", 1e-3, 1e6),
    Param("cf_u0", 600.0, "V", "charge_fusion: blend voltage: the charge path's weight is "
          "u^2 / (u^2 + cf_u0^2) with u = v - Rs i", 1.0, 1e5),
    Param("cf_anchor_noise", 5e-13, "F", "charge_fusion: noise of the anchor (the RLS "
          "estimate) per sensing period, as the Kalman filter on the charge offset assumes it",
          1e-18, 1e-6),
    Param("cf_motion", 1e-3, "s", "charge_fusion: the anchor's error grows by cf_motion "
          "times |dC/dt| in motion (lag and shape of its filters), so that b moves little "
          "during a snap-through; 0 trusts it alike at rest and in motion (the best "
          "configuration's value; > 0 is experimental)", 0.0, 1.0),
    Param("cf_leak_noise", 1e-4, "1/s", "charge_fusion: random-walk step per sensing period "
          "of the error of 1/cf_tau_l that the filter estimates; 0 trusts cf_tau_l", 0.0, 1e3),
    Param("cf_rs_tau", 1e-3, "s", "charge_fusion: averaging time of the RLS's Rs estimate "
          "used in u = v - Rs i; 0 uses it unaveraged", 0.0, 10.0),
    Param("cf_notch", 0.9, "", "charge_fusion: pole radius of the notch at f_e on the fused "
          "estimate (removes the ripple an Rs error leaves)", 0.0, 0.9999),
    Param("cf_comb_lag", 0.0, "s", "charge_fusion: 0 measures the charge offset against the "
          "post filter's output C_hat; > 0 against the comb output ahead of the Kalman filter "
          "(post_filter 3), whose noise is white from one sensing period to the next and whose "
          "error in motion is a delay, compared with the charge and voltage of cf_comb_lag "
          "earlier (rounded to samples, below one sensing period; 0.8 ms: the comb's, "
          "prefilter's and RLS's delay, = kf_lead)", 0.0, 1.0),
    Param("comb_fractional", 0, "", "non-integer M = 1/(T_s f_e) (600 Hz at 20 kHz: 33.33): "
          "0 refused; 1 the comb gets a fractional tap (filters.FractionalComb; model 5's "
          "prewarping uses f_e as given; the notch still needs an integer M)", 0, 1,
          integer=True, choices={0: "refuse a non-integer M", 1: "fractional-tap comb"}),
    Param("c_ref", 1.2e-10, "F", "reference capacitance of the calibration polynomial "
          "(x = C_hat / c_ref - 1)", 1e-15, 1e-3),
    Param("calib_a0", 0.0, "m", "calibration: d_hat = a0 + a1 x + a2 x^2 + a3 x^3, constant term"),
    Param("calib_a1", 0.0, "m", "calibration polynomial, coefficient of x"),
    Param("calib_a2", 0.0, "m", "calibration polynomial, coefficient of x^2"),
    Param("calib_a3", 0.0, "m", "calibration polynomial, coefficient of x^3"),
    Param("calib_map", 0, "", "calibration map: 0 the paper's cubic in x = C_hat/c_ref - 1; "
          "1 the physics map of the cone, d_hat = a0 + a1 s + a2 s^2 + a3 s^3 with "
          "s = sqrt(max(C_hat/c_ref - 1, 0)) (c_ref then the fitted flat-membrane capacitance; "
          "docs/BEST.md)", 0, 1, integer=True, choices=MAPS),
    Param("visco_tau", 0.0, "s", "viscoelastic-aware map: relaxation time of the part of C "
          "that follows the film's viscoelastic state; d_hat is the map of the static "
          "capacitance C_s, C_hat = C_s + visco_k (C_s - LP(C_s)) inverted sample by sample "
          "(LP first-order of this time constant; identified with visco_k on the calibration "
          "run); 0 maps C_hat itself (the paper)", 0.0, 100.0),
    Param("visco_k", 0.0, "", "viscoelastic-aware map (visco_tau > 0): the relative size of "
          "C's relaxing part (negative: C lags the stroke)", -0.5, 0.5),
    Param("drift_track", 0, "", "drift tracker: 1 re-anchors the map on the mechanics, a "
          "gain and an offset of C fitted so that the stroke and its force satisfy the "
          "membrane's mechanics identified on the calibration run (needs visco_tau > 0 and the "
          "cubic; docs/guide/paper_device.md); 0 off (the paper)", 0, 1, integer=True,
          choices={0: "off", 1: "on"}),
    Param("drift_fc", 30.0, "Hz", "drift tracker: corner frequency of the state-variable "
          "filter applied to every term of the mechanics", 0.1, 1e4),
    Param("drift_start", 0.01, "s", "drift tracker: the fit takes sensing periods from this "
          "long after its first one on (which follows the viscoelastic-aware map's 20 ms "
          "warm-up)", 0.0, 1e6),
    Param("drift_c_well", 0.0, "F", "drift tracker: the fit takes the periods whose mean static "
          "capacitance is below this (the bottom well; identified on the calibration run); 0: "
          "no period, the tracker changes nothing", 0.0, C_MAX),
    Param("drift_m", 0.0, "kg", "drift tracker: the mechanics' moving mass (identified)",
          -1e3, 1e3),
    Param("drift_c", 0.0, "N.s/m", "drift tracker: the mechanics' damping (identified)",
          -1e6, 1e6),
    *(Param(f"drift_r{j}", 0.0, "N", f"drift tracker: the restoring force R(d), coefficient "
            f"of ((d - drift_d0) / 1 mm)^{j} (identified)", -1e6, 1e6) for j in range(6)),
    Param("drift_bv", 0.0, "N/m3", "drift tracker: the film's viscoelastic force "
          "b_v d (d^2 - LP(d^2)), LP of time constant visco_tau (identified)", -1e15, 1e15),
    Param("drift_d0", 0.0, "m", "drift tracker: the stroke R(d) is centred on (identified)",
          -1.0, 1.0),
    Param("drift_ridge", 1.0, "N2", "drift tracker: ridge of the least-squares fit towards no "
          "drift (identified as 10 times the calibration's mean square force)", 1e-30, 1e30),
    Param("observer", 0, "", "stroke observer: 1 makes d_hat the estimate of an extended "
          "Kalman filter of the stroke on the membrane's mechanics identified on the "
          "calibration run, driven by the measured voltage and corrected by the chain's d_hat "
          "(docs/BEST.md); 0 off (the paper)", 0, 1, integer=True, choices={0: "off", 1: "on"}),
    Param("obs_rate", 15.0, "1/s", "stroke observer: the model's error is a random "
          "acceleration of the spectral density obs_rate^3 obs_noise^2 (smaller trusts the "
          "model more)", 1e-3, 1e6),
    Param("obs_noise", 31.6e-6, "m", "stroke observer: the RMS error of the chain's d_hat at "
          "each correction (once per sensing period), as the filter assumes it (with obs_rate "
          "it sets the gains; alone, the initial uncertainty)", 1e-12, 1.0),
    Param("obs_gate", 3.0, "", "stroke observer: a correction whose innovation exceeds this "
          "many standard deviations of its predicted spread scales the covariance up to match "
          "it (the model is off: the chain takes over until the model agrees again); 0 "
          "disables it", 0.0, 1e3),
    Param("obs_start", 0.01, "s", "stroke observer: it starts this long after the first sample "
          "(and after each hold of the excitation monitor) from the chain's d_hat", 0.0, 1e6),
    Param("obs_m", 1.0, "kg", "stroke observer: the mechanics' moving mass (identified)",
          1e-9, 1e3),
    Param("obs_c", 0.0, "N.s/m", "stroke observer: the mechanics' damping (identified)",
          -1e6, 1e6),
    *(Param(f"obs_r{j}", 0.0, "N", f"stroke observer: the restoring force R(d), coefficient "
            f"of ((d - obs_d0) / 1 mm)^{j} (identified)", -1e6, 1e6) for j in range(8)),
    Param("obs_bv", 0.0, "N/m3", "stroke observer: the film's viscoelastic force "
          "b_v d (d^2 - e_v), e_v the strain d^2 low-passed over obs_tau_v (identified)",
          -1e15, 1e15),
    Param("obs_tau_v", 0.05, "s", "stroke observer: the film's relaxation time (identified)",
          1e-6, 1e4),
    Param("obs_d0", 0.0, "m", "stroke observer: the stroke R(d) is centred on (identified)",
          -1.0, 1.0),
    Param("rls_form", FORM_BOUNDED, "", "RLS form: 0 plain eq. (12); 1 bounded covariance "
          "(trace(P)/n <= p_max; identical to (12) under excitation, finite without it)",
          0, 1, integer=True, choices=FORMS),
    Param("p0", 1e4, "", "initial RLS covariance P0 = p0 I, in the scaled units of the regression "
          "(currents times 1 MOhm, so regressors in V and parameters O(1))", 1e-6, 1e12),
    Param("p_max", 1e4, "", "bounded form: upper bound of trace(P)/n (same units as p0)",
          1e-6, 1e12),
    Param("notch_rho", 0.95, "", "pole radius of the notch (28); closer to 1 is narrower and slower",
          0.0, 0.9999),
    Param("C_init", 1e-10, "F", "initial guess of C (initial theta; output before the first "
          "update; initial content of the post filter)", 1e-15, C_MAX),
    Param("Rs_init", 1e6, "Ohm", "initial guess of R_s (models 1, 2, 5)", 0.0, 1e9),
    Param("Rl_init", 1e10, "Ohm", "initial guess of R_l (model 1)", 1e3, RL_MAX),
    Param("excite_snr", 10.0, "", "excitation monitor: a sensing period updates the RLS only if "
          "the energy of its filtered current regressor exceeds excite_snr^2 times that of the "
          "current noise i_noise (10: 20 dB); 0 disables this test", 0.0, 1e6),
    Param("i_noise", 0.2e-6, "A", "RMS noise of the measured current assumed by the excitation "
          "monitor (the amplifier's i_noise)", 0.0, 1e-3),
    Param("excite_drop", 0.1, "", "excitation monitor: a half sensing period whose current-regressor "
          "energy is below excite_drop times half that of the smaller of the last two periods "
          "loses the excitation at once (an injection switched off); 0 disables this test",
          0.0, 0.5),
    Param("clip_run", 5, "", "excitation monitor: this many consecutive identical current "
          "samples mark a clipped (saturated) or dead current channel, and that sensing period "
          "does not update; 0 disables this test", 0, 1000000, integer=True),
)


def check_combination(p: dict) -> tuple[int, float | None]:
    """Refuse the parameter combinations the estimator cannot run (ParameterError).

    ``p``: the resolved parameters (each already within its declared range).  Returns
    (M, m): the integer comb length M = 1/(T_s f_e) of (27) the kernels run with, and m the
    non-integer ratio when the fractional-tap comb (``comb_fractional`` = 1) follows them
    (else None).
    """
    m = comb_ratio(p["T_s"], p["f_e"])
    frac = None
    if p["comb_fractional"] and not is_integer_ratio(m):
        # a fractional-tap comb follows the kernel (which runs without its post filter)
        if p["post_filter"] == 2:
            raise ParameterError(f"parameter post_filter = 2 (notch) needs an integer "
                                 f"M = 1/(T_s f_e), got {m:.9g}; use the comb (1)")
        frac = m
        M = int(m)
    else:
        M = comb_length(p["T_s"], p["f_e"])
    if p["tau_hp"] > 0.0 and p["model"] not in (2, 5):
        raise ParameterError(f"parameter tau_hp = {p['tau_hp']!r} s needs model 2 or 5 (the RC "
                             f"series regressions), got model {p['model']}; use tau_hp = 0")
    if p["v_clean_tau"] > 0.0 and not p["tau_hp"] > 0.0:
        raise ParameterError(f"parameter v_clean_tau = {p['v_clean_tau']!r} s needs the high-pass "
                             f"(tau_hp > 0), whose phase the cleaned injection is given")
    if p["v_clean_tau"] > 0.0 and frac is not None:
        raise ParameterError(f"parameter v_clean_tau = {p['v_clean_tau']!r} s needs an integer "
                             f"M = 1/(T_s f_e), got {m:.9g}")
    if p["kf_rest_rate"] > 0.0:
        if p["post_filter"] != 3:
            raise ParameterError(f"parameter kf_rest_rate = {p['kf_rest_rate']!r} 1/s needs "
                                 f"post_filter = 3 (comb + Kalman filter), got "
                                 f"{p['post_filter']}")
        if p["kf_rest_rate"] > p["kf_rate"]:
            raise ParameterError(f"parameter kf_rest_rate = {p['kf_rest_rate']!r} 1/s must not "
                                 f"exceed kf_rate = {p['kf_rate']!r} 1/s")
        if p["kf_motion_tau"] < p["T_s"]:
            raise ParameterError(f"parameter kf_motion_tau = {p['kf_motion_tau']!r} s must be at "
                                 f"least T_s = {p['T_s']!r} s")
        if not p["kf_motion_floor"] < p["kf_motion"]:
            raise ParameterError(f"parameter kf_motion_floor = {p['kf_motion_floor']!r} 1/s must "
                                 f"be below kf_motion = {p['kf_motion']!r} 1/s")
    if p["charge_fusion"]:
        if p["model"] != 5:
            raise ParameterError(f"parameter charge_fusion = 1 needs model 5 (the prewarped "
                                 f"trapezoidal regression, unbiased C and Rs at f_e), got model "
                                 f"{p['model']}")
        if p["v_clean_tau"] > 0.0:
            raise ParameterError(f"parameter charge_fusion = 1 needs v_clean_tau = 0 (the "
                                 f"cleaned voltage biases the anchor's C with Rs C), got "
                                 f"{p['v_clean_tau']!r} s")
        if frac is not None:
            raise ParameterError(f"parameter charge_fusion = 1 needs an integer "
                                 f"M = 1/(T_s f_e), got {m:.9g}")
        if p["cf_comb_lag"] > 0.0:
            lag = round(p["cf_comb_lag"] / p["T_s"])
            if p["post_filter"] != 3:
                raise ParameterError(f"parameter cf_comb_lag = {p['cf_comb_lag']!r} s needs "
                                     f"post_filter = 3 (the comb ahead of a Kalman filter), "
                                     f"got {p['post_filter']}")
            if not 1 <= lag < M:
                raise ParameterError(f"parameter cf_comb_lag = {p['cf_comb_lag']!r} s is "
                                     f"{lag} samples; it must be 1 to {M - 1} (less than "
                                     f"one sensing period)")
    if p["visco_tau"] > 0.0 and p["visco_tau"] < p["T_s"]:
        raise ParameterError(f"parameter visco_tau = {p['visco_tau']!r} s must be at least "
                             f"T_s = {p['T_s']!r} s (or 0: off)")
    if p["drift_track"]:
        if not p["visco_tau"] > 0.0:
            raise ParameterError(f"parameter drift_track = 1 needs the viscoelastic-aware map "
                                 f"(visco_tau > 0), got visco_tau = {p['visco_tau']!r} s")
        if p["calib_map"] != 0:
            raise ParameterError(f"parameter drift_track = 1 needs the paper's cubic "
                                 f"(calib_map = 0), got calib_map = {p['calib_map']}")
        if not p["drift_fc"] * M * p["T_s"] < 0.25:
            raise ParameterError(f"parameter drift_fc = {p['drift_fc']!r} Hz must be below a "
                                 f"quarter of the sensing rate, {0.25 / (M * p['T_s']):.6g} Hz")
    if p["observer"]:
        if p["obs_tau_v"] < p["T_s"]:
            raise ParameterError(f"parameter obs_tau_v = {p['obs_tau_v']!r} s must be at least "
                                 f"T_s = {p['T_s']!r} s")
        if not p["calib_a1"] > 0.0:
            raise ParameterError(f"parameter observer = 1 needs a calibrated map rising with C "
                                 f"(calib_a1 > 0), got calib_a1 = {p['calib_a1']!r} m")
    if p["post_filter"] == 3 and frac is not None:
        raise ParameterError(f"parameter post_filter = 3 (comb + Kalman filter) needs an integer "
                             f"M = 1/(T_s f_e), got {m:.9g}; use the comb (1)")
    if p["post_filter"] == 2:
        notch_coefficients(M, p["notch_rho"])   # validates before anything runs
    return M, frac
