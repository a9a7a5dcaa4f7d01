"""SelfSensingEstimatorCore: the self-sensing algorithm of Sec. III (Fig. 6).

Per sample (v_k, i_k):

1. prefilter F(z) (24)-(26) on y and on every regressor (with ``tau_hp`` > 0, issue 16, after a
   first-order high-pass on v and i that removes the slow currents the constant-C regression
   misreads);
2. RLS (12) with forgetting factor mu (13) on the regression of the chosen
   model (:mod:`deasense.core.estimator.models`), plain or bounded-covariance form
   (:mod:`deasense.core.estimator.rls`);
3. extraction of C, R_s (, R_l) from theta (14) -> ``C_raw``;
4. post filter of the capacitance: comb (29), notch (28) or (``post_filter`` = 3, issue 16)
   the comb followed by a constant-velocity Kalman filter with lead -> ``C_hat``;
   With ``charge_fusion`` = 1 (issue 16, :mod:`.charge`) that C_hat becomes the anchor of the
   charge path C = q / (v - Rs i), q the integrated current -> ``C_hat``;
5. calibration map -> ``d_hat`` (:mod:`deasense.core.estimator.calibration`): the paper's cubic polynomial
   or (``calib_map`` = 1, issue 16) the physics map of the cone.

Around them: the step must start where the last one ended (time discipline,
:func:`deasense.core.params.time_tolerance`), and the excitation monitor
(:mod:`.excitation`) decides whether steps 2-4 run at all: while the regression
is not excited, theta, P, C and the outputs hold their last good values
(``excited`` = 0) and the log gets a warning when that starts and ends.

Timing (docs/ARCHITECTURE.md): ``step(t, h, v, i)`` processes the pair received
at t as one sample of the paper's sampling sequence; afterwards the outputs are
the estimates after that sample.  The very first sample after ``initialize``
only primes the sample memories (a difference needs two samples; the
prefilter states start at that sample, as if it had been applied for ever,
instead of ramping from 0 V); the outputs then still show the initial guess.
``t`` itself only appears in error messages: the estimator is a discrete-time
algorithm and needs the step h = T_s, which it checks.

Performance.  The per-sample work is done by one closure per regression size
(``_kernel_c`` for models 3/4, ``_kernel_rc`` for 2/5, ``_kernel_full`` for 1),
with its whole state in closure cells: a cell access costs a fraction of an
attribute lookup, there is no call into rls.py/filters.py and each kernel
only contains the arithmetic of its model.  The arithmetic is the same as
that of the plain ``RLS``, the ``LowPass``,
``Comb`` and ``Notch`` filter classes and
``extract`` of the models; the estimator tests check the kernels
against a composition of those classes.  One more saving is exact algebra:
F is linear and time invariant, so F(v_k - v_{k-1}) = F(v)_k - F(v)_{k-1} and
F(i_{k-1}) = F(i)_{k-1}; only v and i are filtered, whatever the model.
"""
from __future__ import annotations

import math
from math import fsum

from .calibration import FUNCTIONS as CALIBRATION_MAPS, MAPS, stroke
from .charge import charge_fusion
from ..errors import ParameterError, StepError
from .filters import FractionalComb, comb_length, comb_ratio, is_integer_ratio, notch_coefficients
from .models import C_MAX, MODELS, N_PARAMS, R_SCALE, RL_MAX, capacitance_gain, theta_of
from ..params import TIME_TOL_STEP, TIME_TOL_TIME, CoreBase, Param, Signal, check_finite, check_step, resolve
from .excitation import NO_CLIP, ZERO_REPEATS, ExcitationMonitor, noise_energy
from .rls import FORM_BOUNDED, FORMS

POST_FILTERS = {0: "none", 1: "comb (29), M = 1/(T_s f_e)", 2: "notch (28) at f_e, unit DC gain",
                3: "comb (29), then a constant-velocity Kalman filter with lead kf_lead (issue 16)"}

STATE_VERSION = 2


