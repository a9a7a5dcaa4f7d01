"""AmplifierCore: the driving electronics of the paper's bench.

What it stands for (Sec. IV): the FPGA generates the actuation waveform and adds
the sensing injection (100 V, 1 kHz in all self-sensing runs, Sec. IV.B); a Trek
610E amplifier drives the DEA; a voltage monitor and the authors' current
sensing circuit (+-200 uA, 0.1 %) are sampled by the FPGA at 20 kHz.

Signal path at ``step(t, h, v_ref, v_load, i_load)``, computing the outputs at ``t + h``:

1. command ``v_cmd = v_act(t+h) + v_inj(t+h)``: both are pure functions of time
   (:mod:`deasense.waveforms`) evaluated at ``t + h`` as the master computes it, so
   there is no phase drift however long the run; with ``waveform`` 0 the actuation
   is the input ``v_ref`` received at ``t`` (held, one step of latency like any
   Jacobi connection).
2. small-signal bandwidth: a first-order low-pass ``tau y' = u - y``,
   ``tau = 1 / (2 pi bandwidth)``, solved exactly for the continuous command:
   the injection is a sum of sines, whose response through the pole is
   the closed-form line ``P(t) = sum |A H(jw)| sin(w t + p + arg H(jw))``; the rest
   ``z = y - P`` obeys ``tau z' = act - z`` exactly, and ``act`` (0.5-10 Hz) is linear
   between communication points to ~1e-9: ``z+ = a z + b1 act + b0 act+`` with
   ``a = e^(-h/tau)``, ``b0 = 1 - tau/h (1 - a)``, ``b1 = tau/h (1 - a) - a``.
   ``dv_out = (u - y) / tau`` is then the exact time derivative of the output (the
   pole's own equation), unless a limit acts (below).  Default 1.2 kHz, the large-signal bandwidth of the
   Trek 610E (NOTES.md): taking it as the small-signal pole is the conservative
   reading (a small signal is never slower than a large one).
3. slew-rate limit: ``|y+ - y| <= slew_rate * h`` (Trek 610E: above 35 V/us).
4. output-current limit: when the load current received at ``t`` exceeds
   ``i_max`` and the step would drive it further the same way, the voltage step
   is scaled by ``i_max / |i_load|``; into a capacitive load the current is
   proportional to the step, so the next current is brought back to about
   ``i_max`` (one step of latency, the load current is known only at ``t``).
5. clamp to ``[0, v_max]`` (Sec. II.A: 2.5 kV breakdown safety).  The filter
   state is the limited output, as in a real amplifier that slews or saturates.

``dv_out`` [V/s], the time derivative of ``v_out`` at the same instant (the plant's
``dv`` with ``hold`` = 1, a cubic Hermite reconstruction of the continuous output):
``(u - y) / tau`` in the linear regime; ``+-slew_rate`` while slewing; the pole's
slope scaled like the step while current limited; 0 while clamped.  With no pole
(``bandwidth`` 0) it is the derivative of the command: the injection's analytically,
the actuation's by a central difference of its closed form over +-1 us (the
actuation is smooth on that scale except at an unfiltered square edge).

Sensing injection and the bandwidth (``sense_compensate``): with 1 (default) the
FPGA pre-scales every injected component by ``1 / H(j w)`` of the continuous pole
(amplitude ``sqrt(1 + (f / bandwidth)^2)``, phase advance ``atan(f / bandwidth)``),
so the output carries the sensing line with the amplitude the experimenter set,
as the paper reports "a 100 V sensing signal".  What remains is the difference
between the sampled (first-order-hold) filter and the continuous pole:
:meth:`AmplifierCore.injection_response` returns the exact complex gain from the
injection parameters to the line in ``v_out`` sampled at the communication
points: since the pole is solved exactly for the continuous command this is the
continuous gain (1 kHz, 1.2 kHz: exactly 1 compensated, i.e. the 100 V line set;
0.76822 at -39.81 deg uncompensated).  (A pole discretised for a piecewise-linear command,
as in the first releases, gives 0.99178 compensated: the first-order hold's interpolation of
a sine sampled 20 times per period.)  The compensated command peak is
``sqrt(1 + (f / bandwidth)^2)`` times ``sense_amplitude`` (130 V at 1 kHz), which
the default levels leave room for (300 V - 130 V > 0).

Measurement (:mod:`deasense.measurement`): ``v_meas(t+h)``, ``i_meas(t+h)`` are the
measurement of ``v_load(t)``, ``i_load(t)``, the plant's outputs at ``t``, so both
channels are delayed alike by one step.  ``p_meas = v_meas * i_meas``.  Defaults:
current +-200 uA with 0.2 uA RMS noise (the sensing circuit of Sec. IV: 0.1 % of
the range); voltage +-3 kV with 0.3 V RMS: an HV divider/monitor scaled so that
v_max = 2.5 kV sits at 83 % of full scale (an over-range then means a real fault,
and the bipolar range shows a negative excursion instead of hiding it at 0), and
0.3 V is 0.01 % of the range, the noise of a 1:1000 monitor (0.3 mV at the ADC,
a few LSB of a 16-bit +-10 V converter); it is 0.3 % of the 100 V injection.
16-bit ADC on both (FPGA acquisition): steps 0.092 V and 6.1 nA, far below the
noise.  The anti-alias filter is off by default (the estimator has its own
prefilter F(z), Table I).

Current-channel phase lag (``i_lag_tau``, default 0 = off; a non-ideality of the real bench):
a first-order low-pass on the current channel alone, ``tau_i i_f' = i - i_f``, solved
exactly for a current linear between the samples (as the pole above), applied to the
measured current (the sensing circuit's transimpedance stage
and its filter; the voltage monitor is taken as ideal).  Its phase lag at the sensing
frequency, ``atan(w tau_i)`` (1 deg at 1 kHz for 2.8 us), is a lag of i against v.

Paper runs (Sec. IV.B, Fig. 11-14): :data:`PAPER_RUNS` gives the parameters and
a stop time for each; the paper does not state levels or durations, so these are
choices: 300 V .. 2.3 kV keeps v - injection (130 V commanded) above 0 and
v + injection below 2.5 kV, and spans force ~ v^2 from 2 % to 100 %.

Log messages: ``core.messages`` is a list of ``(severity, text)`` tuples,
severity ``"info"`` or ``"warning"``, appended when a condition *starts* (one
message per episode, not per step): clamping at 0 or at ``v_max``, slew-rate
limiting, current limiting, over-range of either ADC channel.  The adapter
drains (reads and clears) the list after every call; ``drain_messages()`` does
the same for other users.  At most ``MAX_MESSAGES`` pend; then one notice and
silence until drained.  Pending messages are not part of the state; the
episode flags are (a restored run logs as the original did).

Standard library only: this module runs inside the Amplifier FMU.
"""
from __future__ import annotations

