"""AmplifierCore: contract, injection spectrum after the bandwidth model, limits, logging,
measurement timing and noise, state, parameters, and the numpy-free import."""
import cmath
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from deasense.core.amplifier.amplifier import AmplifierCore
from deasense.core.errors import ParameterError, StepError
from deasense.core.params import Param

H = 50e-6
SRC = os.path.join(os.path.dirname(__file__), "..", "src")


def run(core, n, v_load=0.0, i_load=0.0, v_ref=0.0, t0=0.0, h=H, out=("v_out",)):
    rec = np.empty((n, len(out)))
    for k in range(n):
        core.step(t0 + k * h, h, v_ref, v_load, i_load)
        for j, name in enumerate(out):
            rec[k, j] = getattr(core, name)
    return rec


def line(x, t, f):
    """Amplitude and phase of the line A sin(2 pi f t + p) in x sampled at t (whole periods)."""
    c = 2.0 * np.mean(x * np.exp(-2j * np.pi * f * t))     # = A exp(j (p - pi/2))
    return abs(c), cmath.phase(c * 1j)


def fft_line(x, h, f):
    X = np.fft.rfft(x) / len(x) * 2
    k = int(round(f * len(x) * h))
    assert abs(np.fft.rfftfreq(len(x), h)[k] - f) < 1e-9    # a bin exactly on the line
    return abs(X[k]), cmath.phase(X[k] * 1j), X