class SelfSensingEstimatorCore(CoreBase):
    """Online estimate of C (and R_s, R_l) from measured voltage and current, and of the stroke."""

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
              "3 comb (29) then a constant-velocity Kalman filter whose output is led by kf_lead "
              "(issue 16)", 0, 3, integer=True, choices=POST_FILTERS),
        Param("tau_hp", 0.0, "s", "time constant of a first-order high-pass on v and i ahead of the "
              "prefilter (models 2 and 5; issue 16): removes the slow actuation current and the "
              "C-dot v current that the constant-C regression (20) misreads as capacitance; "
              "0 disables it (the paper)", 0.0, 1.0),
        Param("v_clean_tau", 0.0, "s", "with tau_hp > 0: the voltage regressor is the sensing "
              "injection alone, its phasor at f_e averaged over this time (the second difference "
              "of v demodulated; a cumulative average until then), instead of the measured "
              "voltage: the injection's amplitude and phase are stationary, so this removes the "
              "voltage channel's noise (issue 16); 0 uses the measured voltage (the paper)",
              0.0, 10.0),
        Param("kf_rate", 241.0, "1/s", "post_filter 3: the Kalman filter's motion model: the "
              "random acceleration of C has the spectral density kf_rate^3 times the variance of the "
              "comb output it filters (only that ratio sets the gains; larger follows faster, "
              "smooths less)", 1e-3, 1e6),
        Param("kf_lead", 0.475e-3, "s", "post_filter 3: the output is the Kalman filter's C plus "
              "kf_lead times its rate, compensating the delay of the chain ahead of it (the comb's "
              "group delay (M - 1) T_s / 2 is 0.475 ms at the defaults)", 0.0, 0.1),
        Param("kf_rest_rate", 0.0, "1/s", "post_filter 3: adaptive motion model (issue 16): "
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
              "blended with the anchor by voltage; needs model 5, without v_clean_tau; issue 16, "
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
              "during a snap-through; 0 trusts it alike at rest and in motion", 0.0, 1.0),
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
              "issue 16, docs/BEST.md)", 0, 1, integer=True, choices=MAPS),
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

    INPUTS = (
        Signal("v", "V", "measured DEA voltage"),
        Signal("i", "A", "measured DEA current, positive when charging"),
    )

    OUTPUTS = (
        Signal("C_hat", "F", "capacitance estimate after the post filter"),
        Signal("C_raw", "F", "capacitance estimate before the post filter (held at its previous value "
               "while the extraction is singular)"),
        Signal("Rs_hat", "Ohm", "series resistance estimate (models 1, 2, 5); 0.0 for models 3, 4 "
               "(not estimated)"),
        Signal("Rl_hat", "Ohm", "leakage resistance estimate (model 1), capped at 1e15; 0.0 for "
               "models 2 to 5 (not estimated, R_l = infinity assumed)"),
        Signal("d_hat", "m", "stroke from C_hat by the calibration map (calib_map: the polynomial "
               "or the physics map)"),
        Signal("residual", "V", "a-priori prediction error y' - phi'^T theta_{k-1} of the filtered "
               "regression (0 before the first update)"),
        Signal("rls_resets", "", "number of RLS covariance resets: updates discarded because they "
               "were not finite, or (plain form) a covariance that lost positive definiteness; "
               "0 in normal operation"),
        Signal("excited", "", "1 while the regression is excited enough to update the estimates, "
               "0 while C_hat, d_hat and the RLS are held at their last good values "
               "(excitation monitor, judged once per sensing period)"),
    )

    def __init__(self, **params):
        p = resolve(self.PARAMETERS, params)
        self.params = p
        m = comb_ratio(p["T_s"], p["f_e"])
        self._frac = None
        if p["comb_fractional"] and not is_integer_ratio(m):
            # issue 12: a fractional-tap comb wraps the kernel (run with post filter 0)
            if p["post_filter"] == 2:
                raise ParameterError(f"parameter post_filter = 2 (notch) needs an integer "
                                     f"M = 1/(T_s f_e), got {m:.9g}; use the comb (1)")
            self._frac = m
            self.M = int(m)
        else:
            self.M = comb_length(p["T_s"], p["f_e"])
        self.n = N_PARAMS[p["model"]]
        if p["tau_hp"] > 0.0 and p["model"] not in (2, 5):
            raise ParameterError(f"parameter tau_hp = {p['tau_hp']!r} s needs model 2 or 5 (the RC "
                                 f"series regressions), got model {p['model']}; use tau_hp = 0")
        if p["v_clean_tau"] > 0.0 and not p["tau_hp"] > 0.0:
            raise ParameterError(f"parameter v_clean_tau = {p['v_clean_tau']!r} s needs the high-pass "
                                 f"(tau_hp > 0), whose phase the cleaned injection is given")
        if p["v_clean_tau"] > 0.0 and self._frac is not None:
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
            if self._frac is not None:
                raise ParameterError(f"parameter charge_fusion = 1 needs an integer "
                                     f"M = 1/(T_s f_e), got {m:.9g}")
            if p["cf_comb_lag"] > 0.0:
                lag = round(p["cf_comb_lag"] / p["T_s"])
                if p["post_filter"] != 3:
                    raise ParameterError(f"parameter cf_comb_lag = {p['cf_comb_lag']!r} s needs "
                                         f"post_filter = 3 (the comb ahead of a Kalman filter), "
                                         f"got {p['post_filter']}")
                if not 1 <= lag < self.M:
                    raise ParameterError(f"parameter cf_comb_lag = {p['cf_comb_lag']!r} s is "
                                         f"{lag} samples; it must be 1 to {self.M - 1} (less than "
                                         f"one sensing period)")
        if p["post_filter"] == 3 and self._frac is not None:
            raise ParameterError(f"parameter post_filter = 3 (comb + Kalman filter) needs an integer "
                                 f"M = 1/(T_s f_e), got {m:.9g}; use the comb (1)")
        self.messages = []
        if p["post_filter"] == 2:
            notch_coefficients(self.M, p["notch_rho"])   # validates before anything runs
        self.initialize(0.0)

    # ------------------------------------------------------------------ contract
    def initialize(self, t0: float = 0.0) -> None:
        """Fresh estimator: theta from the initial guesses, P = p0 I, filters at rest."""
        p = self.params
        model = p["model"]
        if not math.isfinite(t0):
            raise StepError(f"initial time t0 = {t0!r} is not finite")
        kernel = {1: _kernel_c, 2: _kernel_rc, 3: _kernel_full}[self.n]
        self.t0 = float(t0)
        self.C_hat = self.C_raw = p["C_init"]
        self.Rs_hat = p["Rs_init"] if model in (1, 2, 5) else 0.0
        self.Rl_hat = p["Rl_init"] if model == 1 else 0.0
        self.d_hat = stroke(p["C_init"], p["c_ref"], p["calib_a0"], p["calib_a1"],
                            p["calib_a2"], p["calib_a3"], p["calib_map"])
        self.residual = 0.0
        self.rls_resets = 0
        self.excited = 1.0
        kp = p if self._frac is None else dict(p, post_filter=0)
        self.step, self._get, self._put, self._time = kernel(self, kp, self.M, self.t0)
        if self._frac is not None:
            # issue 12: a fractional-tap comb after the kernel (run without its post filter)
            self.step, self._get, self._put = _fractional_comb(
                self, p, (self.step, self._get, self._put), self._frac)
        if p["charge_fusion"]:
            # issue 16: the charge path, the kernel's C_hat its anchor
            self.step, self._get, self._put = charge_fusion(
                self, p, (self.step, self._get, self._put), self.M)

    @property
    def time(self) -> float:
        """The time [s] reached by the last step (the start time after ``initialize``)."""
        return self._time()

    def step(self, t: float, h: float, v: float, i: float) -> None:
        """Process the sample (v [V], i [A]) received at t; outputs are then valid at t + h.

        Raises StepError, before changing any state, if h differs from T_s
        (relative 1e-6), t is not the time the last step ended at
        (:func:`deasense.core.params.time_tolerance`) or an input is not finite.  (``initialize`` replaces
        this method on the instance by the model's kernel; this body only
        serves calls through the class.)
        """
        return self.__dict__["step"](t, h, v, i)

    def get_state(self) -> dict:
        """Everything that evolves: RLS theta and P, filter memories, comb ring, outputs."""
        return {"version": STATE_VERSION, "model": self.params["model"], "M": self.M,
                "kernel": self._get(),
                "outputs": {s.name: getattr(self, s.name) for s in self.OUTPUTS}}

    def set_state(self, state: dict) -> None:
        """Exact restore of a :meth:`get_state` result of an estimator with the same parameters."""
        try:
            if (state["version"], state["model"], state["M"]) != (STATE_VERSION, self.params["model"], self.M):
                raise ParameterError(
                    f"state of model {state['model']}, M = {state['M']} (version {state['version']}) does not "
                    f"fit this estimator (model {self.params['model']}, M = {self.M})")
            outputs = {s.name: float(state["outputs"][s.name]) for s in self.OUTPUTS}
            self._put(state["kernel"])
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise ParameterError(f"malformed estimator state: {exc!r}") from exc
        outputs["rls_resets"] = int(outputs["rls_resets"])
        outputs["excited"] = 1.0 if outputs["excited"] else 0.0
        self.__dict__.update(outputs)

    # ------------------------------------------------------------------ offline helper
    def process(self, v, i, t0: float | None = None, outputs=None) -> dict:
        """Run ``step`` over whole sequences of samples; returns {output name: list}.

        Continues from the current state (call ``initialize`` first for a fresh
        run).  ``outputs``: names to record (default all).  Sample k is
        delivered at t0 + k T_s (t0 defaults to :attr:`time`, where the last
        step ended).
        """
        names = [s.name for s in self.OUTPUTS] if outputs is None else list(outputs)
        v = list(v)
        i = list(i)
        if len(v) != len(i):
            raise ParameterError(f"process: {len(v)} voltage samples but {len(i)} current samples")
        Ts = self.params["T_s"]
        t0 = self.time if t0 is None else float(t0)
        res = {n: [] for n in names}
        rec = [(res[n].append, n) for n in names]
        step = self.step
        for k in range(len(v)):
            step(t0 + k * Ts, Ts, float(v[k]), float(i[k]))
            for append, n in rec:
                append(getattr(self, n))
        return res