import cmath
import math

from . import waveforms
from ..errors import ParameterError, StepError
from .measurement import MeasurementChain
from ..params import TIME_TOL_STEP, TIME_TOL_TIME, CoreBase, Param, Signal, check_finite, check_step, resolve

_TOL_H2 = TIME_TOL_STEP ** 2
_TOL_T2 = TIME_TOL_TIME ** 2

# Bits of the limit/episode mask.
CLAMP_LOW, CLAMP_HIGH, SLEW, CURRENT, OVER_V, OVER_I = 1, 2, 4, 8, 16, 32
_EPISODE_TEXT = {
    CLAMP_LOW: "output clamped at 0 V (command below 0)",
    CLAMP_HIGH: "output clamped at v_max = {v_max:g} V",
    SLEW: "output slew-rate limited at {slew_rate:g} V/s",
    CURRENT: "output current limited at i_max = {i_max:g} A",
    OVER_V: "voltage measurement over range [{v_range_min:g}, {v_range_max:g}] V",
    OVER_I: "current measurement over range [{i_range_min:g}, {i_range_max:g}] A",
}

_P = Param
PARAMETERS = (
    _P("waveform", 2, "", "actuation waveform", 0, 4, integer=True,
       choices={0: "external v_ref", 1: "constant v_const", 2: "unipolar sine (calibration, Fig. 11)",
                3: "filtered increasing-amplitude square wave (Fig. 12)",
                4: "linear sinesweep (Fig. 13, 14)"}),
    _P("v_const", 1300.0, "V", "actuation level of waveform 1", 0.0, 10000.0),
    _P("v_low", 300.0, "V", "low level of waveforms 2-4 (keeps v - injection above 0)", 0.0, 10000.0),
    _P("v_high", 2300.0, "V", "high level of waveforms 2-4 (with the injection below v_max)",
       0.0, 10000.0),
    _P("wave_delay", 0.0, "s", "start of waveforms 2-4; before it they hold v_low", 0.0, None),
    _P("sine_freq", 0.5, "Hz", "frequency of the unipolar sine (waveform 2)", 0.0, 1000.0),
    _P("square_period", 2.0, "s", "period of one high/low pair of the square wave (waveform 3)",
       1e-6, None),
    _P("square_steps", 5, "", "number of increasing amplitudes before the square wave repeats",
       1, 10000, integer=True),
    _P("square_tau", 0.05, "s", "time constant of the square wave's low-pass (0: unfiltered)",
       0.0, None),
    _P("square_order", 2, "", "order of the square wave's low-pass", 1, 2, integer=True,
       choices={1: "1 / (1 + s tau)", 2: "1 / (1 + s tau)^2, critically damped"}),
    _P("sweep_f0", 0.0, "Hz", "start frequency of the sinesweep (waveform 4)", 0.0, 1000.0),
    _P("sweep_f1", 2.0, "Hz", "stop frequency of the sinesweep (2 or 10 in the paper)", 0.0, 1000.0),
    _P("sweep_duration", 20.0, "s", "duration of the sweep; afterwards it stays at sweep_f1",
       1e-6, None),
    _P("sense_mode", 1, "", "sensing injection", 0, 2, integer=True,
       choices={0: "off", 1: "sine sense_amplitude at sense_freq",
                2: "multisine multisine_f1..4 / multisine_a1..4, Schroeder phases"}),
    _P("sense_amplitude", 100.0, "V", "amplitude of the sensing sine at the output", 0.0, 5000.0),
    _P("sense_freq", 1000.0, "Hz", "frequency of the sensing sine", 0.0, 1e6),
    _P("sense_compensate", 1, "", "pre-compensate the injection for the amplifier's bandwidth",
       0, 1, integer=True, choices={0: "no", 1: "yes: the output line has the set amplitude and phase"}),
    _P("multisine_f1", 250.0, "Hz", "multisine component 1 frequency", 0.0, 1e6),
    _P("multisine_f2", 500.0, "Hz", "multisine component 2 frequency", 0.0, 1e6),
    _P("multisine_f3", 750.0, "Hz", "multisine component 3 frequency", 0.0, 1e6),
    _P("multisine_f4", 1000.0, "Hz", "multisine component 4 frequency", 0.0, 1e6),
    _P("multisine_a1", 25.0, "V", "multisine component 1 amplitude (0: unused)", 0.0, 5000.0),
    _P("multisine_a2", 25.0, "V", "multisine component 2 amplitude (0: unused)", 0.0, 5000.0),
    _P("multisine_a3", 25.0, "V", "multisine component 3 amplitude (0: unused)", 0.0, 5000.0),
    _P("multisine_a4", 25.0, "V", "multisine component 4 amplitude (0: unused)", 0.0, 5000.0),
    _P("v_max", 2500.0, "V", "output limit (breakdown safety, Sec. II.A)", 0.0, 10000.0),
    _P("bandwidth", 1200.0, "Hz", "small-signal -3 dB bandwidth, first-order pole (0: ideal)",
       0.0, 1e7),
    _P("slew_rate", 35e6, "V/s", "slew-rate limit (Trek 610E: > 35 V/us; 0: none)", 0.0, 1e12),
    _P("i_max", 2e-3, "A", "output-current limit (Trek 610E: 2 mA; 0: none)", 0.0, 1.0),
    _P("v_noise", 0.3, "V", "RMS noise of the voltage measurement", 0.0, 1000.0),
    _P("i_noise", 0.2e-6, "A", "RMS noise of the current measurement (0.1 % of 200 uA)", 0.0, 1e-3),
    _P("adc_bits", 16, "", "ADC resolution of both channels (0: ideal, saturation only)", 0, 32,
       integer=True),
    _P("v_range_min", -3000.0, "V", "lower end of the voltage measurement range", -1e5, 1e5),
    _P("v_range_max", 3000.0, "V", "upper end of the voltage measurement range", -1e5, 1e5),
    _P("i_range_min", -200e-6, "A", "lower end of the current measurement range", -1.0, 1.0),
    _P("i_range_max", 200e-6, "A", "upper end of the current measurement range", -1.0, 1.0),
    _P("aaf_tau", 0.0, "s", "time constant of the anti-alias low-pass on both channels (0: off)",
       0.0, 1.0),
    _P("i_lag_tau", 0.0, "s", "time constant of a low-pass on the current channel only (phase lag "
       "of i against v, atan(2 pi f tau); 0: off)", 0.0, 1e-3),
    _P("seed", 1, "", "seed of the measurement noise; same seed, same run", 0, 2**31 - 1,
       integer=True),
    _P("start_from_zero", 1, "", "state of the amplifier at the start time", 0, 1, integer=True,
       choices={0: "output settled at the command, measurements taken",
                1: "switched on at the start: output 0 V, no conversion yet (outputs 0)"}),
)
del _P