# --------------------------------------------------------------------------- injection
@pytest.mark.parametrize("compensate", [1, 0])
def test_sensing_line_amplitude_and_phase(compensate):
    core = AmplifierCore(waveform=1, sense_compensate=compensate)
    n_skip, n = 400, 20000            # 20 ms of transient (pole: 0.13 ms), then 1 s = 1000 periods
    x = run(core, n_skip + n)[n_skip:, 0]
    t = (np.arange(n_skip, n_skip + n) + 1) * H
    # The FFT bin's phase is referred to t = t[0]: shift it to the absolute time origin.
    amp, ph, X = fft_line(x, H, 1000.0)
    ph -= 2 * np.pi * 1000.0 * t[0]
    G = core.injection_response(1000.0, H)
    assert amp == pytest.approx(100.0 * abs(G), rel=1e-9)
    assert math.remainder(ph - cmath.phase(G), 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # the documented numbers (module docstring): the pole is solved exactly for the
    # continuous injection, so the line is that of the continuous pole
    if compensate:
        assert abs(G) == pytest.approx(1.0, abs=1e-12) and abs(cmath.phase(G)) < 1e-12
        assert amp == pytest.approx(100.0, rel=1e-9)        # the set 100 V
    else:
        Hc = 1.0 / (1.0 + 1j * 1000.0 / 1200.0)
        assert G == pytest.approx(Hc, abs=1e-12)
        assert abs(G) == pytest.approx(0.76822, abs=1e-5)
        assert math.degrees(cmath.phase(G)) == pytest.approx(-39.81, abs=0.01)
    # nothing else but DC and the line
    X[0] = 0.0
    X[int(round(1000.0 * n * H))] = 0.0
    assert np.max(np.abs(X)) < 1e-9


def test_ideal_amplifier_passes_the_sine_exactly():
    core = AmplifierCore(waveform=1, bandwidth=0.0)
    x = run(core, 2000)[:, 0]
    t = (np.arange(2000) + 1) * H
    assert np.max(np.abs(x - (1300.0 + 100.0 * np.sin(2 * np.pi * 1000.0 * t)))) < 1e-9


def test_line_on_calibration_sine_run():
    # Default run: 0.5 Hz unipolar sine with the injection; 2 s window after a 2 s start
    # holds whole periods of both, so each is one exact FFT bin.
    core = AmplifierCore()
    n = 40000
    x = run(core, 2 * n)[n:, 0]
    t = (np.arange(n, 2 * n) + 1) * H
    amp, ph = line(x, t, 1000.0)
    G = core.injection_response(1000.0, H)
    assert amp == pytest.approx(100.0 * abs(G), rel=1e-9)   # measured 4e-15
    assert abs(ph - cmath.phase(G)) < 1e-9                    # measured 1e-13 rad
    a_act, _ = line(x, t, 0.5)
    Hc = 1.0 / (1.0 + 1j * 0.5 / 1200.0)
    assert a_act == pytest.approx(1000.0 * abs(Hc), rel=1e-6)
    assert x.min() > 150.0 and x.max() < 2450.0      # bias keeps v - injection above 0


def test_multisine_lines():
    core = AmplifierCore(waveform=1, sense_mode=2, multisine_a3=0.0, multisine_a4=40.0)
    n_skip, n = 400, 20000
    x = run(core, n_skip + n)[n_skip:, 0]
    t = (np.arange(n_skip, n_skip + n) + 1) * H
    from deasense.core.amplifier.waveforms import schroeder_phases
    ph0 = schroeder_phases(4)
    for f, a, p0 in ((250.0, 25.0, ph0[0]), (500.0, 25.0, ph0[1]), (1000.0, 40.0, ph0[3])):
        amp, ph = line(x, t, f)
        G = core.injection_response(f, H)
        assert amp == pytest.approx(a * abs(G), rel=1e-6)
        assert math.remainder(ph - p0 - cmath.phase(G), 2 * math.pi) == pytest.approx(0, abs=1e-6)
    assert line(x, t, 750.0)[0] < 1e-6                     # amplitude 0: component unused


def test_injection_off():
    core = AmplifierCore(waveform=1, sense_mode=0, start_from_zero=0)
    assert np.all(run(core, 100)[:, 0] == 1300.0)


def test_no_phase_drift_long_run():
    # The injection is a function of t + h: at t = 1000 s it is still on the formula.
    core = AmplifierCore(waveform=1, bandwidth=0.0)
    core.initialize(1000.0)
    for k in range(5):
        t = 1000.0 + k * H
        core.step(t, H, 0.0, 0.0, 0.0)
        assert core.v_out == pytest.approx(1300.0 + 100.0 * math.sin(2 * math.pi * 1000.0 * (t + H)),
                                           abs=1e-6)


# --------------------------------------------------------------------------- limits, logging
def warnings_with(core, text):
    return [m for m in core.drain_messages() if text in m[1]]


def episodes(flag):
    f = np.asarray(flag) > 0.5
    return int(np.sum(f[1:] & ~f[:-1]) + f[0])


def test_clamp_at_zero_logged_once_per_episode():
    core = AmplifierCore(waveform=1, v_const=50.0, bandwidth=0.0)
    core.drain_messages()
    rec = run(core, 200, out=("v_out", "v_cmd", "clamped"))
    assert rec[:, 0].min() == 0.0
    assert np.all(rec[:, 0] == np.clip(rec[:, 1], 0.0, 2500.0))
    assert np.all((rec[:, 2] == 1.0) == (rec[:, 1] < 0.0))
    n_ep = episodes(rec[:, 2])
    assert n_ep == 10                                        # 10 ms: 10 negative half-waves
    msgs = warnings_with(core, "clamped at 0 V")
    assert len(msgs) == n_ep and all(s == "warning" for s, _ in msgs)


def test_clamp_at_v_max():
    core = AmplifierCore(waveform=1, v_const=2450.0, bandwidth=0.0)
    core.drain_messages()
    rec = run(core, 400, out=("v_out", "clamped"))
    assert rec[:, 0].max() == 2500.0 and np.all(rec[:, 0] <= 2500.0)
    assert len(warnings_with(core, "clamped at v_max")) == episodes(rec[:, 1]) == 20


def test_output_never_leaves_range_through_the_pole():
    core = AmplifierCore(waveform=3, square_tau=0.0, v_low=0.0, v_high=2500.0, sense_amplitude=300.0)
    x = run(core, 60000)[:, 0]
    assert x.min() >= 0.0 and x.max() <= 2500.0


def test_slew_rate_limit():
    sr = 2e6                                                  # 100 V per step
    core = AmplifierCore(waveform=3, square_tau=0.0, sense_mode=0, bandwidth=0.0, slew_rate=sr,
                         wave_delay=1.02e-3, start_from_zero=0)                  # first edge (300 -> 700 V) at step 21
    core.drain_messages()
    assert core.v_out == 300.0
    rec = run(core, 200, out=("v_out", "limited"))
    dv = np.diff(np.concatenate([[300.0], rec[:, 0]]))
    assert np.max(np.abs(dv)) == pytest.approx(sr * H, rel=1e-9)
    k = int(np.argmax(rec[:, 1]))
    assert k == 20 and rec[k, 0] == pytest.approx(400.0)      # slewed, 100 V per step
    assert rec[k + 3, 0] == pytest.approx(700.0) and rec[k + 3, 1] == 0.0  # last 100 V fits
    assert np.all(rec[k:k + 3, 1] == 1.0)
    assert len(warnings_with(core, "slew-rate")) == episodes(rec[:, 1]) == 1


def test_current_limit_scales_the_step():
    core = AmplifierCore(waveform=0, sense_mode=0, bandwidth=0.0, i_max=2e-3)
    core.initialize(0.0)
    core.drain_messages()
    core.step(0.0, H, 1000.0, 0.0, 5e-3)       # load draws 5 mA while the step rises
    assert core.v_out == pytest.approx(1000.0 * 2.0 / 5.0) and core.limited == 1.0
    core.step(H, H, 1000.0, 0.0, 1e-3)          # back under the limit
    assert core.v_out == 1000.0 and core.limited == 0.0
    core.step(2 * H, H, 0.0, 0.0, 5e-3)         # falling step with a charging current: not limited
    assert core.v_out == 0.0
    assert len(warnings_with(core, "current limited")) == 1


def test_over_range_flag_and_log():
    core = AmplifierCore(waveform=1)
    core.drain_messages()
    rec = run(core, 5, v_load=3500.0, i_load=0.0, out=("v_meas", "over_range"))
    q = 6000.0 / 2**16
    assert np.all(rec[:, 0] == 3000.0 - q) and np.all(rec[:, 1] == 1.0)
    rec = run(core, 5, v_load=1000.0, i_load=-250e-6, t0=5 * H, out=("i_meas", "over_range"))
    assert np.all(rec[:, 0] == -200e-6) and np.all(rec[:, 1] == 1.0)
    rec = run(core, 5, v_load=1000.0, i_load=0.0, t0=10 * H, out=("over_range",))
    assert np.all(rec[:, 0] == 0.0)
    msgs = core.drain_messages()
    assert len([m for m in msgs if "voltage measurement over range" in m[1]]) == 1
    assert len([m for m in msgs if "current measurement over range" in m[1]]) == 1


# --------------------------------------------------------------------------- measurement
def test_measurement_is_of_the_previous_inputs_both_channels_alike():
    core = AmplifierCore(v_noise=0.0, i_noise=0.0, adc_bits=0, aaf_tau=0.0)
    core.initialize(0.0)
    assert core.v_meas == 0.0 and core.i_meas == 0.0          # inputs at their start values
    for k in range(20):
        core.step(k * H, H, 0.0, 100.0 * k, 1e-6 * k)
        assert core.v_meas == 100.0 * k and core.i_meas == 1e-6 * k
        assert core.p_meas == core.v_meas * core.i_meas


def test_noise_through_the_core():
    core = AmplifierCore(seed=5)
    rec = run(core, 100_000, v_load=1300.0, i_load=10e-6, out=("v_meas", "i_meas"))
    ev, ei = rec[:, 0] - 1300.0, rec[:, 1] - 10e-6
    # quantization adds q^2/12 (0.09 V and 6.1 nA steps): 0.3 -> 0.3012 V, 0.2 -> 0.20008 uA
    assert ev.std() == pytest.approx(0.3, rel=0.05) and ei.std() == pytest.approx(0.2e-6, rel=0.05)
    assert abs(ev.mean()) < 4 * 0.3 / math.sqrt(1e5) and abs(ei.mean()) < 4 * 0.2e-6 / math.sqrt(1e5)
    assert abs(np.corrcoef(ev, ei)[0, 1]) < 4 / math.sqrt(1e5)


def test_seed_reproducible_and_instances_differ():
    a = run(AmplifierCore(seed=3), 3000, 1000.0, 1e-5, out=("v_meas", "i_meas"))
    b = run(AmplifierCore(seed=3), 3000, 1000.0, 1e-5, out=("v_meas", "i_meas"))
    c = run(AmplifierCore(seed=4), 3000, 1000.0, 1e-5, out=("v_meas", "i_meas"))
    assert np.array_equal(a, b) and not np.array_equal(a[:, 0], c[:, 0])
    assert not np.array_equal(a[:, 1], c[:, 1])
    # re-initialising restarts the same noise
    core = AmplifierCore(seed=3)
    run(core, 777)
    core.initialize(0.0)
    assert np.array_equal(run(core, 3000, 1000.0, 1e-5, out=("v_meas", "i_meas")), a)


# --------------------------------------------------------------------------- contract
OUTS = tuple(s.name for s in AmplifierCore.OUTPUTS)


@pytest.mark.parametrize("params", [{}, {"waveform": 3, "aaf_tau": 1e-4},
                                    {"waveform": 4, "sense_mode": 2, "v_const": 10.0}])
def test_state_save_restore_identical(params):
    core = AmplifierCore(**params)
    rec0 = run(core, 1001, 800.0, 3e-5, out=OUTS)
    state = json.loads(json.dumps(core.get_state()))
    a = run(core, 3000, 900.0, -2e-5, t0=1001 * H, out=OUTS)
    other = AmplifierCore(**params)            # a fresh instance, as an FMU restore would use
    other.set_state(state)
    assert all(getattr(other, n) == rec0[-1, j] for j, n in enumerate(OUTS))
    b = run(other, 3000, 900.0, -2e-5, t0=1001 * H, out=OUTS)
    assert np.array_equal(a, b)
    core.set_state(state)                      # and the same instance
    assert np.array_equal(a, run(core, 3000, 900.0, -2e-5, t0=1001 * H, out=OUTS))


def test_initialize_sets_outputs_at_t0():
    core = AmplifierCore(waveform=2, bandwidth=0.0, start_from_zero=0)
    core.initialize(0.25)
    v = 300.0 + 1000.0 * (1 - math.cos(2 * math.pi * 0.5 * 0.25)) + 100.0 * math.sin(2 * math.pi * 250.0)
    assert core.v_out == pytest.approx(v, abs=1e-9)
    assert all(isinstance(getattr(core, n), float) for n in OUTS)


@pytest.mark.parametrize("bad", [
    dict(h=0.0), dict(h=-H), dict(h=math.nan), dict(h=math.inf), dict(t=math.nan),
    dict(v_ref=math.nan), dict(v_load=math.inf), dict(i_load=-math.inf)])
def test_refused_step_changes_nothing(bad):
    core = AmplifierCore(waveform=3)
    run(core, 101, 500.0, 1e-5)
    before = json.dumps(core.get_state())
    args = dict(t=101 * H, h=H, v_ref=0.0, v_load=500.0, i_load=1e-5)
    args.update(bad)
    with pytest.raises(StepError) as exc:
        core.step(args["t"], args["h"], args["v_ref"], args["v_load"], args["i_load"])
    name = next(iter(bad))
    if name in ("v_ref", "v_load", "i_load"):
        assert name in str(exc.value)
    assert json.dumps(core.get_state()) == before


@pytest.mark.parametrize("params,name", [
    ({"waveform": 5}, "waveform"), ({"waveform": 1.5}, "waveform"), ({"v_max": -1.0}, "v_max"),
    ({"seed": -1}, "seed"), ({"square_order": 3}, "square_order"), ({"sense_mode": 3}, "sense_mode"),
    ({"sense_freq": math.nan}, "sense_freq"), ({"bandwidth": -5.0}, "bandwidth"),
    ({"v_low": 2000.0, "v_high": 1000.0}, "v_high"), ({"adc_bits": 40}, "adc_bits"),
    ({"v_range_min": 10.0, "v_range_max": 0.0}, "v_range_max"), ({"i_noise": -1e-6}, "i_noise"),
    ({"sweep_duration": 0.0}, "sweep_duration"), ({"not_a_param": 1.0}, "not_a_param")])
def test_bad_parameters_name_the_parameter(params, name):
    with pytest.raises(ParameterError, match=name):
        AmplifierCore(**params)


def test_declarations():
    names = [p.name for p in AmplifierCore.PARAMETERS]
    assert len(names) == len(set(names))
    for p in AmplifierCore.PARAMETERS:
        assert isinstance(p, Param) and p.description
        assert p.check(p.default) == p.default
    for n in ("waveform", "sense_amplitude", "sense_freq", "v_max", "seed"):
        assert n in names
    assert [s.name for s in AmplifierCore.INPUTS] == ["v_ref", "v_load", "i_load"]
    for n in ("v_out", "v_meas", "i_meas", "p_meas"):
        assert n in OUTS
    defaults = {p.name: p.default for p in AmplifierCore.PARAMETERS}
    assert (defaults["sense_amplitude"], defaults["sense_freq"], defaults["v_max"]) == (100.0, 1000.0, 2500.0)
    from deasense.fmu.units import UNITS
    for s in AmplifierCore.PARAMETERS + AmplifierCore.INPUTS + AmplifierCore.OUTPUTS:
        assert s.unit == "" or s.unit in UNITS, s.name


def test_runtime_modules_import_without_numpy():
    code = ("import sys; sys.modules['numpy'] = None; sys.modules['scipy'] = None\n"
            "import deasense.core.amplifier.waveforms, deasense.core.amplifier.measurement, deasense.core.amplifier.amplifier\n"
            "c = deasense.core.amplifier.amplifier.AmplifierCore(); c.step(0.0, 5e-5, 0.0, 0.0, 0.0)\n"
            "print(c.v_out)")
    env = dict(os.environ, PYTHONPATH=os.path.abspath(SRC))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_paper_runs_stay_in_range():
    from deasense.core.amplifier.amplifier import PAPER_RUNS
    for name, (params, stop) in PAPER_RUNS.items():
        core = AmplifierCore(**params)
        core.drain_messages()
        n = int(round(stop / H))
        lo, hi = math.inf, -math.inf
        for k in range(0, n, 1):
            core.step(k * H, H, 0.0, 1000.0, 0.0)
            v = core.v_out
            if k < 200:     # the switch-on from 0 V (start_from_zero) takes < 10 ms
                continue
            lo = v if v < lo else lo
            hi = v if v > hi else hi
        assert 150.0 < lo and hi < 2450.0, name      # never clamped: v - injection > 0
        assert not [m for m in core.drain_messages() if "clamped" in m[1]], name


def test_injection_above_nyquist_is_reported_once():
    core = AmplifierCore(sense_freq=15000.0)
    core.drain_messages()
    run(core, 10)
    assert len([m for m in core.drain_messages() if "Nyquist" in m[1]]) == 1


def test_switch_on_from_zero_then_tracks_the_command():
    """Default start: every output 0 at t0 (no noise drawn), then the pole carries v_out up."""
    core = AmplifierCore(waveform=1, sense_mode=0)
    assert (core.v_out, core.v_meas, core.i_meas, core.p_meas) == (0.0, 0.0, 0.0, 0.0)
    settled = AmplifierCore(waveform=1, sense_mode=0, start_from_zero=0)
    assert settled.v_out == 1300.0
    rec = run(core, 200)[:, 0]
    assert np.all(np.diff(rec) >= 0) and rec[0] > 0.0
    tau = 1.0 / (2 * math.pi * 1200.0)
    k = int(round(10 * tau / H))
    assert rec[k] == pytest.approx(1300.0, rel=1e-3)


# --------------------------------------------------------------------------- dv_out (the continuous drive voltage)
@pytest.mark.parametrize("params", [{}, {"sense_compensate": 0}, {"waveform": 4, "sweep_f1": 10.0},
                                    {"waveform": 3}, {"bandwidth": 0.0}])
def test_dv_out_is_the_derivative_of_v_out(params):
    """The pole is solved exactly for the continuous command, so v_out does not depend on the
    step: a run at h/50 gives the same output at the common points, and its central
    difference there is the derivative that dv_out states."""
    coarse = AmplifierCore(**params)
    fine = AmplifierCore(**params)
    n = 4000                                                      # 0.2 s, across the switch-on
    a = run(coarse, n, out=("v_out", "dv_out"))
    b = run(fine, n * 50, h=H / 50, out=("v_out",))[:, 0]
    vb = b[49::50]
    scale = np.max(np.abs(a[:, 0]))
    assert np.max(np.abs(a[:, 0] - vb)) < 2e-6 * scale            # measured ~1e-9 (actuation FOH)
    fd = (b[50::50] - b[48::50][: len(b[50::50])]) / (2 * H / 50)
    dv = a[: len(fd), 1]
    skip = 40                                                     # switch-on from 0 V (first 2 ms)
    err = np.abs(dv[skip:] - fd[skip:])
    assert np.max(err) < 2e-4 * np.max(np.abs(fd[skip:])), np.max(err)


def test_dv_out_under_limits():
    core = AmplifierCore(waveform=1, v_const=0.0, sense_amplitude=100.0)   # clamps at 0 half the time
    rec = run(core, 2000, out=("v_out", "dv_out", "clamped"))
    clamped = rec[:, 2] == 1.0
    assert clamped.any() and np.all(rec[clamped, 1] == 0.0)
    slew = AmplifierCore(waveform=1, v_const=2000.0, slew_rate=1e6, start_from_zero=1)
    rec = run(slew, 200, out=("v_out", "dv_out", "limited"))
    lim = rec[:, 2] == 1.0
    assert lim.any() and np.all(rec[lim, 1] == pytest.approx(1e6))


def test_current_channel_lag():
    """i_lag_tau: a first-order lag of the current channel only, phase atan(w tau)."""
    tau = 5e-6
    core = AmplifierCore(waveform=1, i_lag_tau=tau, v_noise=0.0, i_noise=0.0, adc_bits=0)
    n = 4000
    t = np.arange(n) * H
    w = 2 * np.pi * 1000.0
    rec = np.empty((n, 2))
    for k in range(n):
        core.step(t[k], H, 0.0, 300 + 100 * math.sin(w * t[k]), 1e-5 * math.sin(w * t[k]))
        rec[k] = core.v_meas, core.i_meas
    tt = t[2000:] + H
    _, pv = line(rec[2000:, 0] - 300, tt, 1000.0)
    _, pi_ = line(rec[2000:, 1], tt, 1000.0)
    a = math.exp(-H / tau)
    r = tau / H * (1 - a)
    z1 = cmath.exp(-1j * w * H)
    Hd = ((1 - r) + (r - a) * z1) / (1 - a * z1)                  # the pole, first-order hold
    assert math.remainder(pi_ - pv - cmath.phase(Hd), 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert math.degrees(pv - pi_) == pytest.approx(math.degrees(math.atan(w * tau)), abs=0.1)