# ---------------------------------------------------------------------- kernels
#
# The three kernels below share their structure; they are written out per size
# because every avoided call, branch and lookup counts at ~1 us per sample.
# Common pieces (one place to read them):
#   guard:   lo <= h <= hi, dt^2 <= tol2 + rt2 tn^2 (dt = t - tn, tn the time reached
#            by the last step) and (v - v + i - i) == 0.0 is True exactly for a step of
#            T_s (1 +- 1e-6) from where the last one ended (params.time_tolerance; the
#            squared form implies the official one) with finite v and i; only when it
#            fails are the official checks params.check_step / check_finite called, which
#            raise (or, at the rounding border, accept) - before any state changes.
#   monitor: per sample the energy of the filtered current regressor and the run of
#            identical currents; once per sensing period ExcitationMonitor.judge
#            (excitation.py), which may revert theta, P, C and the outputs to the
#            last good state; while not excited the RLS and the post filter stand still.
#   RLS:     as deasense.rls.RLS (same operation order, so bit-identical).
#   comb:    as deasense.filters.Comb; notch: as deasense.filters.Notch.

def _fractional_comb(core, p, kernel, m):
    """The kernel (run without post filter) followed by a :class:`FractionalComb` of length m
    on C_raw -> C_hat, d_hat (issue 12: a non-integer M with ``comb_fractional`` = 1)."""
    kstep, kget, kput = kernel
    use = p["post_filter"] == 1
    fc = FractionalComb(m, p["C_init"])
    cref, a0, a1, a2, a3 = p["c_ref"], p["calib_a0"], p["calib_a1"], p["calib_a2"], p["calib_a3"]
    dmap = CALIBRATION_MAPS[p["calib_map"]]
    first = [1]

    def step(t, h, v, i):
        kstep(t, h, v, i)          # raises before any change on a refused sample
        if first[0]:               # the kernel's priming sample leaves the outputs alone
            first[0] = 0
            return
        if use:
            ch = fc.step(core.C_raw)
            core.C_hat = ch
            core.d_hat = dmap(ch, cref, a0, a1, a2, a3)

    def get():
        st = kget()
        st["fractional_comb"] = dict(fc.get_state(), first=first[0])
        return st

    def put(st):
        fst = st["fractional_comb"]
        kput(st)
        fc.set_state(fst)
        first[0] = int(fst["first"])

    return step, get, put


def _refuse(t, h, v, i, Ts, now):
    check_step(t, h, Ts, now=now, core="estimator")
    check_finite("v", v, t)
    check_finite("i", i, t)


def _common(p, M):
    """Constants shared by the kernels."""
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


def _outputs(core):
    return (core.C_hat, core.C_raw, core.Rs_hat, core.Rl_hat, core.d_hat)


def _publish(core, outs, excited):
    core.C_hat, core.C_raw, core.Rs_hat, core.Rl_hat, core.d_hat = outs
    core.excited = excited


def _notch_rest(notch, x0):
    b0, b1, b2, a1, a2 = notch
    s2 = (b2 - a2) * x0
    return (b1 - a1) * x0 + s2, s2


def _post_filter(core, c, M, x0):
    """The tail every kernel shares: post filter of C_raw -> C_hat (comb (29), M taps, with an
    exact re-summation once per period so the running sum cannot drift; notch (28); or none),
    then the calibration map -> d_hat.  Arithmetic as filters.Comb / filters.Notch and
    calibration.polynomial (bit-identical) / calibration.physics_map (to rounding: the tail
    multiplies by 1/c_ref); post filter 3 is :class:`_CombKalman`.

    Returns ``post(C)`` (one call per sample, it sets ``C_raw``, ``C_hat`` and ``d_hat`` on
    the core), ``rest(x)`` (the filter at rest at x, after a hold), and the filter's part of
    the kernel state: ``get()``, ``check(state)`` (validates, changes nothing) and
    ``put(checked)``.
    """
    pf, icref = c["pf"], c["icref"]
    nb0, nb1, nb2, na1, na2 = notch = c["notch"]
    a0, a1, a2, a3 = c["calib"]
    invM = 1.0 / M
    ring = [x0] * M
    j = 0
    sc = fsum(ring)
    s1, s2 = _notch_rest(notch, x0)

    if pf == 1:
        def post(C):
            nonlocal j, sc
            sc += C - ring[j]
            ring[j] = C
            j += 1
            if j == M:             # exact re-summation once per period: no drift
                j = 0
                sc = fsum(ring)
            Ch = sc * invM
            x = Ch * icref - 1.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
    elif pf == 2:
        def post(C):
            nonlocal s1, s2
            Ch = nb0 * C + s1
            s1 = nb1 * C - na1 * Ch + s2
            s2 = nb2 * C - na2 * Ch
            x = Ch * icref - 1.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
    else:
        def post(C):
            x = C * icref - 1.0
            core.C_hat = C
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
    kal = None
    if pf == 3:
        kal = _CombKalman(core, c, M, ring, x0)
        post = kal.step
        core.comb_output = kal.comb    # read once per period (charge fusion's cf_comb_lag)
    if c["cmap"] == 1 and pf != 3:
        # the physics map (calibration.physics_map): same filters, s = sqrt(max(x, 0)) for x;
        # separate closures so that the paper's path stays exactly as it was
        sqrt = math.sqrt
        if pf == 1:
            def post(C):
                nonlocal j, sc
                sc += C - ring[j]
                ring[j] = C
                j += 1
                if j == M:
                    j = 0
                    sc = fsum(ring)
                Ch = sc * invM
                x = Ch * icref - 1.0
                x = sqrt(x) if x > 0.0 else 0.0
                core.C_hat = Ch
                core.C_raw = C
                core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
        elif pf == 2:
            def post(C):
                nonlocal s1, s2
                Ch = nb0 * C + s1
                s1 = nb1 * C - na1 * Ch + s2
                s2 = nb2 * C - na2 * Ch
                x = Ch * icref - 1.0
                x = sqrt(x) if x > 0.0 else 0.0
                core.C_hat = Ch
                core.C_raw = C
                core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))
        else:
            def post(C):
                x = C * icref - 1.0
                x = sqrt(x) if x > 0.0 else 0.0
                core.C_hat = C
                core.C_raw = C
                core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))

    def rest(x):
        nonlocal j, sc, s1, s2
        ring[:] = [x] * M
        j = 0
        sc = fsum(ring)
        s1, s2 = _notch_rest(notch, x)
        if pf == 3:
            kal.put(kal.rest_state(x))

    def get():
        st = {"ring": list(ring), "j": j, "comb_sum": sc, "notch": [s1, s2]}
        if pf == 3:
            st["kalman"] = kal.get()
        return st

    def check(st):
        return (_floats(st["ring"], M, "ring"), int(st["j"]), float(st["comb_sum"]),
                _floats(st["notch"], 2, "notch"),
                _floats(st["kalman"], kal.size, "kalman") if pf == 3 else None)

    def put(checked):
        nonlocal j, sc, s1, s2
        rg, j, sc, (s1, s2), kalst = checked
        ring[:] = rg               # post() holds a reference to this very list
        if pf == 3:
            kal.put(kalst)

    return post, rest, get, check, put


