"""Tuning of the position loop: the linearised loop, its margins, the delay of
the self-sensed stroke and the estimator's feedthrough of the command at f_e / 2.

Small-signal loop at a stroke ``d`` (force domain, the controller's square law makes the
actuator a unit gain from force command to electrostatic force at the operating point)::

    plant      G(s) = 1 / (m s^2 + c s + k(d) + k_ve(d) s tau_v / (1 + s tau_v))
               k(d): static stiffness of the relaxed membrane, springs and electrostatic
               force at v_eq(d) (negative on the NBS branch, -32 N/m at 3.8 mm);
               k_ve(d) = 2 B d^2 / w^2, B = 2 V mu_v / w^2: the viscoelastic branch of the
               plant's defaults (the viscoelastic silicone: mu_v 10 kPa, tau_v 50 ms), stiff at the
               loop's frequencies and relaxed in steady state;
    actuator   amplifier pole (1.2 kHz) and the RC pole Rs C(d) of the DEA (v -> v_C);
    delays     actuation 3.5 steps (controller -> amplifier -> plant, the hold), and in the
               self-sensing loop the measured delay of d_hat behind d
               (:func:`measured_sensing_delay`, 0.85 ms with the connection to the controller:
               comb filter, RLS memory, the connections of the measurement chain);
    controller the discrete PID of :mod:`deasense.core.controller.pid` at z = exp(s h).

The self-sensing loop has a second, electrical path that this model does not carry: the
command itself moves the estimate.  A command component at f_a beside the 1 kHz injection
shows in ``d_hat`` at f_e - f_a (the RLS's model error mixes the two; the comb (29) passes
every frequency but the multiples of f_e), so at f_a = f_e / 2 = 500 Hz the product falls on
the command's own frequency and closes a loop v -> d_hat -> v that never goes through the
mechanics.  :func:`measured_feedthrough` measures its gain |d_hat / v| at 500 Hz (about
160 nm/V along the stroke, conjugate-linear: the phase follows the injection's, so a limit
cycle picks whichever phase closes it), :func:`feedthrough_margin` the margin
1 / (|C(f_e/2)| |dv/du| |d_hat/v|) the controller leaves it.  Below 1 the loop limit-cycles
at 500 Hz (the former gains: 0.38 at 2.6 mm, 101 V on the command, the rate limit acting 96 %
of the time); the shipped gains leave 1.38 at 2.6 mm, the worst stroke (1.84 at 3.8 mm,
2.64 at 5.0 mm).  The commands::

    python studies/control_design.py       # margins of the shipped tuning
    python studies/control_design.py --decompose [--former]
                                        # the self-sensing loop's error beside the loops that
                                        # isolate delay, sensing error and noise (decompose)
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..core.controller import PositionControllerCore
from ..core.params import resolve
from ..core.plant import plant as plant_core
from ..cosim import project as projects
from ..cosim.experiments import NOISE_FREE
from .controller_map import equilibrium_voltage

H = 50e-6
AMPLIFIER_BANDWIDTH = 1200.0    # Hz, the amplifier's default pole
ACTUATION_DELAY = 3.5 * H       # controller step + amplifier + plant connection + half a hold
STROKES = (2.6e-3, 3.2e-3, 3.8e-3, 4.4e-3, 5.0e-3)
FEEDTHROUGH_FREQ = 500.0        # Hz, half the 1 kHz sensing frequency
#: the former gains, tuned for the elastic membrane, before the viscoelastic one (they limit-cycle at 500 Hz in the
#: self-sensing loop, see the module docstring); the core's defaults and the SSPs are shipped_gains()
FORMER_GAINS = {"Kp": 120.0, "T_i": 0.05, "Kd": 0.6, "T_f": 2e-3}


def shipped_gains() -> dict:
    """The controller parameters bound by ssp/src/experiments/ClosedLoop.ssv (the gains of both
    closed-loop systems), as core parameter names."""
    from ..cosim.ssp import read_ssv
    values = read_ssv(projects.current().source("experiments/ClosedLoop.ssv"))
    return {k.split(".", 1)[1]: v for k, v in values.items()
            if k.startswith("controller.") and k.split(".", 1)[1] in ("Kp", "T_i", "Kd", "T_f")}


def linearised_plant(d: float) -> dict:
    """Mass, damping, static and viscoelastic stiffness, RC time constant at stroke d."""
    p = resolve(plant_core.PARAMETERS, {})
    k = plant_core.derived_constants(p)
    v = equilibrium_voltage(d, p, k)
    e = 1e-7
    k_static = -(plant_core.static_net_force(p, d + e, v, k)
                 - plant_core.static_net_force(p, d - e, v, k)) / (2 * e)
    w = k["w"]
    b_ve = 2.0 * k["vol"] * p["mu_v"] / w ** 2
    c_d = k["c0"] * (1.0 + d * d / w ** 2)
    from ..core.plant import electrodes
    rs = electrodes.series_resistance(d, 0.0, p["R_a"], p["R_e0"], w, p["beta_h"], p["beta_r"])
    return {"m": p["mass"], "c": p["damping"], "k": k_static, "k_ve": 2.0 * b_ve * d * d / w ** 2,
            "tau_v": p["tau_v"], "tau_e": rs * c_d, "v_eq": v}


def loop_gain(f, d: float, delay: float, params: dict | None = None):
    """L(j 2 pi f) of the loop broken at the measurement, for the controller's parameters."""
    lp = linearised_plant(d)
    s = 2j * np.pi * np.asarray(f, dtype=float)
    ctrl = controller_gain(f, params)
    plant = 1.0 / (lp["m"] * s * s + lp["c"] * s + lp["k"]
                   + lp["k_ve"] * s * lp["tau_v"] / (1.0 + s * lp["tau_v"]))
    act = 1.0 / ((1.0 + s / (2 * np.pi * AMPLIFIER_BANDWIDTH)) * (1.0 + s * lp["tau_e"]))
    return ctrl * plant * act * np.exp(-s * (ACTUATION_DELAY + delay))


