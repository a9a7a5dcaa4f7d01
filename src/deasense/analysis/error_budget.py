r"""Error budget of the paper configuration against the Cramer-Rao bound of C_hat.

What this module measures (``deasense budget``; the error budget study gives the numbers and
the reading):

1. **The budget per validation run and source**, by switching the sources on and off in the
   whole chain (cores master, bit-identical to the FMUs; shipped defaults, shipped calibration,
   shipped seeds): (a) no measurement noise, (b) current noise only, (c) voltage noise only,
   (d) both (the shipped Table IV); (e) the calibration cubic applied to the plant's TRUE
   capacitance (times the forward-Euler factor beta of model 2, see below): zero delay, zero
   noise; (f) the pure delay of the chain, d(t - tau) - d(t), with tau measured on the
   noise-free run; the remainder (a) - (e) - (f) (the dynamic part: motional current, RLS
   transients).  The measurement noise does not act back on the plant (the amplifier limits
   on the true load current), so all runs share one stroke trajectory and (b), (c), (d) share
   the noise realisations of each channel (one generator per channel).
2. **The delay of each stage**, from the noise-free runs: the lag of C_raw (prefilter + RLS)
   and of C_hat (plus the comb) behind beta C of the plant, at the snap-throughs, and the two
   samples of transport of the Jacobi connections.
3. **The Cramer-Rao bound** for C from N samples of the sampled sensing sine with white
   Gaussian noise on both channels (:mod:`deasense.analysis.cramer_rao`), and through the
   cone's map the bound of the stroke.
4. **The paper estimator's efficiency**: the C_hat noise of the Table I estimator at a fixed
   stroke (constant-voltage runs; noise = noisy minus noise-free run, so the creep of the
   membrane does not count) against the bound for the window of the same delay.
5. **The delay/noise trade-off**: a model from the bound (:func:`tradeoff_model`: a causal FIR
   of the true stroke over the last N samples, averaging or extrapolating by a line or a
   parabola, plus noise at the Cramer-Rao level) for N = 1 .. 20 sensing periods, over whole
   runs and over the snap-throughs alone; beside it the efficient window estimator itself
   (:func:`~deasense.analysis.cramer_rao.sliding_phasor_capacitance`, the least-squares phasors of both channels over the last
   N samples with offsets and trends, and the exact cone map: an oracle calibration) on the
   runs' own measured samples.

Numbers: model 2's C_hat is beta C with beta = (w_e T_s / 2) / tan(w_e T_s / 2) = 0.99176 at
1 kHz / 20 kHz on continuous data (docs/ARCHITECTURE.md); the calibration absorbs it, so
the calibration residual is the cubic at beta C.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from ..files import atomic_write
from ..core.estimator import SelfSensingEstimatorCore
from ..cosim.experiments import EXPERIMENTS, NOISE_FREE, VALIDATION
from ..cosim.system import run_system
from .accuracy import SETTLE_TIME, Errors, self_sensing_error
from .calibration_fit import calibration_map
from .cramer_rao import (CONE_WIDTH, cone_stroke, crb_closed_form, crb_numeric, current_amplitude,
                         effective_noise, equivalent_samples, model2_factor,
                         sliding_phasor_capacitance, stroke_sensitivity, synthetic_rc)

#: Signals every budget run records (every step).
RECORD = ("plant.d", "plant.C", "plant.Rs", "plant.velocity", "plant.v_dea", "plant.i",
          "amplifier.v_meas", "amplifier.i_meas", "estimator.C_hat", "estimator.C_raw",
          "estimator.d_hat")

#: Noise switches of the budget runs: name -> amplifier overrides.
NOISE_CASES = {
    "none": dict(NOISE_FREE),
    "current": {"amplifier.v_noise": 0.0},
    "voltage": {"amplifier.i_noise": 0.0},
    "both": {},
}

#: Samples of transport from the plant to the estimator's output: the amplifier measures the
#: plant's output at t and publishes it at t + h, the estimator's output after that sample
#: is at t + 2h (docs/ARCHITECTURE.md, timing).
TRANSPORT = 2

#: |velocity| [m/s] above which a sample counts as part of a snap-through (the stroke
#: crosses the NBS at 0.02-0.09 m/s; the slow parts of the runs stay below 0.01 m/s).
SNAP_VELOCITY = 0.02

#: Windows of the trade-off, in sensing periods.
TRADEOFF_PERIODS = (1, 2, 3, 4, 6, 8, 12, 16, 20)

#: Constant actuation levels [V] of the fixed-stroke runs (bottom, middle, top of the stroke).
FIXED_LEVELS = (300.0, 1300.0, 2300.0)


# ============================================================================ runs
def _paths(ssp_dir, name):
    return os.path.join(ssp_dir, f"{name}.ssp")


def run_case(name, noise="both", ssp_dir="ssp", stop_time=None, extra=None):
    """One budget run on the cores master: the experiment's .ssp with the noise switches of
    ``noise`` (a key of :data:`NOISE_CASES`), everything else as shipped."""
    par = dict(NOISE_CASES[noise])
    if extra:
        par.update(extra)
    stop = EXPERIMENTS[name].stop_time if stop_time is None else stop_time
    return run_system(_paths(ssp_dir, name), stop_time=stop, parameters=par, record=list(RECORD))


def figures(err_pct, keep=None) -> tuple:
    """(mean, RMS, peak (signed), index of the peak) of an error in % over ``keep``."""
    e = err_pct if keep is None else np.where(keep, err_pct, 0.0)
    m = err_pct if keep is None else err_pct[keep]
    k = int(np.nanargmax(np.abs(e)))
    return float(np.nanmean(m)), float(np.sqrt(np.nanmean(m * m))), float(e[k]), k


def lag_behind(est, ref, rate, mask):
    """Least-squares lag [samples] of ``est`` behind ``ref`` where ``mask``:
    est(t) ~ ref(t) - lag * rate(t) with ``rate`` the per-sample slope of ref."""
    r = rate[mask]
    if not r.size:
        return float("nan")        # no snap-through in the run
    return float(np.sum((ref[mask] - est[mask]) * r) / np.sum(r * r))


def shift(x, lag):
    """x(t - lag) for a lag in samples (linear interpolation; the first samples hold x[0])."""
    k = np.arange(x.size, dtype=float) - lag
    return np.interp(k, np.arange(x.size, dtype=float), x)


class RunBudget:
    """The budget of one validation run: figures per source (Errors-like tuples in %), where
    the peaks are, the delays, and the recorded signals needed by the trade-off."""

    def __init__(self, name, results, filter_lag):
        self.name = name
        self.filter_lag = float(filter_lag)
        r = results["both"]
        self.t = np.asarray(r.time)
        self.d = np.asarray(r["plant.d"])
        self.C = np.asarray(r["plant.C"])
        self.Rs = np.asarray(r["plant.Rs"])
        self.vel = np.asarray(r["plant.velocity"])
        self.h = float(r.meta["step_size"])
        est = r.meta["parameters"]["estimator"]
        amp = r.meta["parameters"]["amplifier"]
        self.f_e = float(est.get("f_e", 1000.0))
        self.amplitude = float(amp.get("sense_amplitude", 100.0))
        self.calib = {k: float(est[k]) for k in ("c_ref", "calib_a0", "calib_a1", "calib_a2",
                                                 "calib_a3")}
        self.seed = int(amp.get("seed", 1))
        for other in results.values():
            if not np.array_equal(np.asarray(other["plant.d"]), self.d):
                raise AssertionError("the measurement noise acted back on the plant")
        _, self.stroke, self.keep = self_sensing_error(self.t, self.d, self.d, SETTLE_TIME)
        self.results = results
        S = self.stroke
        pct = lambda x: 100.0 * x / S  # noqa: E731
        dh = {k: np.asarray(v["estimator.d_hat"]) for k, v in results.items()}
        self.d_hat = dh
        self.err = {f"{k}": pct(dh[k] - self.d) for k in dh}
        self.noise_err = {k: pct(dh[k] - dh["none"]) for k in ("current", "voltage", "both")}
        beta = model2_factor(self.f_e, self.h)
        self.beta = beta
        self.d_cal = calibration_map(self.calib)(beta * self.C)
        self.err["calibration"] = pct(self.d_cal - self.d)
        # delays, on the noise-free run, at the snap-throughs
        rn = results["none"]
        snap = self.keep & (np.abs(self.vel) > SNAP_VELOCITY)
        self.snap = snap
        ref = beta * self.C
        rate = np.gradient(ref)
        self.lag_raw = lag_behind(np.asarray(rn["estimator.C_raw"]), ref, rate, snap)
        self.lag_hat = lag_behind(np.asarray(rn["estimator.C_hat"]), ref, rate, snap)
        self.delay = TRANSPORT + self.filter_lag
        self.err["delay"] = pct(shift(self.d, self.delay) - self.d)
        self.err["remainder"] = self.err["none"] - self.err["calibration"] - self.err["delay"]
        # noise-only references for the trade-off and the bound
        self.v_meas = {k: np.asarray(v["amplifier.v_meas"]) for k, v in results.items()}
        self.i_meas = {k: np.asarray(v["amplifier.i_meas"]) for k, v in results.items()}

    def table(self):
        """{source: (mean, rms, peak, t_peak, |velocity| at the peak)}."""
        out = {}
        rows = [("noise-free (a)", self.err["none"]), ("current noise only (b)", self.err["current"]),
                ("voltage noise only (c)", self.err["voltage"]), ("both (d) = Table IV", self.err["both"]),
                ("  noise part of (b): (b) - (a)", self.noise_err["current"]),
                ("  noise part of (c): (c) - (a)", self.noise_err["voltage"]),
                ("  noise part of (d): (d) - (a)", self.noise_err["both"]),
                ("calibration cubic at beta C (e)", self.err["calibration"]),
                (f"pure delay d(t - {self.delay * self.h * 1e3:.3f} ms) - d (f)", self.err["delay"]),
                ("remainder (a) - (e) - (f)", self.err["remainder"])]
        for label, e in rows:
            m, r, p, k = figures(e, self.keep)
            out[label] = (m, r, p, float(self.t[k]), float(abs(self.vel[k])))
        return out


def budget_runs(names=VALIDATION, ssp_dir="ssp", stop_time=None, log=print, filter_lag=None):
    """RunBudget per validation run (four noise cases each; about 5-10 s per case)."""
    if filter_lag is None:
        filter_lag = chain_lag()[0]
    out = {}
    for name in names:
        res = {}
        for case in NOISE_CASES:
            t0 = time.time()
            res[case] = run_case(name, case, ssp_dir, stop_time)
            log(f"  {name:<13} noise {case:<8} {time.time() - t0:5.1f} s")
        out[name] = RunBudget(name, res, filter_lag)
    return out


# ============================================================================ efficiency
def fixed_stroke_noise(level, ssp_dir="ssp", stop_time=0.7, settle=0.2, base="Sine0p5Hz"):
    """C_hat noise of the paper estimator at a fixed stroke: constant actuation ``level`` [V]
    plus the sensing sine, noise = the noisy run's C_hat minus the noise-free run's (so the
    membrane's creep does not count).  Returns a dict with the plant's C, Rs, d there, the
    relative std of C_hat and of C_raw, and the measured samples of the noisy run."""
    extra = {"amplifier.waveform": 1, "amplifier.v_const": float(level)}
    rn = run_case(base, "none", ssp_dir, stop_time, extra)
    rb = run_case(base, "both", ssp_dir, stop_time, extra)
    t = np.asarray(rb.time)
    keep = t >= t[0] + settle
    C = np.asarray(rb["plant.C"])[keep]
    noise_hat = (np.asarray(rb["estimator.C_hat"]) - np.asarray(rn["estimator.C_hat"]))[keep]
    noise_raw = (np.asarray(rb["estimator.C_raw"]) - np.asarray(rn["estimator.C_raw"]))[keep]
    beta = model2_factor(1000.0, float(rb.meta["step_size"]))
    Cm = float(np.mean(C))
    return {"level": level, "C": Cm, "Rs": float(np.mean(np.asarray(rb["plant.Rs"])[keep])),
            "d": float(np.mean(np.asarray(rb["plant.d"])[keep])),
            "rel_hat": float(np.std(noise_hat) / (beta * Cm)),
            "rel_raw": float(np.std(noise_raw) / (beta * Cm)),
            "v": np.asarray(rb["amplifier.v_meas"])[keep], "i": np.asarray(rb["amplifier.i_meas"])[keep],
            "v0": np.asarray(rn["amplifier.v_meas"])[keep], "i0": np.asarray(rn["amplifier.i_meas"])[keep],
            "h": float(rb.meta["step_size"])}


def paper_noise_synthetic(C, Rs, n=40000, seed=7, f_e=1000.0, T_s=50e-6, amplitude=100.0,
                          v_noise=0.3, i_noise=0.2e-6, **params):
    """Relative std of the Table I estimator's C_hat (and C_raw) on synthetic samples of an
    ideal RC at constant C, R_s with white noise on both channels (no ADC): noisy minus
    noise-free output, after 0.1 s of settling."""
    rng = np.random.default_rng(seed)
    v0, i0 = synthetic_rc(C, Rs, f_e, T_s, amplitude, n)
    v1 = v0 + v_noise * rng.standard_normal(n)
    i1 = i0 + i_noise * rng.standard_normal(n)
    out = []
    for v, i in ((v0, i0), (v1, i1)):
        core = SelfSensingEstimatorCore(f_e=f_e, T_s=T_s, C_init=C, Rs_init=Rs, **params)
        r = core.process(v.tolist(), i.tolist(), t0=0.0, outputs=["C_hat", "C_raw"])
        out.append((np.array(r["C_hat"]), np.array(r["C_raw"])))
    k = int(0.1 / T_s)
    beta = model2_factor(f_e, T_s)
    return (float(np.std((out[1][0] - out[0][0])[k:]) / (beta * C)),
            float(np.std((out[1][1] - out[0][1])[k:]) / (beta * C)))


def chain_lag(rate=12.0, C0=1.4e-10, Rs=1.3e6, f_e=1000.0, T_s=50e-6, amplitude=100.0,
              quasi_static=True, bias=2000.0, **params):
    """Lag [samples] of the estimator's C_hat and C_raw behind a capacitance ramp of relative
    ``rate`` [1/s] (12 /s: the fastest snap-through of the runs), noise-free, measured as
    (beta C - C_hat) / (beta dC per sample) over 10 ms in the steady tracking, the output
    after sample k compared with C at t_{k+1} (so without the co-simulation's transport).

    ``quasi_static`` True: sample k is the steady-state response at C(t_k) (the filter
    chain's own lag, no physics); False: the exact RC response to v = bias + sine with a
    time-varying C (solve_ivp), which adds the motional current dC/dt v_C that model (20)
    does not know.  Returns (lag of C_hat, mean lag of C_raw, RMS ripple of C_raw in %)."""
    w = 2.0 * np.pi * f_e
    T = 0.03
    tt = np.arange(int(round(T / T_s))) * T_s
    Cf = lambda t: C0 * (1.0 + rate * (t - 0.02))  # noqa: E731
    if quasi_static:
        y = 1j * w * Cf(tt) / (1.0 + 1j * w * Rs * Cf(tt))
        ph = amplitude * np.exp(1j * w * tt)
        v, i = bias + ph.real, (y * ph).real
    else:
        from scipy.integrate import solve_ivp
        vf = lambda t: bias + amplitude * np.cos(w * t)  # noqa: E731
        sol = solve_ivp(lambda t, q: [(vf(t) - q[0] / Cf(t)) / Rs], (0.0, tt[-1]), [Cf(0.0) * bias],
                        t_eval=tt, rtol=1e-11, atol=1e-22, method="DOP853", max_step=T_s / 4)
        v = vf(tt)
        i = (v - sol.y[0] / Cf(tt)) / Rs
    core = SelfSensingEstimatorCore(f_e=f_e, T_s=T_s, C_init=Cf(0.0), Rs_init=Rs, **params)
    r = core.process(v.tolist(), i.tolist(), t0=0.0, outputs=["C_hat", "C_raw"])
    beta = model2_factor(f_e, T_s)
    k = slice(int(0.015 / T_s), int(0.025 / T_s))
    Ct = beta * Cf(tt + T_s)
    step = beta * C0 * rate * T_s
    ch, cr = np.array(r["C_hat"]), np.array(r["C_raw"])
    return (float(np.mean((Ct - ch)[k]) / step), float(np.mean((Ct - cr)[k]) / step),
            float(np.std(cr[k] / Ct[k]) * 100.0))


#: Variants of the Table I estimator for :func:`tuning_family` (estimator parameters).
TUNINGS = ({}, {"mu": 0.5}, {"mu": 0.8}, {"mu": 0.9}, {"mu": 0.95}, {"tau_f": 0.0},
           {"tau_f": 500e-6}, {"post_filter": 0})


def tuning_family(C, Rs, tunings=TUNINGS):
    """The RLS memory and the filters as knobs: for each variant of the Table I estimator its
    filter lag (:func:`chain_lag`, without transport), its C_hat and C_raw noise on an ideal RC
    (:func:`paper_noise_synthetic`) and the bound at the window of the same delay.  Returns
    [(label, lag, rel std C_hat, rel std C_raw, CRB(2 lag + 1), efficiency)]."""
    rows = []
    for kw in tunings:
        lag = chain_lag(C0=C, Rs=Rs, **kw)[0]
        hat, raw = paper_noise_synthetic(C, Rs, **kw)
        b = crb_closed_form(C, Rs, 1000.0, 100.0, 0.3, 0.2e-6, 2.0 * lag + 1.0)[0]
        label = ", ".join(f"{k} {v:g}" for k, v in kw.items()) or "Table I (mu 0.7, tau_f 250 us, comb)"
        rows.append((label, lag, hat, raw, float(b), float((b / hat) ** 2)))
    return rows


# ============================================================================ trade-off
def window_class_errors(rb: RunBudget, periods=TRADEOFF_PERIODS, trend=1):
    """The efficient window estimator with the oracle (cone) map on the run's measured
    samples, noise-free and noisy: {periods: (noisy Errors tuple, noise-free tuple)} with
    tuples (mean, rms, peak, t_peak) in % of the stroke range."""
    M = int(round(1.0 / (rb.f_e * rb.h)))
    C0 = float(np.median(rb.C / (1.0 + (rb.d / CONE_WIDTH) ** 2)))
    out = {}
    for p in periods:
        n = p * M
        res = []
        dhs = []
        for case in ("both", "none"):
            C_w, _ = sliding_phasor_capacitance(rb.v_meas[case], rb.i_meas[case], n, rb.f_e, rb.h, trend)
            # measured sample k is the plant's at k - 1; the estimate after it is output at k + 1
            dh = cone_stroke(shift_int(C_w, 1), C0)
            dhs.append(dh)
            e = 100.0 * (dh - rb.d) / rb.stroke
            keep = rb.keep & np.isfinite(e)
            m, r, pk, k = figures(np.where(np.isfinite(e), e, 0.0), keep)
            res.append((m, r, pk, float(rb.t[k])))
        noise = 100.0 * (dhs[0] - dhs[1]) / rb.stroke
        ok = rb.keep & np.isfinite(noise)
        res.append(float(np.sqrt(np.mean(noise[ok] ** 2))))
        out[p] = tuple(res)
    return out


def shift_int(x, k):
    """x delayed by k samples (NaN before)."""
    if k == 0:
        return x
    return np.concatenate([np.full(k, np.nan), x[:-k]])


def _peak(e, mask):
    """max |e| over mask; NaN for an empty mask (a run without snap-throughs)."""
    return float(np.max(np.abs(e[mask]))) if mask.any() else float("nan")


def class_weights(n, kind, transport=TRANSPORT):
    """FIR weights over the ages transport .. transport + n - 1 samples of a causal estimate
    from a window of n samples: ``"average"`` the boxcar (mean age transport + (n-1)/2),
    ``"predict"`` the least-squares line through the window evaluated now (age 0: the
    window's estimate extrapolated over its own lag and the transport; exact for a ramp),
    ``"predict2"`` the least-squares parabola evaluated now (exact for a constant
    acceleration, noisier)."""
    age = transport + np.arange(n, dtype=float)
    if kind == "average":
        return age, np.full(n, 1.0 / n)
    if kind == "predict":
        A = np.vstack([np.ones(n), -age]).T
        return age, np.linalg.pinv(A)[0]
    if kind == "predict2":
        x = -age / n               # scaled: the Vandermonde stays well conditioned
        A = np.vstack([np.ones(n), x, x * x]).T
        return age, np.linalg.pinv(A)[0]
    raise ValueError(f"unknown estimator class {kind!r}")


def tradeoff_model(rb: RunBudget, periods=TRADEOFF_PERIODS, kind="average", v_noise=0.3,
                   i_noise=0.2e-6, adc_bits=16, realisations=3, seed=11):
    """The bound's trade-off for one run and one class of estimators (:func:`class_weights`):
    the estimate is the class's FIR of the TRUE stroke (its delay or prediction error,
    exactly, for the run's motion) plus Gaussian noise: per-sample information at the
    Cramer-Rao level for the local C, R_s, d (std CRB(N=1)), weighted by the same FIR, so
    the noise std is CRB(N) for the boxcar and sqrt(n sum w^2) CRB(N) in general.

    Returns {periods: (rms, mean peak over realisations, delay-only peak, noise std at
    mid-stroke, mean peak over the snap-throughs only, mean peak outside them, RMS of the
    noise std over the run)} in % of the stroke range."""
    M = int(round(1.0 / (rb.f_e * rb.h)))
    sv = effective_noise(v_noise, -3000.0, 3000.0, adc_bits)
    si = effective_noise(i_noise, -200e-6, 200e-6, adc_bits)
    rng = np.random.default_rng(seed)
    rel1, _ = crb_closed_form(rb.C, rb.Rs, rb.f_e, rb.amplitude, sv, si, 1)
    sd1 = 100.0 * rel1 * stroke_sensitivity(rb.d) / rb.stroke
    mid = np.argmin(np.abs(rb.d - 0.5 * (rb.d[rb.keep].max() + rb.d[rb.keep].min())))
    out = {}
    for p in periods:
        n = p * M
        age, wts = class_weights(n, kind)
        kern = np.zeros(int(age[-1]) + 1)
        kern[age.astype(int)] = wts
        est = np.convolve(rb.d, kern, mode="full")[:rb.d.size]
        est[:kern.size] = rb.d[:kern.size]
        e_delay = 100.0 * (est - rb.d) / rb.stroke
        gain = math.sqrt(float(np.sum(wts * wts)))
        peaks, rmss, snaps, slows = [], [], [], []
        slow = rb.keep & ~rb.snap
        for _ in range(realisations):
            g = np.convolve(rng.standard_normal(rb.d.size + n - 1), wts / gain, mode="valid")
            e = e_delay + sd1 * gain * g
            peaks.append(np.max(np.abs(e[rb.keep])))
            rmss.append(np.sqrt(np.mean(e[rb.keep] ** 2)))
            snaps.append(_peak(e, rb.snap))
            slows.append(_peak(e, slow))
        out[p] = (float(np.mean(rmss)), float(np.mean(peaks)), float(np.max(np.abs(e_delay[rb.keep]))),
                  float(sd1[mid] * gain), float(np.mean(snaps)), float(np.mean(slows)),
                  float(np.sqrt(np.mean((sd1[rb.keep] * gain) ** 2))))
    return out


# ============================================================================ report
def _fmt_row(label, vals):
    m, r, p, tp, vp = vals
    return f"  {label:<44}{m:>8.2f}{r:>8.2f}{abs(p):>8.2f}{tp:>9.3f}{vp * 1e3:>9.1f}"


def delay_stages(rb: RunBudget, tau_f=250e-6, mu=0.7, M=None):
    """Theoretical lags [samples] of the stages for a slowly varying C (what each stage alone
    would delay a ramp by) beside the measured ones."""
    M = M or int(round(1.0 / (rb.f_e * rb.h)))
    a = math.exp(-rb.h / tau_f)
    return {"transport (Jacobi connections)": float(TRANSPORT),
            "prefilter F(z) group delay at DC, a/(1-a)": a / (1.0 - a),
            "RLS memory, mean age mu/(1-mu)": mu / (1.0 - mu),
            "comb (29), (M-1)/2": 0.5 * (M - 1)}


def report(budgets, fixed, synth, trade, model, peaks_paper, lags, tuning, h=50e-6):
    """The text of results/budget/budget.txt from the pieces :func:`run_budget` measured."""
    L = []
    w = L.append
    w("Error budget of the paper configuration (Table I estimator, shipped calibration and seeds,")
    w("default noise: current 0.2 uA RMS, voltage 0.3 V RMS, 16-bit ADC), cores master.")
    w("Errors in % of each run's stroke range after the 50 ms settling time.")
    w("")
    for name, rb in budgets.items():
        w(f"{name} (seed {rb.seed}, stroke range {rb.stroke * 1e3:.3f} mm, max |velocity| "
          f"{np.max(np.abs(rb.vel[rb.keep])) * 1e3:.1f} mm/s)")
        w(f"  {'source':<44}{'mean':>8}{'RMS':>8}{'peak':>8}{'t_peak':>9}{'|v|@pk':>9}")
        w(f"  {'':<44}{'[%]':>8}{'[%]':>8}{'[%]':>8}{'[s]':>9}{'[mm/s]':>9}")
        tab = rb.table()
        for label, vals in tab.items():
            w(_fmt_row(label, vals))
        e = rb.err
        rq = lambda k: figures(e[k], rb.keep)[1]  # noqa: E731
        nq = lambda k: figures(rb.noise_err[k], rb.keep)[1]  # noqa: E731
        w(f"  quadrature: sqrt((a)^2 + noise(d)^2) = {math.hypot(rq('none'), nq('both')):.2f} vs (d) "
          f"{rq('both'):.2f};  sqrt(noise(b)^2 + noise(c)^2) = {math.hypot(nq('current'), nq('voltage')):.2f}"
          f" vs noise(d) {nq('both'):.2f}")
        w(f"  share of the noise variance: voltage {nq('voltage') ** 2 / nq('both') ** 2 * 100:.0f} %, "
          f"current {nq('current') ** 2 / nq('both') ** 2 * 100:.0f} %")
        snap = rb.snap
        pk = {}
        for k in ("none", "both"):
            _, _, _, kk = figures(e[k], rb.keep)
            pk[k] = kk
        nb = rb.noise_err["both"]
        _, _, _, kn = figures(nb, rb.keep)
        w(f"  peak of (d) at t = {rb.t[pk['both']]:.4f} s ({'snap-through' if snap[pk['both']] else 'slow part'}"
          f", |v| {abs(rb.vel[pk['both']]) * 1e3:.1f} mm/s): (a) there {e['none'][pk['both']]:+.2f} %, "
          f"noise part there {nb[pk['both']]:+.2f} %")
        if snap.any():
            w(f"  peak of the noise part {abs(nb[kn]):.2f} % at t = {rb.t[kn]:.4f} s "
              f"({'snap-through' if snap[kn] else 'slow part'}); over the snap-throughs only "
              f"({snap.mean() * 100:.1f} % of the run): (d) peak {np.max(np.abs(e['both'][snap])):.2f} %, "
              f"(a) peak {np.max(np.abs(e['none'][snap])):.2f} %; outside them: (d) peak "
              f"{np.max(np.abs(e['both'][rb.keep & ~snap])):.2f} %, (a) peak "
              f"{np.max(np.abs(e['none'][rb.keep & ~snap])):.2f} %")
        w(f"  effective lag of the noise-free C_hat behind beta C at the snap-throughs (least squares, "
          f"transport included): {rb.lag_hat:.2f} samples = {rb.lag_hat * h * 1e3:.3f} ms "
          f"(C_raw {rb.lag_raw:.2f}); the chain's own: {rb.delay:.2f} samples")
        w("")
    rb0 = next(iter(budgets.values()))
    w("Delay stages, theory for a slowly varying C [samples of 50 us]:")
    for k, v in delay_stages(rb0).items():
        w(f"  {k:<50}{v:6.2f}")
    w(f"  {'sum':<50}{sum(delay_stages(rb0).values()):6.2f}")
    w("  (the prefilter acts on both sides of the regression, so it delays theta by less than its")
    w("  group delay). Measured on a C ramp of 12 /s (the fastest snap), noise-free, without transport:")
    for lab, (lh, lr, rip) in lags.items():
        w(f"  {lab:<58} C_hat {lh:6.2f}, C_raw {lr:6.2f} samples, C_raw ripple {rip:.2f} %")
    w("")
    w("Cramer-Rao bound, RC series at the paper's injection (100 V, 1 kHz, 20 kHz sampling),")
    w("sigma_C/C >= sqrt(2/N) sqrt(sv^2/|V|^2 + si^2/|I|^2) sqrt(1 + (w Rs C)^2), sv = 0.3011 V")
    w("(0.3 V + 16-bit quantization), si = 0.2000 uA; whole periods, offsets unknown:")
    sv = effective_noise(0.3, -3000.0, 3000.0, 16)
    si = effective_noise(0.2e-6, -200e-6, 200e-6, 16)
    w(f"  {'point':<28}{'C [pF]':>8}{'Rs [MOhm]':>10}{'wRsC':>6}{'|I| [uA]':>9}"
      f"{'N=20':>8}{'N=40':>8}{'N=100':>8}   [% std of C]   stroke std at N=20 [um]")
    for f in fixed:
        row = [crb_closed_form(f["C"], f["Rs"], 1000.0, 100.0, sv, si, n)[0] * 100 for n in (20, 40, 100)]
        wrc = 2 * math.pi * 1000 * f["Rs"] * f["C"]
        w(f"  {f'{f[chr(108) + chr(101) + chr(118) + chr(101) + chr(108)]:.0f} V, d = {f[chr(100)] * 1e3:.2f} mm':<28}"
          f"{f['C'] * 1e12:>8.1f}{f['Rs'] * 1e-6:>10.3f}{wrc:>6.2f}"
          f"{current_amplitude(f['C'], f['Rs'], 1000.0, 100.0) * 1e6:>9.1f}"
          + "".join(f"{x:>8.3f}" for x in row)
          + f"   {row[0] / 100 * stroke_sensitivity(f['d']) * 1e6:>10.1f}")
    f = fixed[len(fixed) // 2]
    w("  variants at the middle point, N = 20 / 40:")
    for lab, kw in (("offsets only (closed form)", {}), ("offset + linear trend per channel", {"trend": 1}),
                    ("voltage waveform known (current noise only)", {"known_voltage": True})):
        a = [crb_numeric(f["C"], f["Rs"], 1000.0, h, 100.0, sv, si, n, **kw)[0] * 100 for n in (20, 40)]
        w(f"    {lab:<46}{a[0]:.3f} / {a[1]:.3f} %")
    sh = [(sv / 100.0) ** 2, (si / current_amplitude(f['C'], f['Rs'], 1000.0, 100.0)) ** 2]
    w(f"  channel shares of the bound there: voltage {sh[0] / sum(sh) * 100:.0f} %, current "
      f"{sh[1] / sum(sh) * 100:.0f} % of the variance")
    w("")
    w("Efficiency of the paper's estimator (Table I: model 2, mu 0.7, tau_f 250 us, comb M = 20):")
    w("C_hat noise at a fixed stroke (noisy minus noise-free run, 0.5 s after 0.2 s of settling)")
    w(f"  {'point':<28}{'C_hat std':>10}{'C_raw std':>10}{'CRB(N_d)':>10}{'eff.':>7}{'N_eq':>7}"
      f"{'CRB(60)':>9}   (N_d = 2 lag + 1 = the window of the same delay)")
    lag = rb0.filter_lag
    n_d = 2.0 * lag + 1.0
    for f in fixed:
        b_d = crb_closed_form(f["C"], f["Rs"], 1000.0, 100.0, sv, si, n_d)[0]
        b_60 = crb_closed_form(f["C"], f["Rs"], 1000.0, 100.0, sv, si, 60)[0]
        neq = equivalent_samples(f["rel_hat"], f["C"], f["Rs"], 1000.0, 100.0, sv, si)
        w(f"  {f'{f[chr(108) + chr(101) + chr(118) + chr(101) + chr(108)]:.0f} V, d = {f[chr(100)] * 1e3:.2f} mm':<28}"
          f"{f['rel_hat'] * 100:>9.3f}%{f['rel_raw'] * 100:>9.3f}%{b_d * 100:>9.3f}%"
          f"{(b_d / f['rel_hat']) ** 2:>7.2f}{neq:>7.1f}{b_60 * 100:>8.3f}%")
    w(f"  filter-chain lag of C_hat (quasi-static ramp, without the {TRANSPORT} samples of transport): "
      f"{lag:.2f} samples, so N_d = {n_d:.1f}")
    w(f"  synthetic ideal RC (C {synth['C'] * 1e12:.0f} pF, Rs {synth['Rs'] * 1e-6:.2f} MOhm, no ADC): "
      f"C_hat {synth['hat'] * 100:.3f} %, C_raw {synth['raw'] * 100:.3f} %, CRB(N_d) "
      f"{synth['crb_d'] * 100:.3f} %, CRB(20) {synth['crb20'] * 100:.3f} %")
    w("")
    w("The knobs of the paper's estimator (RLS memory mu, prefilter tau_f, comb) on the same ideal RC:")
    w(f"  {'variant':<40}{'lag':>7}{'C_hat':>9}{'C_raw':>9}{'CRB(2lag+1)':>13}{'eff.':>7}")
    for label, lg, hat, raw, b, eff in tuning:
        w(f"  {label:<40}{lg:>7.2f}{hat * 100:>8.3f}%{raw * 100:>8.3f}%{b * 100:>12.3f}%{eff:>7.2f}")
    w("")
    w("Delay/noise trade-off. Model (the bound's view): the estimate is a causal FIR of the TRUE")
    w("stroke over the last N samples (after the 2 samples of transport) plus noise at the")
    w("Cramer-Rao level for the local C, Rs, d: class 'average' (boxcar, delay ~ N/2) and class")
    w("'predict' (least-squares line through the window, extrapolated to now: no lag on a ramp,")
    w("noise x sqrt(n sum w^2) ~ 2; 'predict2' the same with a parabola, best line only);")
    w("peak = mean of 3 noise realisations, RMS, and the delay-only")
    w("peak (no noise).  'window est.': the efficient window estimator itself (least-squares")
    w("phasors with offset and trend on both channels, oracle cone map) on the run's measured")
    w("samples (shipped seeds): noisy peak, noise-free peak, RMS of the noise (noisy - noise-free),")
    w("and the bound's noise RMS for the same window without the trend nuisance.  All in %.")
    for name in trade:
        w(f"  {name}: paper configuration peak {peaks_paper[name]:.2f} %, RMS "
          f"{figures(budgets[name].err['both'], budgets[name].keep)[1]:.2f} %; target peak "
          f"{0.5 * peaks_paper[name]:.2f} %")
        w(f"    {'':>13} | {'average':<33} | {'predict':<33} | window estimator")
        w(f"    {'N':>5}{'T [ms]':>8} | {'peak':>6}{'RMS':>6}{'delay':>7}{'snap':>7}{'slow':>7} | "
          f"{'peak':>6}{'RMS':>6}{'delay':>7}{'snap':>7}{'slow':>7} | {'peak':>7}{'nf-pk':>7}{'noise':>7}{'CRB':>7}")
        for p in TRADEOFF_PERIODS:
            n = p * 20
            ra, pa, da, _, sa, la, na = model[name]["average"][p]
            rp, pp, dp, _, sp, lp, _ = model[name]["predict"][p]
            (_, _, pk, _), (_, _, pk0, _), nr = trade[name][p]
            w(f"    {n:>5}{n * h * 1e3:>8.2f} | {pa:>6.2f}{ra:>6.2f}{da:>7.2f}{sa:>7.2f}{la:>7.2f} | "
              f"{pp:>6.2f}{rp:>6.2f}{dp:>7.2f}{sp:>7.2f}{lp:>7.2f} | {abs(pk):>7.2f}{abs(pk0):>7.2f}{nr:>7.2f}"
              f"{na:>7.2f}")
    w("  best of each class (model):")
    for name in trade:
        parts = []
        for kind in ("average", "predict", "predict2"):
            best = min(TRADEOFF_PERIODS, key=lambda p: model[name][kind][p][1])
            parts.append(f"{kind} {model[name][kind][best][1]:.2f} % at N = {best * 20} "
                         f"(RMS {model[name][kind][best][0]:.2f} %)")
        w(f"    {name:<14} " + "; ".join(parts) + f"; paper {peaks_paper[name]:.2f} %, target "
          f"{0.5 * peaks_paper[name]:.2f} %")
    w("  predict class with the voltage phasor known (no voltage noise in the bound):")
    for name in trade:
        mk = model[name]["predict, voltage known"]
        best = min(TRADEOFF_PERIODS, key=lambda p: mk[p][1])
        w(f"    {name:<14} {mk[best][1]:.2f} % at N = {best * 20} (RMS {mk[best][0]:.2f} %) = "
          f"{mk[best][1] / peaks_paper[name]:.2f} x the paper configuration's peak")
    w("  the snap-throughs alone (|v| > 20 mm/s; an estimator free to average longer in the slow parts")
    w("  is bound by them): min over N of the snap-through peak, per class, and the ratio to the")
    w("  paper configuration's peak:")
    kinds = ("average", "predict", "predict2", "predict, voltage known", "predict2, voltage known")
    w(f"    {'':<14}" + "".join(f"{k:>25}" for k in kinds))
    for name in trade:
        cells = []
        for kind in kinds:
            mk = model[name][kind]
            best = min(TRADEOFF_PERIODS, key=lambda p: mk[p][4])
            cells.append(f"{mk[best][4]:.2f} % ({mk[best][4] / peaks_paper[name]:.2f}x) N={best * 20}")
        w(f"    {name:<14}" + "".join(f"{c:>25}" for c in cells))
    return "\n".join(L)


def run_budget(out, ssp_dir="ssp", stop_time=None, runs=VALIDATION, log=None):
    """Run everything and write ``out/budget.txt``; returns (the report, the arguments of
    :func:`deasense.analysis.error_budget_plots.plot` but its path)."""
    os.makedirs(out, exist_ok=True)
    t0 = time.time()
    log = log or (lambda s: print(s, flush=True))
    log("budget runs (4 noise cases per run):")
    lags = {"quasi-static, Table I": chain_lag(),
            "quasi-static, tau_f = 0 (no prefilter)": chain_lag(tau_f=0.0),
            "quasi-static, no comb (post_filter 0)": chain_lag(post_filter=0),
            "exact RC, motional current, bias 2000 V (snap-up)": chain_lag(quasi_static=False, bias=2000.0),
            "exact RC, motional current, bias 900 V (snap-down)": chain_lag(quasi_static=False, bias=900.0)}
    budgets = budget_runs(runs, ssp_dir, stop_time, log, lags["quasi-static, Table I"][0])
    lag = lags["quasi-static, Table I"][0]
    log("fixed-stroke runs:")
    fixed = [fixed_stroke_noise(level, ssp_dir) for level in FIXED_LEVELS]
    mid = fixed[len(fixed) // 2]
    hat, raw = paper_noise_synthetic(mid["C"], mid["Rs"])
    synth = {"C": mid["C"], "Rs": mid["Rs"], "hat": hat, "raw": raw,
             "crb_d": crb_closed_form(mid["C"], mid["Rs"], 1000.0, 100.0, 0.3, 0.2e-6, 2 * lag + 1)[0],
             "crb20": crb_closed_form(mid["C"], mid["Rs"], 1000.0, 100.0, 0.3, 0.2e-6, 20)[0]}
    log("trade-off:")
    trade = {n: window_class_errors(rb) for n, rb in budgets.items()}
    model = {n: {k: tradeoff_model(rb, kind=k) for k in ("average", "predict", "predict2")}
             for n, rb in budgets.items()}
    for n, rb in budgets.items():
        # the bound without the voltage channel's noise (voltage phasor known, e.g. averaged
        # over a long time or taken from the FPGA's command): only the ADC's quantization left
        model[n]["predict, voltage known"] = tradeoff_model(rb, kind="predict", v_noise=0.0)
        model[n]["predict2, voltage known"] = tradeoff_model(rb, kind="predict2", v_noise=0.0)
    peaks = {n: abs(figures(rb.err["both"], rb.keep)[2]) for n, rb in budgets.items()}
    tuning = tuning_family(mid["C"], mid["Rs"])
    text = report(budgets, fixed, synth, trade, model, peaks, lags, tuning)
    text += f"\n\n(deasense budget, {time.time() - t0:.0f} s)\n"
    atomic_write(os.path.join(out, "budget.txt"), text)
    return text, (budgets, trade, model, peaks, fixed)