class _CombKalman:
    """Post filter 3 (issue 16): the comb (29), then a constant-velocity Kalman filter on its
    output y_k with state (c, c_dot) [F, F/s]:

        predict  x = F x,  P = F P F' + Q,  F = [[1, T_s], [0, 1]],
                 Q = q [[T_s^3/3, T_s^2/2], [T_s^2/2, T_s]],  q = kf_rate^3   (random acceleration)
        update   K = P H' / (H P H' + 1),  x += K (y - H x),  P = (I - K H) P,  H = [1, 0]

    (measurement variance 1: P is in units of it, and only q's ratio to it sets the gain),
    and the output C_hat = c + kf_lead c_dot: zero lag for a linearly changing C after the comb's
    own delay (M - 1) T_s / 2 and, with tau_hp, the prefilter's.  The comb runs exactly as in
    post filter 1 (same ring, same exact re-summation once per period).  ``C_raw`` is the
    regression's value as always; ``d_hat`` is the calibration map of C_hat.
    """

    P0 = 1e6   # initial variance of c in units of the measurement variance (c follows y at once)

    def __init__(self, core, c, M, ring, x0):
        if c["kf_rest"] > 0.0:
            self.size = 13
            self._adaptive(core, c, M, ring, x0)
            return
        self.size = 7
        Ts, q, lead = c["Ts"], c["kf_q"], c["kf_lead"]
        q11, q12, q22 = q * Ts ** 3 / 3.0, q * Ts ** 2 / 2.0, q * Ts
        icref = c["icref"]
        a0, a1, a2, a3 = c["calib"]
        phys = c["cmap"] == 1
        sqrt = math.sqrt
        invM = 1.0 / M
        self.rest_state = lambda x: [x, 0.0, self.P0, 0.0, self.P0, 0, fsum(ring)]
        st = self.rest_state(x0)
        xc, xv, P11, P12, P22, j, sc = st
        j = int(j)

        def step(C):
            nonlocal xc, xv, P11, P12, P22, j, sc
            sc += C - ring[j]
            ring[j] = C
            j += 1
            if j == M:
                j = 0
                sc = fsum(ring)
            yk = sc * invM
            # predict
            xc += Ts * xv
            P11 += Ts * (2.0 * P12 + Ts * P22) + q11
            P12 += Ts * P22 + q12
            P22 += q22
            # update
            s = 1.0 / (P11 + 1.0)
            k1 = P11 * s
            k2 = P12 * s
            e = yk - xc
            xc += k1 * e
            xv += k2 * e
            P22 -= k2 * P12
            P12 -= k1 * P12
            P11 -= k1 * P11
            Ch = xc + lead * xv
            x = Ch * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))

        def get():
            return [xc, xv, P11, P12, P22, j, sc]

        def comb():
            return sc * invM

        def put(v):
            nonlocal xc, xv, P11, P12, P22, j, sc
            xc, xv, P11, P12, P22 = (float(a) for a in v[:5])
            j = int(v[5])
            sc = float(v[6])

        self.step, self.get, self.put, self.comb = step, get, put, comb

    def _adaptive(self, core, c, M, ring, x0):
        """kf_rest_rate > 0 (issue 16, docs/BEST.md): the rate of the filter above is scheduled
        per sample, r_k = r_rest + (r_fast - r_rest) clip((m_k - m_0) / (kf_motion - m_0), 0, 1),
        q_k = r_k^3 (m_0 = kf_motion_floor: the indicator's noise floor counts as rest), on a
        motion indicator m_k = m_{k-1} + a (|c_dot_f / y_k| - m_{k-1}), a = T_s / kf_motion_tau,
        from a second filter (c_f, c_dot_f) at the fixed rate r_fast = kf_rate on the same comb
        output y_k (its velocity, not the scheduled filter's own, so that the detection does not
        wait for the slow filter).  At rest the output averages over ~1/r_rest (the current
        channel's noise tails were the peaks), in a snap-through it has kf_rate's bandwidth."""
        Ts, lead = c["Ts"], c["kf_lead"]
        rf, rr, am, m0 = c["kf_fast"], c["kf_rest"], c["kf_am"], c["kf_floor"]
        iv0 = 1.0 / (c["kf_v0"] - m0)
        dr = rf - rr
        qf = rf ** 3
        f11, f12, f22 = qf * Ts ** 3 / 3.0, qf * Ts ** 2 / 2.0, qf * Ts
        t3, t2 = Ts ** 3 / 3.0, Ts ** 2 / 2.0
        icref = c["icref"]
        a0, a1, a2, a3 = c["calib"]
        phys = c["cmap"] == 1
        sqrt = math.sqrt
        invM = 1.0 / M
        P0 = self.P0
        self.rest_state = lambda x: [x, 0.0, P0, 0.0, P0, 0, fsum(ring), x, 0.0, P0, 0.0, P0, 0.0]
        xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m = self.rest_state(x0)

        def step(C):
            nonlocal xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m
            sc += C - ring[j]
            ring[j] = C
            j += 1
            if j == M:
                j = 0
                sc = fsum(ring)
            yk = sc * invM
            # the fixed-rate filter (the motion indicator)
            fc += Ts * fv
            F11 += Ts * (2.0 * F12 + Ts * F22) + f11
            F12 += Ts * F22 + f12
            F22 += f22
            s = 1.0 / (F11 + 1.0)
            k1 = F11 * s
            k2 = F12 * s
            e = yk - fc
            fc += k1 * e
            fv += k2 * e
            F22 -= k2 * F12
            F12 -= k1 * F12
            F11 -= k1 * F11
            m += am * ((abs(fv / yk) if yk > 0.0 else 1e300) - m)
            w = (m - m0) * iv0
            r = rf if w >= 1.0 else (rr + dr * w if w > 0.0 else rr)
            q = r * r * r
            # the scheduled filter
            xc += Ts * xv
            P11 += Ts * (2.0 * P12 + Ts * P22) + q * t3
            P12 += Ts * P22 + q * t2
            P22 += q * Ts
            s = 1.0 / (P11 + 1.0)
            k1 = P11 * s
            k2 = P12 * s
            e = yk - xc
            xc += k1 * e
            xv += k2 * e
            P22 -= k2 * P12
            P12 -= k1 * P12
            P11 -= k1 * P11
            Ch = xc + lead * xv
            x = Ch * icref - 1.0
            if phys:
                x = sqrt(x) if x > 0.0 else 0.0
            core.C_hat = Ch
            core.C_raw = C
            core.d_hat = a0 + x * (a1 + x * (a2 + x * a3))

        def get():
            return [xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m]

        def comb():
            return sc * invM

        def put(v):
            nonlocal xc, xv, P11, P12, P22, j, sc, fc, fv, F11, F12, F22, m
            xc, xv, P11, P12, P22 = (float(a) for a in v[:5])
            j = int(v[5])
            sc = float(v[6])
            fc, fv, F11, F12, F22, m = (float(a) for a in v[7:13])

        self.step, self.get, self.put, self.comb = step, get, put, comb