def controller_gain(f, params: dict | None = None):
    """C(j 2 pi f) [N/m] of the discrete PID (force per metre of measured stroke)."""
    cp = resolve(PositionControllerCore.PARAMETERS, params or {})
    zi = np.exp(-2j * np.pi * np.asarray(f, dtype=float) * H)
    ki_h = H * cp["Kp"] / cp["T_i"] if cp["T_i"] > 0 else 0.0
    return (cp["Kp"] + ki_h * zi / (1.0 - zi)
            + cp["Kd"] * (1.0 - zi) / (cp["T_f"] + H - cp["T_f"] * zi))


def command_per_force(d: float) -> float:
    """dv/du [V/N] of the controller's square law v^2 = v_ff^2 + u / b at the reference d."""
    from ..core.controller import feedforward
    return 1.0 / (2.0 * feedforward.actuator_gain(d) * feedforward.equilibrium_voltage(d))


def measured_feedthrough(d: float, freq: float = FEEDTHROUGH_FREQ, ssp_path=None) -> float:
    """|d_hat / v_ref| [m/V] at ``freq``: how much the command moves the self-sensed stroke by
    the electrical path alone.  Measured on the in-process cores in the sensor loop (closed on
    plant.d, so the estimator only observes), noise off, holding ``d`` with a 10 um sine
    reference at ``freq`` on top; at 500 Hz the membrane moves < 0.5 nm/V, so the line in
    d_hat is the feedthrough."""
    from ..cosim.system import run_system
    path = ssp_path or projects.current().ssp("ClosedLoopSensor")
    r = run_system(path, stop_time=0.5, parameters={
        **NOISE_FREE, "controller.ref_mode": 3,
        "controller.d_start": d, "controller.d_end": d + 10e-6, "controller.t_start": 0.3,
        "controller.sine_freq": freq})
    m = r.time > 0.3
    t = r.time[m]

    def line(x):
        x = np.asarray(x)[m]
        return np.sum((x - x.mean()) * np.exp(-2j * np.pi * freq * t))
    return float(abs(line(r["estimator.d_hat"]) / line(r["controller.v_ref"])))


def feedthrough_margin(d: float, feedthrough: float, params: dict | None = None,
                       freq: float = FEEDTHROUGH_FREQ) -> float:
    """1 / |C(j 2 pi freq) dv/du d_hat/v|: the gain margin of the electrical loop
    command -> estimate -> command (below 1: a limit cycle at ``freq``)."""
    return 1.0 / (abs(controller_gain(freq, params)) * command_per_force(d) * feedthrough)


def margins(d: float, delay: float, params: dict | None = None) -> dict:
    """Crossover frequency [Hz], phase margin [deg], gain margin [dB] (at the first -180 deg
    crossing above the crossover) and the damping ratio a second-order loop with this phase
    margin would have."""
    f = np.logspace(0, np.log10(0.5 / H), 40000)
    L = loop_gain(f, d, delay, params)
    mag = np.abs(L)
    above = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    i = above[-1]
    phase = np.unwrap(np.angle(L))
    pm = math.degrees(phase[i]) + 180.0
    pm = (pm + 180.0) % 360.0 - 180.0
    minus180 = phase[i] - math.radians(pm)                   # -180 deg on the branch at f_c
    cross = np.flatnonzero(phase[i:] <= minus180)
    gm = -20.0 * math.log10(mag[i + cross[0]]) if cross.size else math.inf
    return {"fc": float(f[i]), "pm": pm, "gm": gm, "zeta": damping_of_phase_margin(pm)}