#: The paper's self-sensing runs (Sec. IV.B): amplifier parameters over the defaults
#: and a stop time [s] covering the whole waveform.
PAPER_RUNS = {
    "calibration": ({"waveform": 2, "sine_freq": 0.5}, 10.0),        # Fig. 11: 5 periods
    "square": ({"waveform": 3, "square_period": 2.0, "square_steps": 5, "square_tau": 0.05,
                "square_order": 2}, 10.0),                           # Fig. 12: one staircase
    "sweep_0_2Hz": ({"waveform": 4, "sweep_f0": 0.0, "sweep_f1": 2.0,
                     "sweep_duration": 20.0}, 20.0),                 # Fig. 13
    "sweep_0_10Hz": ({"waveform": 4, "sweep_f0": 0.0, "sweep_f1": 10.0,
                      "sweep_duration": 20.0}, 20.0),                # Fig. 14
}


class AmplifierCore(CoreBase):
    """Waveform generator, Trek 610E model and measurement chain (see the module docstring)."""

    PARAMETERS = PARAMETERS
    INPUTS = (
        Signal("v_ref", "V", "external actuation command, used when waveform = 0"),
        Signal("v_load", "V", "the plant's terminal voltage v_dea"),
        Signal("i_load", "A", "the plant's current i"),
    )
    OUTPUTS = (
        Signal("v_out", "V", "high voltage to the plant: actuation + injection, within [0, v_max]"),
        Signal("v_meas", "V", "measured voltage (noise, quantization), of v_load one step earlier"),
        Signal("i_meas", "A", "measured current, aligned in time with v_meas"),
        Signal("p_meas", "W", "measured electrical power v_meas * i_meas"),
        Signal("dv_out", "V/s", "time derivative of v_out at the same instant (exact: pole, "
               "injection and limits in closed form)"),
        Signal("v_cmd", "V", "command: actuation + (compensated) injection, before the amplifier"),
        Signal("v_act", "V", "actuation waveform alone"),
        Signal("clamped", "", "1 when v_out is clamped at 0 or v_max at this point, else 0"),
        Signal("limited", "", "1 when the slew-rate or current limit acts at this point, else 0"),
        Signal("over_range", "", "1 when either measurement is saturated at this point, else 0"),
    )

    def __init__(self, **params):
        p = resolve(self.PARAMETERS, params)
        if p["v_high"] < p["v_low"]:
            raise ParameterError(f"parameter v_high = {p['v_high']:g} V is below "
                                 f"v_low = {p['v_low']:g} V")
        for name in ("v_range", "i_range"):
            if not p[name + "_min"] < p[name + "_max"]:
                raise ParameterError(f"parameter {name}_max = {p[name + '_max']:g} must be above "
                                     f"{name}_min = {p[name + '_min']:g}")
        self.params = p
        self._act = waveforms.make_actuation(p["waveform"], p)
        self._chain = MeasurementChain(p["seed"], p["v_noise"], p["i_noise"], p["adc_bits"],
                                       p["v_range_min"], p["v_range_max"],
                                       p["i_range_min"], p["i_range_max"], p["aaf_tau"])
        self._measure = self._chain.measure
        self._tau = 1.0 / (2.0 * math.pi * p["bandwidth"]) if p["bandwidth"] > 0.0 else 0.0
        self._v_max = p["v_max"]
        self._i_max = p["i_max"]

        # Injection components (frequency, output amplitude, output phase), then the
        # command amplitude/phase that gives them at the output (compensation).
        mode = p["sense_mode"]
        if mode == 1:
            comps = [(p["sense_freq"], p["sense_amplitude"], 0.0)]
        elif mode == 2:
            fs = [p[f"multisine_f{k}"] for k in range(1, 5)]
            amps = [p[f"multisine_a{k}"] for k in range(1, 5)]
            phases = waveforms.schroeder_phases(4)
            comps = [(f, a, ph) for f, a, ph in zip(fs, amps, phases) if a > 0.0]
        else:
            comps = []
        self._components = comps
        cmd = []
        for f, a, ph in comps:
            c = self.compensation(f)
            cmd.append((f, a * abs(c), ph + cmath.phase(c)))
        self._inj_cmd = cmd
        self._sine = len(cmd) == 1
        if cmd:
            self._w1, self._a1, self._p1 = 2.0 * math.pi * cmd[0][0], cmd[0][1], cmd[0][2]
        else:
            self._w1 = self._a1 = self._p1 = 0.0
        self._ms = ([c[0] for c in cmd], [c[1] for c in cmd], [c[2] for c in cmd])
        # The injection's line at the output of the pole (P(t), module docstring): command
        # component times H(jw) = 1 / (1 + j w tau); with compensation the set components.
        out = []
        for f, a, ph in cmd:
            hw = 1.0 / (1.0 + 1j * 2.0 * math.pi * f * self._tau)
            out.append((f, a * abs(hw), ph + cmath.phase(hw)))
        self._inj_out = out
        self._mo = ([c[0] for c in out], [c[1] for c in out], [c[2] for c in out])
        if out:
            self._q1, self._r1 = out[0][1], out[0][2]
        else:
            self._q1 = self._r1 = 0.0
        self._lag = p["i_lag_tau"]
        self.messages = []
        self._h = None
        self.initialize(0.0)

    # ------------------------------------------------------------- documentation helpers
    def compensation(self, freq: float) -> complex:
        """Complex pre-scaling of an injected component at ``freq`` [Hz] (1 without it)."""
        if not self.params["sense_compensate"] or self._tau == 0.0:
            return 1.0 + 0.0j
        return 1.0 + 1j * 2.0 * math.pi * freq * self._tau

    def filter_response(self, freq: float, h: float) -> complex:
        """Exact steady-state gain of the sampled bandwidth model at ``freq`` for step ``h``:
        ``H_d(z) = (b0 + b1 / z) / (1 - a / z)`` at ``z = exp(j 2 pi freq h)``."""
        a, b0, b1 = self._coefficients(h)
        z = cmath.exp(1j * 2.0 * math.pi * freq * h)
        return (b0 + b1 / z) / (1.0 - a / z)

    def injection_response(self, freq: float | None = None, h: float = 50e-6) -> complex:
        """Complex gain from an injection component ``A sin(w t + p)`` as set by the
        parameters to its line in ``v_out`` (linear regime, no limit active): the line is
        ``A |G| sin(w t + p + arg G)``.  The pole is solved exactly for the continuous
        injection, so this is the continuous gain whatever ``h`` (kept for callers)."""
        if freq is None:
            freq = self.params["sense_freq"]
        return self.compensation(freq) / (1.0 + 1j * 2.0 * math.pi * freq * self._tau)

    def _line(self, t: float) -> tuple[float, float]:
        """The injection's line at the output of the pole, P(t), and its derivative."""
        p = dp = 0.0
        for f, a, ph in self._inj_out:
            w = 2.0 * math.pi * f
            p += a * math.sin(w * t + ph)
            dp += a * w * math.cos(w * t + ph)
        return p, dp

    def _act_slope(self, t: float, v_ref_slope: float = 0.0) -> float:
        """Derivative of the actuation (only needed without a pole, bandwidth 0)."""
        act = self._act
        if act is None:
            return v_ref_slope
        e = 1e-6
        return (act(t + e) - act(t - e)) / (2.0 * e)

    def _coefficients(self, h: float):
        tau = self._tau
        if tau == 0.0:
            return 0.0, 1.0, 0.0
        a = math.exp(-h / tau)
        r = tau / h * (1.0 - a)
        return a, 1.0 - r, r - a

    # ------------------------------------------------------------- contract
    def _command(self, t: float, v_ref: float) -> tuple[float, float]:
        act = v_ref if self._act is None else self._act(t)
        if self._sine:
            inj = self._a1 * math.sin(self._w1 * t + self._p1)
        elif self._inj_cmd:
            inj = waveforms.multisine(t, *self._ms)
        else:
            inj = 0.0
        return act, act + inj

    def initialize(self, t0: float = 0.0) -> None:
        """State and outputs at ``t0``; the inputs are taken at their start values.

        With ``start_from_zero`` = 1 (default) the amplifier is switched on at ``t0``
        with its output at 0 V (the DEA starts uncharged): from there the pole and the
        slew limit carry the output to the command, as on the bench.  No conversion has
        happened yet at ``t0``, so the measured outputs are 0 (and no noise is drawn).
        All connected outputs thus start at 0.0, which is also what fmpy's stock SSP
        master assumes.  With 0 the output starts settled at the command of ``t0`` and
        the inputs' start values are measured.
        """
        v_ref, v_load, i_load = (s.start for s in self.INPUTS)
        act, u = self._command(t0, v_ref)
        self._chain.reset(v_load, i_load)
        if self.params["start_from_zero"]:
            y = 0.0
            vm, im, ov, oi = 0.0, 0.0, False, False
        else:
            y = min(max(u, 0.0), self._v_max)
            vm, im, ov, oi = self._measure(v_load, i_load)
        self._y = y
        self._u = u
        self._act_prev = act
        self._pin, dpin = self._line(t0)
        if self.params["start_from_zero"]:
            # switched on at t0: the output is at rest at 0 V at that instant (its slope jumps
            # to (u - 0) / tau just after), so every connected output starts at 0.0
            dv = 0.0
        elif self._tau > 0.0:
            dv = (u - y) / self._tau
        else:
            dv = self._act_slope(t0) + dpin
        self._flags = 0
        self._t = float(t0)
        self._if = self._ip = im
        self._publish(act, u, y, vm, im, ov, oi, 0, t0)
        self.dv_out = dv

    def _publish(self, act, u, y, vm, im, ov, oi, lim, t):
        flags = lim
        if u < 0.0:
            flags |= CLAMP_LOW
        elif u > self._v_max and y == self._v_max:
            flags |= CLAMP_HIGH
        if ov:
            flags |= OVER_V
        if oi:
            flags |= OVER_I
        self.v_act = act
        self.v_cmd = u
        self.v_out = y
        self.v_meas = vm
        self.i_meas = im
        self.p_meas = vm * im
        self._set_flags(flags, t)

    def _set_flags(self, flags: int, t: float) -> None:
        """Outputs of the mask and one message per episode (a bit going from 0 to 1)."""
        started = flags & ~self._flags
        self._flags = flags
        self.clamped = 1.0 if flags & (CLAMP_LOW | CLAMP_HIGH) else 0.0
        self.limited = 1.0 if flags & (SLEW | CURRENT) else 0.0
        self.over_range = 1.0 if flags & (OVER_V | OVER_I) else 0.0
        if started:
            for bit, text in _EPISODE_TEXT.items():
                if started & bit:
                    self._log("warning", f"{text.format(**self.params)} from t = {t:.9g} s "
                                         f"(logged once until it ends)")

    def _refuse(self, t, h, v_ref, v_load, i_load):
        check_step(t, h, now=self._t, core="amplifier")
        for s, value in zip(self.INPUTS, (v_ref, v_load, i_load)):
            check_finite(s.name, value, t)

    def _new_step(self, h: float) -> None:
        self._h = h
        self._a, self._b0, self._b1 = self._coefficients(h)
        sr = self.params["slew_rate"]
        self._dv_max = sr * h if sr > 0.0 else math.inf
        self._chain.set_step(h)
        if self._lag > 0.0:
            # exact for a current linear between the samples (first-order hold), like the pole
            la = math.exp(-h / self._lag)
            lr = self._lag / h * (1.0 - la)
            self._lag_c = (la, 1.0 - lr, lr - la)
        nyquist = 0.5 / h
        for f, _, _ in self._components:
            if f >= nyquist:
                self._log("warning", f"injection at {f:g} Hz is at or above the Nyquist frequency "
                                     f"{nyquist:g} Hz of the step h = {h:g} s: it aliases")

    def step(self, t: float, h: float, v_ref: float, v_load: float, i_load: float) -> None:
        """Advance to ``t + h`` (see the module docstring for the signal path).

        Hot path (~2 us): locals, one call for the actuation and one for the
        measurement, the injection sine inline; everything rare (changed step size,
        refused inputs, episode messages) behind a single comparison.
        """
        # x - x == 0 is False exactly for NaN and +-inf: one test per input, and the
        # checks that name the culprit only run when something is wrong.  The time test
        # (the step starts where the last one ended, params.time_tolerance) is squared:
        # dt^2 <= a^2 + b^2 now^2 implies |dt| <= a + b |now|, so whatever passes here
        # passes the official check; a NaN t fails the comparison.
        tn = self._t
        dt = t - tn
        if not (h > 0.0 and h - h == 0.0 and dt * dt <= _TOL_H2 * h * h + _TOL_T2 * tn * tn
                and v_ref - v_ref == 0.0 and v_load - v_load == 0.0 and i_load - i_load == 0.0):
            self._refuse(t, h, v_ref, v_load, i_load)
        if h != self._h:
            self._new_step(h)
        t1 = t + h
        act = self._act
        act = v_ref if act is None else act(t1)
        if self._sine:
            ph = self._w1 * t1
            u = act + self._a1 * math.sin(ph + self._p1)
            pin = self._q1 * math.sin(ph + self._r1)
        elif self._inj_cmd:
            u = act + waveforms.multisine(t1, *self._ms)
            pin = waveforms.multisine(t1, *self._mo)
        else:
            u = act
            pin = 0.0
        y0 = self._y
        # exact pole: z = y - P follows the actuation (linear over the step); y = z + P
        d = self._a * (y0 - self._pin) + self._b1 * self._act_prev + self._b0 * act + pin - y0
        tau = self._tau
        lim = 0
        scale = 1.0
        dmax = self._dv_max
        if d > dmax:
            d = dmax
            lim = SLEW
        elif d < -dmax:
            d = -dmax
            lim = SLEW
        imax = self._i_max
        if imax > 0.0 and (i_load > imax and d > 0.0 or i_load < -imax and d < 0.0):
            scale = imax / abs(i_load)
            d *= scale
            lim |= CURRENT
        y = y0 + d
        flags = lim
        if y < 0.0:
            y = 0.0
            flags |= CLAMP_LOW
        elif y > self._v_max:
            y = self._v_max
            flags |= CLAMP_HIGH
        if flags & (CLAMP_LOW | CLAMP_HIGH):
            dv = 0.0
        elif lim & SLEW:
            dv = math.copysign(self.params["slew_rate"], d) * scale
        elif tau > 0.0:
            dv = (u - y) / tau * scale
        else:
            dv = (self._act_slope(t1, (v_ref - self._act_prev) / h) + self._line(t1)[1]) * scale
        vm, im, ov, oi = self._measure(v_load, i_load)
        if self._lag > 0.0:
            # current channel lags (i_lag_tau): low-pass of the measured current, exact pole
            la, lb0, lb1 = self._lag_c
            self._if = la * self._if + lb1 * self._ip + lb0 * im
            self._ip = im
            im = self._if
        if ov:
            flags |= OVER_V
        if oi:
            flags |= OVER_I
        self._y = y
        self._u = u
        self._t = t1
        self._act_prev = act
        self._pin = pin
        self.v_act = act
        self.v_cmd = u
        self.v_out = y
        self.dv_out = dv
        self.v_meas = vm
        self.i_meas = im
        self.p_meas = vm * im
        if flags != self._flags:
            self._set_flags(flags, t1)

    # ------------------------------------------------------------- state
    _OUT = ("v_out", "dv_out", "v_meas", "i_meas", "p_meas", "v_cmd", "v_act", "clamped",
            "limited", "over_range")

    def get_state(self) -> dict:
        """Everything that evolves: filter state, last command, episode flags, outputs,
        and the measurement chain with both noise generators (JSON-serialisable)."""
        s = {"t": self._t, "y": self._y, "u": self._u, "act": self._act_prev, "pin": self._pin, "i_f": self._if, "i_p": self._ip,
             "flags": self._flags, "chain": self._chain.get_state()}
        for name in self._OUT:
            s[name] = getattr(self, name)
        return s

    def set_state(self, state: dict) -> None:
        t = float(state["t"])
        self._chain.set_state(state["chain"])
        self._t = t
        self._y = float(state["y"])
        self._u = float(state["u"])
        self._act_prev = float(state["act"])
        self._pin = float(state["pin"])
        self._if = float(state["i_f"])
        self._ip = float(state["i_p"])
        self._flags = int(state["flags"])
        for name in self._OUT:
            setattr(self, name, float(state[name]))