def _floats(seq, n, what):
    out = [float(x) for x in seq]
    if len(out) != n:
        raise ParameterError(f"state {what} has {len(out)} entries, expected {n}")
    return out


def _monitor_state(jp, ee, flat, ifl, nf, il, ex, mon):
    return {"period_sample": jp, "energy": ee, "flat": flat, "i_flat": ifl, "run": nf,
            "i_last": il, "excited": ex, "monitor": mon.get_state()}


def _monitor_put(st, mon, n):
    m = st["monitor"]
    mon.set_state(m, n)
    return (int(st["period_sample"]), float(st["energy"]), int(st["flat"]), float(st["i_flat"]),
            int(st["run"]), float(st["i_last"]), int(st["excited"]))


def _kernel_rc(core, p, M, t0):
    """Models 2 (20) and 5 (prewarped trapezoidal): y = dv, phi = R0 [i_k, i_{k-1}]."""
    c = _common(p, M)
    lo, hi, Ts, b, imu = c["lo"], c["hi"], c["Ts"], c["b"], c["imu"]
    bounded, p0, lim = c["bounded"], c["p0"], 2.0 * c["p_max"]
    kC, den_min = c["kC"], c["den_min"]
    tol2, rt2, nclip = c["tol2"], c["rt2"], c["nclip"]
    trap = p["model"] == 5
    ah = c["ah"]                   # high-pass (tau_hp, issue 16): y = ah (y + x - x_last)
    hp = ah > 0.0
    hv = hc = 0.0                  # high-passed v [V], i [A]
    lv = lc = 0.0                  # their last inputs
    # v_clean_tau (issue 16): the injection's phasor from the demodulated second difference of v
    bmin = c["vclean"]
    clean = bmin > 0.0
    wk = 2.0 * math.pi * p["f_e"] * Ts
    cosT = [math.cos(wk * k) for k in range(M)]
    sinT = [math.sin(wk * k) for k in range(M)]
    g = 1.0 / (1.0 - complex(math.cos(wk), -math.sin(wk))) ** 2
    gr, gi = g.real, g.imag
    ph = 0                         # phase index k mod M of this sample
    Ar = Ai = 0.0                  # averaged phasor of 2 d2v e^{-j w k} [V]
    v1 = v2 = 0.0                  # the last two measured voltages [V]
    ncnt = 0                       # samples averaged so far (cumulative start)
    R0 = R_SCALE
    hR0 = 0.5 * R_SCALE
    C0 = p["C_init"]

    tn = float(t0)
    primed = 0
    fv = fi = 0.0
    t1, t2 = c["theta"]
    P11 = P22 = p0
    P12 = 0.0
    C = C0
    post, rest, post_get, post_check, post_put = _post_filter(core, c, M, C0)
    n_reset = 0
    jp = 0                         # samples of the current sensing period (excitation.py)
    ee = 0.0                       # their current-regressor energy [V^2]
    flat = 0                       # 1 once a clipped stretch was seen in this period
    ifl = il = 0.0                 # current of that stretch; last distinct current [A]
    nf = 0                         # repeats of il so far
    ex = 1                         # RLS updating (1) or estimates held (0)
    edrop = -1.0                   # half-period energy below which it is lost at once
    half = M // 2 if M >= 4 else 0
    ncl = NO_CLIP                  # clip test armed after the first excited period
    mon = ExcitationMonitor(core, c["e_min"], p["excite_drop"],
                            (t1, t2, P11, P12, P22, C, _outputs(core)))
    judge = mon.judge

    def step(t, h, v, i):
        nonlocal tn, primed, fv, fi, t1, t2, P11, P12, P22, C, n_reset
        nonlocal jp, ee, flat, ifl, nf, il, ex, edrop, ncl, hv, hc, lv, lc
        nonlocal ph, Ar, Ai, v1, v2, ncnt
        dt = t - tn
        if not (lo <= h <= hi and dt * dt <= tol2 + rt2 * tn * tn and (v - v + i - i) == 0.0):
            _refuse(t, h, v, i, Ts, tn)
        tn = t + h
        if not primed:
            if hp:                 # the high-pass at rest at this sample: output 0
                lv = 0.0 if clean else v
                lc = i
                fv = fi = 0.0
                v1 = v2 = v
                ph = 1
            else:
                fv = v
                fi = i * R0
            il = i
            primed = 1
            return
        if jp == M:                # a sensing period since the last verdict
            back = judge(t, ee, flat, ifl, (t1, t2, P11, P12, P22, C, _outputs(core)))
            jp = 0
            ee = 0.0
            flat = 0
            if back is not None:   # lost: back to the last good state, held
                t1, t2, P11, P12, P22, C, outs = back
                _publish(core, outs, 0.0)
            elif mon.excited != ex:
                rest(core.C_hat)
                core.excited = 1.0
            ex = mon.excited
            edrop = mon.e_drop
            ncl = nclip if mon.armed else NO_CLIP
        # prefilter (24)-(26) on v and i; y' and phi' follow exactly (module doc)
        if hp:                     # issue 16: slow currents removed ahead of the prefilter
            if clean:              # the injection alone, from its averaged phasor
                d2 = v - 2.0 * v1 + v2
                v2 = v1
                v1 = v
                co = cosT[ph]
                si = sinT[ph]
                ncnt += 1
                bb = bmin if ncnt * bmin >= 1.0 else 1.0 / ncnt
                Ar += bb * (2.0 * d2 * co - Ar)
                Ai += bb * (-2.0 * d2 * si - Ai)
                ph += 1
                if ph == M:
                    ph = 0
                vin = (Ar * gr - Ai * gi) * co - (Ar * gi + Ai * gr) * si
                hv = ah * (hv + vin - lv)
                lv = vin
            else:
                hv = ah * (hv + v - lv)
                lv = v
            hc = ah * (hc + i - lc)
            lc = i
            fvn = fv + b * (hv - fv)
            p1 = fi + b * (hc * R0 - fi)
        else:
            fvn = fv + b * (v - fv)
            p1 = fi + b * (i * R0 - fi)
        p2 = fi
        y = fvn - fv
        fv = fvn
        fi = p1
        jp += 1
        ee += p1 * p1
        if jp == half and ee < edrop and ex:     # energy collapsed within the period
            back = mon.lose_drop(t, ee)
            t1, t2, P11, P12, P22, C, outs = back
            _publish(core, outs, 0.0)
            ex = 0
        if i == il:
            nf += 1
            if nf >= ncl or (nf >= ZERO_REPEATS and i == 0.0 and ncl < NO_CLIP):
                flat = 1
                ifl = i
                if ex:             # clipped or dead channel: hold at once, not at the period end
                    back = mon.lose(t, f"the current is flat at i = {i:.6g} A for {nf + 1} "
                                       f"samples (clipped at the sensor's range or a dead channel)")
                    t1, t2, P11, P12, P22, C, outs = back
                    _publish(core, outs, 0.0)
                    ex = 0
        else:
            nf = 0
            il = i
        if not ex:                 # held: no update, no wind-up
            core.residual = y - (t1 * p1 + t2 * p2)
            return
        # RLS (12)
        g1 = P11 * p1 + P12 * p2
        g2 = P12 * p1 + P22 * p2
        e = y - (t1 * p1 + t2 * p2)
        s = 1.0 / (1.0 + p1 * g1 + p2 * g2)
        k = e * s
        n1 = t1 + g1 * k
        n2 = t2 + g2 * k
        q11 = (P11 - g1 * g1 * s) * imu
        q12 = (P12 - g1 * g2 * s) * imu
        q22 = (P22 - g2 * g2 * s) * imu
        if bounded:
            tr = q11 + q22
            if tr > lim:
                f = lim / tr
                q11 *= f
                q12 *= f
                q22 *= f
            if not (q11 > 0.0 and q11 * q22 > q12 * q12):
                q11 = q22 = p0
                q12 = 0.0
        elif not (q11 > 0.0 and q11 * q22 > q12 * q12):   # plain form: P collapsed (rls.py)
            q11 = q22 = p0
            q12 = 0.0
            n_reset += 1
            core.rls_resets = n_reset
        chk = n1 + n2 + q11 + q22
        if chk - chk == 0.0:
            t1 = n1
            t2 = n2
            P11 = q11
            P12 = q12
            P22 = q22
        else:                      # non-finite update (wind-up overflow): discard it
            P11 = P22 = p0
            P12 = 0.0
            n_reset += 1
            core.rls_resets = n_reset
        # extraction: (20) C = T_s/(theta1+theta2), Rs = theta1; model 5: 2K/(..), (theta1-theta2)/2
        den = t1 + t2
        if den > den_min:          # otherwise singular: hold C
            C = kC / den
        post(C)                    # post filter (29)/(28), C_hat, C_raw, d_hat
        core.Rs_hat = hR0 * (t1 - t2) if trap else R0 * t1
        core.residual = e

    def get():
        st = {"time": tn, "primed": primed, "fv": fv, "fi": fi, "theta": [t1, t2],
              "P": [P11, P12, P22], "C_raw": C, "n_reset": n_reset, **post_get(),
              "excitation": _monitor_state(jp, ee, flat, ifl, nf, il, ex, mon)}
        if hp:
            st["high_pass"] = [hv, hc, lv, lc]
        if clean:
            st["v_clean"] = [ph, Ar, Ai, v1, v2, ncnt]
        return st

    def put(st):
        nonlocal tn, primed, fv, fi, t1, t2, P11, P12, P22, C, n_reset
        nonlocal jp, ee, flat, ifl, nf, il, ex, edrop, ncl, hv, hc, lv, lc
        nonlocal ph, Ar, Ai, v1, v2, ncnt
        th = _floats(st["theta"], 2, "theta")
        cst = _floats(st["v_clean"], 6, "v_clean") if clean else None
        hst = _floats(st["high_pass"], 4, "high_pass") if hp else None
        P = _floats(st["P"], 3, "P")
        pst = post_check(st)
        mst = _monitor_put(st["excitation"], mon, 6)
        tn, primed, fv, fi = float(st["time"]), int(st["primed"]), float(st["fv"]), float(st["fi"])
        t1, t2 = th
        P11, P12, P22 = P
        if hp:
            hv, hc, lv, lc = hst
        if clean:
            ph, Ar, Ai, v1, v2, ncnt = int(cst[0]) % M, cst[1], cst[2], cst[3], cst[4], int(cst[5])
        C = float(st["C_raw"])
        post_put(pst)
        n_reset = int(st["n_reset"])
        jp, ee, flat, ifl, nf, il, ex = mst
        edrop = mon.e_drop
        ncl = nclip if mon.armed else NO_CLIP

    return step, get, put, lambda: tn