def damping_of_phase_margin(pm_deg: float) -> float:
    """zeta of the standard second-order loop with phase margin pm (inverse of
    pm = atan(2 zeta / sqrt(sqrt(1 + 4 zeta^4) - 2 zeta^2)))."""
    lo, hi = 1e-4, 2.0
    for _ in range(100):
        z = 0.5 * (lo + hi)
        pm = math.degrees(math.atan(2 * z / math.sqrt(math.sqrt(1 + 4 * z ** 4) - 2 * z * z)))
        lo, hi = (z, hi) if pm < pm_deg else (lo, z)
    return 0.5 * (lo + hi)


def measured_sensing_delay(freq: float = 20.0, ssp_path=None) -> tuple[float, float]:
    """Delay [s] and gain of d_hat behind d at ``freq``, measured on the in-process cores: the
    0.5 Hz validation system driven by a 1.1-1.5 kV sine at ``freq`` (the membrane moves
    ~60 um on the lower branch), noise off, ten periods after 0.3 s."""
    from pathlib import Path

    from ..cosim.system import run_system
    path = ssp_path or Path(__file__).resolve().parents[3] / "ssp" / "Sine0p5Hz.ssp"
    stop = round((0.3 + 10.0 / freq) / H) * H
    r = run_system(path, stop_time=stop, parameters={
        "amplifier.sine_freq": freq, "amplifier.v_low": 1100.0, "amplifier.v_high": 1500.0,
        **NOISE_FREE})
    m = r.time >= stop - 10.0 / freq
    t = r.time[m]

    def line(x):
        x = x[m]
        return np.sum((x - x.mean()) * np.exp(-2j * np.pi * freq * t))
    g = line(r["estimator.d_hat"]) / line(r["plant.d"])
    # the controller receives d_hat one connection later than it is recorded
    return float(-np.angle(g) / (2 * np.pi * freq)) + H, float(abs(g))


def virtual_sensor_run(parameters: dict | None = None, delay_steps: int = 1, sensing_error=None,
                       stop_time: float = 2.6, ssp_path=None):
    """The sensor loop (ssp/ClosedLoopSensor.ssp, in-process cores) with a virtual sensor in
    place of the connection plant.d -> controller.d_meas: the controller receives
    ``d(t - delay_steps h) + sensing_error[k]``.  ``delay_steps`` = 1 is the SSP's own
    connection (the sensor loop exactly); ``sensing_error`` (one value per communication
    point) injects an exogenous sensing error, e.g. ``d_hat - d`` recorded in a run where the
    estimator only observed, so the estimator's delay and noise act without the loop acting
    back on the estimator.  Returns ``(time, d_ref, d)`` as arrays."""
    import os

    from ..cosim import ssp as sspfile
    from ..cosim.recording import experiment_of, merge_parameters
    from ..cosim.system import core_classes
    path = ssp_path or projects.current().ssp("ClosedLoopSensor")
    structure = sspfile.read_ssp(os.fspath(path))
    t0, h, n = experiment_of(structure, None, stop_time, None)
    values = merge_parameters(structure, None, parameters or {})
    classes = core_classes()
    cores = {}
    for name, comp in structure.components.items():
        core = classes[os.path.splitext(os.path.basename(comp.source))[0]](**values[name])
        core.initialize(t0)
        cores[name] = core
    inputs = {name: {s.name: s.start for s in c.INPUTS} for name, c in cores.items()}
    links = [(inputs[b], bc, cores[a], ac) for a, ac, b, bc in structure.connections
             if (b, bc) != ("controller", "d_meas")]
    for ins, bc, core, ac in links:
        ins[bc] = getattr(core, ac)
    plant, ctrl = cores["plant"], cores["controller"]
    history = [plant.d] * max(int(delay_steps), 1)
    inputs["controller"]["d_meas"] = plant.d
    order = [(cores[name].step, inputs[name]) for name in cores]
    out = np.empty((n + 1, 2))
    out[0] = ctrl.d_ref, plant.d
    for k in range(n):
        t = t0 + k * h
        for step, ins in order:
            step(t, h, *ins.values())
        for ins, bc, core, ac in links:
            ins[bc] = getattr(core, ac)
        history.append(plant.d)
        del history[0]
        e = 0.0 if sensing_error is None else float(sensing_error[k + 1])
        inputs["controller"]["d_meas"] = history[0] + e
        out[k + 1] = ctrl.d_ref, plant.d
    return t0 + h * np.arange(n + 1), out[:, 0], out[:, 1]


