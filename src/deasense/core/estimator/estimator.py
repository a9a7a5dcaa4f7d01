"""SelfSensingEstimatorCore: the self-sensing algorithm of Sec. III (Fig. 6).

Per sample (v_k, i_k):

1. prefilter F(z) (24)-(26) on y and on every regressor (with ``tau_hp`` > 0 after a
   first-order high-pass on v and i that removes the slow currents the constant-C regression
   misreads);
2. RLS (12) with forgetting factor mu (13) on the regression of the chosen model
   (:mod:`.models`), plain or bounded-covariance form (:mod:`.rls`);
3. extraction of C, R_s (, R_l) from theta (14) -> ``C_raw``;
4. post filter of the capacitance (:mod:`.post_filter`): comb (29), notch (28) or
   (``post_filter`` = 3, :mod:`.comb_kalman`) the comb followed by a constant-velocity Kalman
   filter with lead -> ``C_hat``; with ``charge_fusion`` = 1 (:mod:`.charge`) that C_hat
   becomes the anchor of the charge path C = q / (v - Rs i), q the integrated current
   -> ``C_hat``;
5. calibration map (:mod:`.calibration`) -> ``d_hat``: the paper's cubic polynomial or
   (``calib_map`` = 1) the physics map of the cone; with ``visco_tau`` > 0
   (:mod:`.viscoelastic_map`) of the static capacitance, C_hat without its viscoelastic part;
   with ``drift_track`` = 1 (:mod:`.drift_tracker`) of that capacitance corrected for a drift
   of the map since the calibration, re-anchored on the membrane's mechanics;
6. with ``observer`` = 1 (:mod:`.stroke_observer`), d_hat the stroke of an extended Kalman
   filter on the membrane's mechanics, driven by the measured voltage and corrected by the
   stroke of step 5.

Ahead of step 1, with ``v_match_tau`` > 0 (:mod:`.channel_match`), the voltage samples are
low-passed like a lagging current channel.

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

Where the work is done.  This class is the facade: the parameters and their checks are
in :mod:`.parameters`; per sample, one closure per regression size runs (the RLS
kernels :mod:`.full_model` for model 1, :mod:`.rc_series` for 2/5, :mod:`.capacitor` for
3/4; what they share: :mod:`.kernel_common`), and ``initialize`` puts it in place of
:meth:`step` on the instance.  The kernels inline the arithmetic of the reference RLS and
filters of ``tests/references`` and are checked against their composition bit for bit
(``tests/core/test_estimator_references.py``) and against an independent numpy/scipy
pipeline (``tests/core/test_estimator.py``).
"""
from __future__ import annotations

import math

from ..errors import ParameterError, StepError
from ..params import CoreBase, Signal, resolve
from .calibration import stroke
from .capacitor import capacitor_kernel
from .channel_match import channel_match
from .charge import charge_fusion
from .drift_tracker import drift_tracker
from .full_model import full_model_kernel
from .models import N_PARAMS
from .parameters import PARAMETERS, POST_FILTERS, check_combination
from .post_filter import fractional_comb
from .rc_series import rc_series_kernel
from .stroke_observer import stroke_observer
from .viscoelastic_map import viscoelastic_map

__all__ = ["SelfSensingEstimatorCore", "POST_FILTERS"]

STATE_VERSION = 2

#: number of RLS parameters -> the kernel of that regression size
KERNELS = {1: capacitor_kernel, 2: rc_series_kernel, 3: full_model_kernel}


class SelfSensingEstimatorCore(CoreBase):
    """Online estimate of C (and R_s, R_l) from measured voltage and current, and of the stroke."""

    PARAMETERS = PARAMETERS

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
        Signal("drift_gain", "", "drift tracker (drift_track = 1): the gain gamma of the map's "
               "drift since the calibration, C_s = (1 + gamma) C_cal + drift_offset, updated once "
               "per sensing period; 0 without the tracker"),
        Signal("drift_offset", "F", "drift tracker: the offset of the map's drift since the "
               "calibration (c_ref o); 0 without the tracker"),
    )

    def __init__(self, **params):
        p = resolve(self.PARAMETERS, params)
        self.params = p
        self.M, self._frac = check_combination(p)
        self.n = N_PARAMS[p["model"]]
        self.messages = []
        self.initialize(0.0)

    # ------------------------------------------------------------------ contract
    def initialize(self, t0: float = 0.0) -> None:
        """Fresh estimator: theta from the initial guesses, P = p0 I, filters at rest."""
        p = self.params
        model = p["model"]
        if not math.isfinite(t0):
            raise StepError(f"initial time t0 = {t0!r} is not finite")
        kernel = KERNELS[N_PARAMS[model]]
        self.t0 = float(t0)
        self.C_hat = self.C_raw = p["C_init"]
        self.Rs_hat = p["Rs_init"] if model in (1, 2, 5) else 0.0
        self.Rl_hat = p["Rl_init"] if model == 1 else 0.0
        self.d_hat = stroke(p["C_init"], p["c_ref"], p["calib_a0"], p["calib_a1"],
                            p["calib_a2"], p["calib_a3"], p["calib_map"])
        self.residual = 0.0
        self.rls_resets = 0
        self.excited = 1.0
        self.drift_gain = 0.0
        self.drift_offset = 0.0
        kp = p if self._frac is None else dict(p, post_filter=0)
        self.step, self._get, self._put, self._time = kernel(self, kp, self.M, self.t0)
        if self._frac is not None:
            # the fractional-tap comb after the kernel (run without its post filter)
            self.step, self._get, self._put = fractional_comb(
                self, p, (self.step, self._get, self._put), self._frac)
        if p["charge_fusion"]:
            # the charge path, the kernel's C_hat its anchor
            self.step, self._get, self._put = charge_fusion(
                self, p, (self.step, self._get, self._put), self.M)
        if p["visco_tau"] > 0.0:
            # the map reads the static capacitance of whatever C_hat the chain gives
            self.step, self._get, self._put = viscoelastic_map(
                self, p, (self.step, self._get, self._put))
        if p["drift_track"]:
            # the map of the drift-corrected static capacitance
            self.step, self._get, self._put = drift_tracker(
                self, p, (self.step, self._get, self._put), self.M)
        if p["observer"]:
            # the mechanics' prediction corrected by the map's stroke
            self.step, self._get, self._put = stroke_observer(
                self, p, (self.step, self._get, self._put), self.M)
        if p["v_match_tau"] > 0.0:
            # outermost: every path reads the matched voltage
            self.step, self._get, self._put = channel_match(
                self, p, (self.step, self._get, self._put))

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