def _kernel_c(core, p, M, t0):
    """Models 3 (23) and 4 (backward Euler): y = dv, phi = R0 i_{k-1} (3) or R0 i_k (4)."""
    c = _common(p, M)
    lo, hi, Ts, b, imu = c["lo"], c["hi"], c["Ts"], c["b"], c["imu"]
    bounded, p0, lim = c["bounded"], c["p0"], c["p_max"]
    kC, den_min = c["kC"], c["den_min"]
    tol2, rt2, nclip = c["tol2"], c["rt2"], c["nclip"]
    backward = p["model"] == 4
    R0 = R_SCALE
    C0 = p["C_init"]

    tn = float(t0)
    primed = 0
    fv = fi = 0.0
    (t1,) = c["theta"]
    P11 = p0
    C = C0
    post, rest, post_get, post_check, post_put = _post_filter(core, c, M, C0)
    n_reset = 0
    jp = 0
    ee = 0.0
    flat = 0
    ifl = il = 0.0
    nf = 0
    ex = 1
    edrop = -1.0
    half = M // 2 if M >= 4 else 0
    ncl = NO_CLIP                  # clip test armed after the first excited period
    mon = ExcitationMonitor(core, c["e_min"], p["excite_drop"], (t1, P11, C, _outputs(core)))
    judge = mon.judge

    def step(t, h, v, i):
        nonlocal tn, primed, fv, fi, t1, P11, C, n_reset
        nonlocal jp, ee, flat, ifl, nf, il, ex, edrop, ncl
        dt = t - tn
        if not (lo <= h <= hi and dt * dt <= tol2 + rt2 * tn * tn and (v - v + i - i) == 0.0):
            _refuse(t, h, v, i, Ts, tn)
        tn = t + h
        if not primed:
            fv = v
            fi = i * R0
            il = i
            primed = 1
            return
        if jp == M:
            back = judge(t, ee, flat, ifl, (t1, P11, C, _outputs(core)))
            jp = 0
            ee = 0.0
            flat = 0
            if back is not None:
                t1, P11, C, outs = back
                _publish(core, outs, 0.0)
            elif mon.excited != ex:
                rest(core.C_hat)
                core.excited = 1.0
            ex = mon.excited
            edrop = mon.e_drop
            ncl = nclip if mon.armed else NO_CLIP
        fvn = fv + b * (v - fv)
        fin = fi + b * (i * R0 - fi)
        p1 = fin if backward else fi
        y = fvn - fv
        fv = fvn
        fi = fin
        jp += 1
        ee += fin * fin
        if jp == half and ee < edrop and ex:
            back = mon.lose_drop(t, ee)
            t1, P11, C, outs = back
            _publish(core, outs, 0.0)
            ex = 0
        if i == il:
            nf += 1
            if nf >= ncl or (nf >= ZERO_REPEATS and i == 0.0 and ncl < NO_CLIP):
                flat = 1
                ifl = i
                if ex:             # clipped or dead channel: hold at once, not at the period end
                    back = mon.lose(t, f"the current is flat at i = {i:.6g} A for {nf + 1} "
                                       f"samples (clipped at the sensor's range or a dead channel)")
                    t1, P11, C, outs = back
                    _publish(core, outs, 0.0)
                    ex = 0
        else:
            nf = 0
            il = i
        if not ex:
            core.residual = y - t1 * p1
            return
        g1 = P11 * p1
        e = y - t1 * p1
        s = 1.0 / (1.0 + p1 * g1)
        n1 = t1 + g1 * e * s
        q11 = (P11 - g1 * g1 * s) * imu
        if bounded:
            if q11 > lim:
                q11 = lim
            if not q11 > 0.0:
                q11 = p0
        elif not q11 > 0.0:
            q11 = p0
            n_reset += 1
            core.rls_resets = n_reset
        chk = n1 + q11
        if chk - chk == 0.0:
            t1 = n1
            P11 = q11
        else:
            P11 = p0
            n_reset += 1
            core.rls_resets = n_reset
        if t1 > den_min:           # (23): C = T_s / theta
            C = kC / t1
        post(C)                    # post filter (29)/(28), C_hat, C_raw, d_hat
        core.residual = e

    def get():
        return {"time": tn, "primed": primed, "fv": fv, "fi": fi, "theta": [t1], "P": [P11],
                "C_raw": C, **post_get(), "n_reset": n_reset,
                "excitation": _monitor_state(jp, ee, flat, ifl, nf, il, ex, mon)}

    def put(st):
        nonlocal tn, primed, fv, fi, t1, P11, C, n_reset
        nonlocal jp, ee, flat, ifl, nf, il, ex, edrop, ncl
        th = _floats(st["theta"], 1, "theta")
        P = _floats(st["P"], 1, "P")
        pst = post_check(st)
        mst = _monitor_put(st["excitation"], mon, 3)
        tn, primed, fv, fi = float(st["time"]), int(st["primed"]), float(st["fv"]), float(st["fi"])
        (t1,) = th
        (P11,) = P
        C = float(st["C_raw"])
        post_put(pst)
        n_reset = int(st["n_reset"])
        jp, ee, flat, ifl, nf, il, ex = mst
        edrop = mon.e_drop
        ncl = nclip if mon.armed else NO_CLIP

    return step, get, put, lambda: tn