def decompose(parameters: dict | None = None, stop_time: float = 2.6, ssp_dir=None) -> dict:
    """The self-sensing loop's tracking error (RMS of d_ref - d after 0.5 s [m]) beside the
    loops that isolate each cause: ``sensor`` (the sensor loop), ``delay`` (the sensor loop
    on d 0.8 ms late: 16 steps), ``exogenous`` (the sensor loop on d plus the d_hat - d the
    estimator makes while only observing the sensor loop: its delay, noise and calibration
    residual, with no action of the loop back on the estimate), ``self_sensing`` (the real
    loop), each with the noise and without (``_quiet``); and the sensing errors
    ``sensing_observing`` / ``sensing_in_loop`` (RMS of d_hat - d) of the sensor and the
    self-sensing loop.  ``parameters``: ``component.variable`` overrides of both systems."""
    from ..cosim.system import run_system
    from .tracking import TRACKING_FROM, tracking_figures
    ssp_dir = ssp_dir or projects.current().ssp_dir
    out = {}
    for suffix, extra in (("", {}), ("_quiet", {**NOISE_FREE})):
        p = dict(parameters or {}, **extra)
        sensor = run_system(ssp_dir / "ClosedLoopSensor.ssp", stop_time=stop_time, parameters=p)
        own = run_system(ssp_dir / "ClosedLoop.ssp", stop_time=stop_time, parameters=p)
        fs, fo = tracking_figures(sensor), tracking_figures(own)
        out["sensor" + suffix], out["self_sensing" + suffix] = fs.rms, fo.rms
        out["sensing_observing" + suffix], out["sensing_in_loop" + suffix] = \
            fs.sensing_rms, fo.sensing_rms
        error = np.asarray(sensor["estimator.d_hat"]) - np.asarray(sensor["plant.d"])
        for key, kwargs in (("delay", {"delay_steps": 16}),
                            ("exogenous", {"sensing_error": error})):
            t, ref, d = virtual_sensor_run(p, stop_time=stop_time,
                                           ssp_path=ssp_dir / "ClosedLoopSensor.ssp", **kwargs)
            m = t >= t[0] + TRACKING_FROM
            out[key + suffix] = float(np.sqrt(np.mean((ref - d)[m] ** 2)))
    return out


def report(delay: float | None = None, params: dict | None = None,
           feedthrough: dict | None = None) -> str:
    """Text report of the loop design at the shipped gains (``params``, default
    :func:`shipped_gains`): crossover, phase and gain margins of the self-sensing and the sensor
    loop, and the feedthrough margin at 500 Hz beside the former gains'.  ``delay`` [s]
    defaults to the measured d_hat - d delay, ``feedthrough`` ({d: m/V}) to the measured one
    at 2.6, 3.8 and 5.0 mm."""
    if delay is None:
        delay, _ = measured_sensing_delay()
    params = shipped_gains() if params is None else params
    if feedthrough is None:
        feedthrough = {d: measured_feedthrough(d) for d in (2.6e-3, 3.8e-3, 5.0e-3)}
    cp = resolve(PositionControllerCore.PARAMETERS, params)
    lines = [f"tuning: Kp {cp['Kp']:g} N/m, T_i {cp['T_i']:g} s, Kd {cp['Kd']:g} N.s/m, "
             f"T_f {cp['T_f'] * 1e3:g} ms; self-sensing delay {delay * 1e3:.2f} ms",
             "| d [mm] | k [N/m] | k_ve [N/m] | loop | f_c [Hz] | PM [deg] | GM [dB] | zeta |",
             "|---|---|---|---|---|---|---|---|"]
    for d in STROKES:
        lp = linearised_plant(d)
        for name, dl in (("self-sensing", delay), ("sensor", H)):
            mg = margins(d, dl, params)
            lines.append(f"| {d * 1e3:.1f} | {lp['k']:.1f} | {lp['k_ve']:.1f} | {name} | "
                         f"{mg['fc']:.1f} | {mg['pm']:.1f} | {mg['gm']:.1f} | {mg['zeta']:.2f} |")
    lines += ["", f"feedthrough of the command into d_hat at {FEEDTHROUGH_FREQ:g} Hz "
              f"(|C| {abs(controller_gain(FEEDTHROUGH_FREQ, params)):.0f} N/m, former gains "
              f"{abs(controller_gain(FEEDTHROUGH_FREQ, FORMER_GAINS)):.0f} N/m)",
              "| d [mm] | d_hat/v [nm/V] | dv/du [V/N] | margin | former gains' margin |",
              "|---|---|---|---|---|"]
    for d, g in sorted(feedthrough.items()):
        lines.append(f"| {d * 1e3:.1f} | {g * 1e9:.0f} | {command_per_force(d):.0f} | "
                     f"{feedthrough_margin(d, g, params):.2f} | "
                     f"{feedthrough_margin(d, g, FORMER_GAINS):.2f} |")
    return "\n".join(lines)