def _kernel_full(core, p, M, t0):
    """Model 1 (7): y = dv, phi = [v_{k-1}, R0 i_k, R0 i_{k-1}], theta_1 shifted by -1 (models.py)."""
    c = _common(p, M)
    lo, hi, Ts, b, imu = c["lo"], c["hi"], c["Ts"], c["b"], c["imu"]
    bounded, p0, lim = c["bounded"], c["p0"], 3.0 * c["p_max"]
    kC, den_min = c["kC"], c["den_min"]
    tol2, rt2, nclip = c["tol2"], c["rt2"], c["nclip"]
    R0 = R_SCALE
    C0 = p["C_init"]

    tn = float(t0)
    primed = 0
    fv = fi = 0.0
    t1, t2, t3 = c["theta"]
    P11 = P22 = P33 = p0
    P12 = P13 = P23 = 0.0
    C = C0
    post, rest, post_get, post_check, post_put = _post_filter(core, c, M, C0)
    n_reset = 0
    jp = 0
    ee = 0.0
    flat = 0
    ifl = il = 0.0
    nf = 0
    ex = 1
    edrop = -1.0
    half = M // 2 if M >= 4 else 0
    ncl = NO_CLIP                  # clip test armed after the first excited period
    mon = ExcitationMonitor(core, c["e_min"], p["excite_drop"],
                            (t1, t2, t3, P11, P12, P13, P22, P23, P33, C, _outputs(core)))
    judge = mon.judge

    def step(t, h, v, i):
        nonlocal tn, primed, fv, fi, t1, t2, t3, P11, P12, P13, P22, P23, P33, C
        nonlocal n_reset, jp, ee, flat, ifl, nf, il, ex, edrop, ncl
        dt = t - tn
        if not (lo <= h <= hi and dt * dt <= tol2 + rt2 * tn * tn and (v - v + i - i) == 0.0):
            _refuse(t, h, v, i, Ts, tn)
        tn = t + h
        if not primed:
            fv = v
            fi = i * R0
            il = i
            primed = 1
            return
        if jp == M:
            back = judge(t, ee, flat, ifl,
                         (t1, t2, t3, P11, P12, P13, P22, P23, P33, C, _outputs(core)))
            jp = 0
            ee = 0.0
            flat = 0
            if back is not None:
                t1, t2, t3, P11, P12, P13, P22, P23, P33, C, outs = back
                _publish(core, outs, 0.0)
            elif mon.excited != ex:
                rest(core.C_hat)
                core.excited = 1.0
            ex = mon.excited
            edrop = mon.e_drop
            ncl = nclip if mon.armed else NO_CLIP
        fvn = fv + b * (v - fv)
        p2 = fi + b * (i * R0 - fi)
        p1 = fv
        p3 = fi
        y = fvn - fv
        fv = fvn
        fi = p2
        jp += 1
        ee += p2 * p2
        if jp == half and ee < edrop and ex:
            back = mon.lose_drop(t, ee)
            t1, t2, t3, P11, P12, P13, P22, P23, P33, C, outs = back
            _publish(core, outs, 0.0)
            ex = 0
        if i == il:
            nf += 1
            if nf >= ncl or (nf >= ZERO_REPEATS and i == 0.0 and ncl < NO_CLIP):
                flat = 1
                ifl = i
                if ex:             # clipped or dead channel: hold at once, not at the period end
                    back = mon.lose(t, f"the current is flat at i = {i:.6g} A for {nf + 1} "
                                       f"samples (clipped at the sensor's range or a dead channel)")
                    t1, t2, t3, P11, P12, P13, P22, P23, P33, C, outs = back
                    _publish(core, outs, 0.0)
                    ex = 0
        else:
            nf = 0
            il = i
        if not ex:
            core.residual = y - (t1 * p1 + t2 * p2 + t3 * p3)
            return
        g1 = P11 * p1 + P12 * p2 + P13 * p3
        g2 = P12 * p1 + P22 * p2 + P23 * p3
        g3 = P13 * p1 + P23 * p2 + P33 * p3
        e = y - (t1 * p1 + t2 * p2 + t3 * p3)
        s = 1.0 / (1.0 + p1 * g1 + p2 * g2 + p3 * g3)
        k = e * s
        n1 = t1 + g1 * k
        n2 = t2 + g2 * k
        n3 = t3 + g3 * k
        q11 = (P11 - g1 * g1 * s) * imu
        q12 = (P12 - g1 * g2 * s) * imu
        q13 = (P13 - g1 * g3 * s) * imu
        q22 = (P22 - g2 * g2 * s) * imu
        q23 = (P23 - g2 * g3 * s) * imu
        q33 = (P33 - g3 * g3 * s) * imu
        if bounded:
            tr = q11 + q22 + q33
            if tr > lim:
                f = lim / tr
                q11 *= f; q12 *= f; q13 *= f; q22 *= f; q23 *= f; q33 *= f
        m2 = q11 * q22 - q12 * q12
        det = q11 * (q22 * q33 - q23 * q23) - q12 * (q12 * q33 - q23 * q13) + q13 * (q12 * q23 - q22 * q13)
        if not (q11 > 0.0 and m2 > 0.0 and det > 0.0):
            q11 = q22 = q33 = p0
            q12 = q13 = q23 = 0.0
            if not bounded:        # plain form: P collapsed (rls.py)
                n_reset += 1
                core.rls_resets = n_reset
        chk = n1 + n2 + n3 + q11 + q22 + q33
        if chk - chk == 0.0:
            t1 = n1; t2 = n2; t3 = n3
            P11 = q11; P12 = q12; P13 = q13; P22 = q22; P23 = q23; P33 = q33
        else:
            P11 = P22 = P33 = p0
            P12 = P13 = P23 = 0.0
            n_reset += 1
            core.rls_resets = n_reset
        # extraction (14): T_s/C = theta1 theta2 + theta3, Rl = (T_s/C)/(1 - theta1)
        den = (1.0 + t1) * t2 + t3
        if den > den_min:
            C = kC / den
        Rl = RL_MAX
        if den > 0.0 and -t1 * RL_MAX > R0 * den:
            Rl = R0 * den / -t1
        post(C)                    # post filter (29)/(28), C_hat, C_raw, d_hat
        core.Rs_hat = R0 * t2
        core.Rl_hat = Rl
        core.residual = e

    def get():
        return {"time": tn, "primed": primed, "fv": fv, "fi": fi, "theta": [t1, t2, t3],
                "P": [P11, P12, P13, P22, P23, P33],
                "C_raw": C, **post_get(), "n_reset": n_reset,
                "excitation": _monitor_state(jp, ee, flat, ifl, nf, il, ex, mon)}

    def put(st):
        nonlocal tn, primed, fv, fi, t1, t2, t3, P11, P12, P13, P22, P23, P33, C
        nonlocal n_reset, jp, ee, flat, ifl, nf, il, ex, edrop, ncl
        th = _floats(st["theta"], 3, "theta")
        P = _floats(st["P"], 6, "P")
        pst = post_check(st)
        mst = _monitor_put(st["excitation"], mon, 10)
        tn, primed, fv, fi = float(st["time"]), int(st["primed"]), float(st["fv"]), float(st["fi"])
        t1, t2, t3 = th
        P11, P12, P13, P22, P23, P33 = P
        C = float(st["C_raw"])
        post_put(pst)
        n_reset = int(st["n_reset"])
        jp, ee, flat, ifl, nf, il, ex = mst
        edrop = mon.e_drop
        ncl = nclip if mon.armed else NO_CLIP

    return step, get, put, lambda: tn
