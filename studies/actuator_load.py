#!/usr/bin/env python3
"""Study: the self-sensing actuator under a mechanical load (docs/studies/actuator_load.md).

The paper never measured self-sensing under load.  This script puts the SelfSensingActuator
(the amplifier, plant and estimator of Table IV's validation runs, with the shipped
calibration) against the SpringLoad of ssp/ActuatorWithLoad.ssp at its 1 ms communication
step and measures how the stroke and the self-sensing error d_hat - d change with the load:

1. statics (the plant's force balance, no co-simulation): the stiffness a load sees,
   K = -dF_net/dd of membrane + bias springs + electrostatic force at a constant voltage,
   relaxed (static) and with the film's viscoelastic branch frozen (above ~3 Hz); and the
   quasi-static stroke-voltage loops with centring springs of growing stiffness;
2. a stiffer load across the bistable region: the 0.5 Hz validation sine (300 V - 2.3 kV)
   against centring springs k = 0 ... 160 N/m relaxed at the NBS's flat point (3.8 mm);
3. a load step: at a constant 2.2 kV (upper well) a push-back step of half and of 1.2 times
   the largest force the upper well holds, from 2 s on.

The co-simulations run ssp/ActuatorWithLoad.ssp on the cores master (run_system: the
actuator and load cores without FMI, bit for bit the FMUs' numbers; tests/cosim/
test_actuator_load.py).  Writes docs/figures/actuator_load.png and prints the tables of the
write-up; ``--json FILE`` also saves the numbers.

    python studies/actuator_load.py [--json out.json] [--figure docs/figures/actuator_load.png]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from deasense.analysis.accuracy import self_sensing_error  # noqa: E402
from deasense.core.plant.plant import (PARAMETERS as PLANT, derived_constants,  # noqa: E402
                                       static_net_force)
from deasense.cosim.system import run_system  # noqa: E402

SSP = ROOT / "ssp" / "ActuatorWithLoad.ssp"
FIGURE = ROOT / "docs" / "figures" / "actuator_load.png"
#: stroke at which the centring springs are relaxed: the NBS's flat (unstable) point
D_CENTRE = 3.804e-3
STIFFNESS = (0.0, 20.0, 40.0, 80.0, 160.0)   # N/m, the spring sweep
SINE_STOP, SINE_FROM = 10.0, 2.0              # s: run, start of the evaluated span
STEP_V, STEP_AT, STEP_STOP = 2200.0, 2.0, 5.0  # V, s, s: the load step
SENSE_AMPLITUDE = 100.0                       # V: the injection, its mean square adds to v^2
CALIBRATED = (2.32e-3, 5.59e-3)               # m: the stroke range of the calibration run


def plant_defaults() -> dict:
    return {p.name: p.default for p in PLANT}


def stiffness(p, d, v, frozen=False) -> float:
    """K = -dF_net/dd [N/m] at stroke d under the DC voltage v (central difference of the
    static force balance, relaxed film); ``frozen``: plus the viscoelastic branch held at its
    state (the unrelaxed film, for motions faster than tau_v), B d (e - e_v) with e_v fixed:
    dF/dd = B (e - e_v) + 2 B d^2 / w^2 = 2 B d^2 / w^2 at e = e_v."""
    step = 1e-7
    k = -(static_net_force(p, d + step, v) - static_net_force(p, d - step, v)) / (2 * step)
    if frozen:
        c = derived_constants(p)
        w = c["w"]
        b = 2.0 * c["vol"] * p["mu_v"] / (w * w)
        k += 2.0 * b * d * d / (w * w)
    return k


def equilibria(p, v, k_load, d_0, grid):
    """Stable strokes of membrane + springs + a centring spring (roots with falling force)."""
    f = np.array([static_net_force(p, d, v) - k_load * (d - d_0) for d in grid])
    roots = []
    for j in range(len(grid) - 1):
        if f[j] > 0 >= f[j + 1]:
            lo, hi = grid[j], grid[j + 1]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if static_net_force(p, mid, v) - k_load * (mid - d_0) > 0 else (lo, mid)
            roots.append(0.5 * (lo + hi))
    return roots


def quasi_static_loop(p, k_load, voltages):
    """Stroke along a voltage sweep up and down, following the branch (jumps at the folds)."""
    grid = np.linspace(0.2e-3, 8e-3, 800)
    up, down, d = [], [], None
    for v in voltages:
        roots = equilibria(p, v, k_load, D_CENTRE, grid)
        d = roots[0] if d is None else min(roots, key=lambda r: abs(r - d) if r >= d - 1e-4 else 1.0)
        up.append(d)
    for v in voltages[::-1]:
        roots = equilibria(p, v, k_load, D_CENTRE, grid)
        d = min(roots, key=lambda r: abs(r - d) if r <= d + 1e-4 else 1.0)
        down.append(d)
    return np.array(up), np.array(down[::-1])


def statics():
    p = plant_defaults()
    v_eff = lambda v: math.sqrt(v * v + SENSE_AMPLITUDE ** 2 / 2.0)  # noqa: E731
    d = np.linspace(1.0e-3, 7.0e-3, 121)
    curves = {v: ([stiffness(p, x, v_eff(v)) for x in d], [stiffness(p, x, v_eff(v), True) for x in d])
              for v in (300.0, 1200.0, 2300.0)}
    rest = {}
    for v in (300.0, 2300.0):
        roots = equilibria(p, v_eff(v), 0.0, D_CENTRE, np.linspace(0.2e-3, 8e-3, 800))
        rest[v] = [(r, stiffness(p, r, v_eff(v)), stiffness(p, r, v_eff(v), True)) for r in roots]
    k_min = min(min(s) for s, _ in curves.values())
    voltages = np.linspace(300.0, 2300.0, 201)
    loops = {k: quasi_static_loop(p, k, [v_eff(v) for v in voltages]) for k in STIFFNESS}
    loop_figures = {}
    for k, (up, down) in loops.items():
        gap = np.abs(up - down)
        hyst = voltages[gap > 1e-4]
        loop_figures[k] = {"stroke_mm": float((max(up.max(), down.max()) - min(up.min(), down.min())) * 1e3),
                           "hysteresis_V": (float(hyst.min()), float(hyst.max())) if hyst.size else None,
                           "max_gap_mm": float(gap.max() * 1e3)}
    return {"d": d, "curves": curves, "rest": rest, "k_min": k_min, "voltages": voltages,
            "loops": loops, "loop_figures": loop_figures}


def upper_well_holding_force(p, v):
    """The largest push-back force [N] the upper well holds at DC voltage v: the local maximum
    of F_net on the upper branch (beyond it the membrane snaps down)."""
    d = np.linspace(3.9e-3, 5.8e-3, 400)
    return float(max(static_net_force(p, x, v) for x in d))


def run(parameters, stop):
    return run_system(SSP, stop_time=stop, parameters=parameters)


def figures_of(res, t_from, t_to=None):
    t = res.time
    keep = (t >= t_from) & (t <= (t_to if t_to is not None else t[-1]))
    d, dh = res["actuator.d"][keep], res["actuator.d_hat"][keep]
    err = dh - d
    pct, stroke, _ = self_sensing_error(t[keep], d, dh, settle_time=0.0)
    return {"stroke_mm": float(stroke * 1e3), "d_min_mm": float(d.min() * 1e3),
            "d_max_mm": float(d.max() * 1e3), "mean_um": float(err.mean() * 1e6),
            "rms_um": float(np.sqrt(np.mean(err ** 2)) * 1e6),
            "peak_um": float(err[np.argmax(np.abs(err))] * 1e6),
            "rms_pct": float(np.sqrt(np.mean(pct ** 2))),
            "F_min_mN": float(res["load.F"][keep].min() * 1e3),
            "F_max_mN": float(res["load.F"][keep].max() * 1e3)}


def stiffness_sweep():
    out, traces = {}, {}
    for k in STIFFNESS:
        res = run({"load.stiffness": k, "load.d_0": D_CENTRE, "load.step_force": 0.0}, SINE_STOP)
        out[k] = figures_of(res, SINE_FROM)
        traces[k] = res
    return out, traces


def load_step():
    p = plant_defaults()
    v_eff = math.sqrt(STEP_V ** 2 + SENSE_AMPLITUDE ** 2 / 2.0)
    hold = upper_well_holding_force(p, v_eff)
    out, traces = {"holding_mN": hold * 1e3}, {}
    for frac in (0.5, 1.2):
        f = frac * hold
        res = run({"actuator.amplifier.waveform": 1, "actuator.amplifier.v_const": STEP_V,
                   "load.stiffness": 0.0, "load.preload": 0.0, "load.step_time": STEP_AT,
                   "load.step_force": f}, STEP_STOP)
        before = figures_of(res, 1.0, STEP_AT)
        after = figures_of(res, STEP_AT + 1.5, STEP_STOP)
        transient = figures_of(res, STEP_AT, STEP_AT + 0.5)
        out[frac] = {"force_mN": f * 1e3, "before": before, "after": after,
                     "transient": transient}
        traces[frac] = res
    return out, traces


def coupling():
    """The shipped system (k = 20 N/m, a 10 mN load step at 6 s) on the runner with the FMUs at
    its 1 ms step, against the same system coupled every 50 us (the inner step: no coupling
    delay beyond the plant's own), with and without the load's prediction."""
    from deasense.cosim.runner import run_ssp
    shipped = run_ssp(SSP, stop_time=SINE_STOP)
    out = {"before": figures_of(shipped, SINE_FROM, 6.0), "after": figures_of(shipped, 7.0)}
    for predict in (1, 0):
        coarse = run({"load.predict": predict}, SINE_STOP)
        fine = run_system(SSP, stop_time=SINE_STOP, step_size=50e-6, output_interval=1e-3,
                          parameters={"load.predict": predict})
        keep = coarse.time >= SINE_FROM
        diff = np.abs(coarse["actuator.d"] - fine["actuator.d"])[keep]
        out[f"predict{predict}"] = {"max_um": float(diff.max() * 1e6),
                                    "rms_um": float(np.sqrt(np.mean(diff ** 2)) * 1e6)}
    return out


def figure(st, sweep_traces, step_traces, steps, path):
    from matplotlib.figure import Figure
    fig = Figure(figsize=(12, 8.5))
    ax = fig.subplots(2, 2)
    a = ax[0, 0]
    for v, (relaxed, frozen) in st["curves"].items():
        line, = a.plot(st["d"] * 1e3, relaxed, label=f"{v:.0f} V, relaxed")
        a.plot(st["d"] * 1e3, frozen, ls="--", color=line.get_color(), lw=0.9,
               label=f"{v:.0f} V, film unrelaxed (> 3 Hz)")
    a.axhline(0.0, color="k", lw=0.6)
    a.axvspan(*(x * 1e3 for x in CALIBRATED), color="0.92", zorder=0, label="calibrated stroke range")
    a.set(xlabel="stroke d [mm]", ylabel="stiffness K = -dF/dd [N/m]",
          title="(a) the stiffness a load sees (membrane + bias springs)")
    a.legend(fontsize=7)
    a = ax[0, 1]
    for k, (up, down) in st["loops"].items():
        line, = a.plot(st["voltages"] / 1e3, up * 1e3, label=f"k = {k:g} N/m")
        a.plot(st["voltages"] / 1e3, down * 1e3, color=line.get_color(), ls="--", lw=0.9)
    a.set(xlabel="DC voltage [kV]", ylabel="static stroke d [mm]",
          title="(b) quasi-static loops with centring springs (up solid, down dashed)")
    a.legend(fontsize=7)
    a = ax[1, 0]
    for k, res in sweep_traces.items():
        t = res.time
        keep = t >= SINE_FROM
        line, = a.plot(t[keep], res["actuator.d"][keep] * 1e3, lw=1.6, label=f"k = {k:g} N/m: d")
        a.plot(t[keep], res["actuator.d_hat"][keep] * 1e3, lw=0.6, color="k", alpha=0.6)
    a.set(xlabel="time [s]", ylabel="stroke [mm]",
          title="(c) 0.5 Hz validation sine against centring springs (black: d_hat)")
    a.legend(fontsize=7, ncol=2)
    a = ax[1, 1]
    for frac, res in step_traces.items():
        t = res.time
        line, = a.plot(t, res["actuator.d"] * 1e3, lw=1.6,
                       label=f"load step {steps[frac]['force_mN']:.0f} mN ({frac:g} x holding): d")
        a.plot(t, res["actuator.d_hat"] * 1e3, lw=0.7, color=line.get_color(), ls="--",
               label="d_hat")
    a.axvline(STEP_AT, color="k", lw=0.6)
    a.axhspan(*(x * 1e3 for x in CALIBRATED), color="0.92", zorder=0)
    a.set_xlim(0.5, STEP_STOP)  # after the estimator's start-up (its first 50 ms)
    a.set_ylim(1.5, 6.0)
    a.set(xlabel="time [s]", ylabel="stroke [mm]",
          title=f"(d) load step at {STEP_V / 1e3:g} kV (grey: calibrated range)")
    a.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)  # whole or not at all
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--figure", default=str(FIGURE), help="output PNG")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args(argv)
    if not SSP.exists():
        print(f"{SSP}: missing; run `python build_fmus.py` first", file=sys.stderr)
        return 1
    st = statics()
    print("1. stiffness a load sees (relaxed / film unrelaxed), at the unloaded equilibria:")
    for v, roots in st["rest"].items():
        for d, k, kf in roots:
            print(f"   {v:6.0f} V: d = {d * 1e3:.2f} mm, K = {k:+.1f} / {kf:+.1f} N/m")
    print(f"   most negative K over 1-7 mm, 300 V - 2.3 kV: {st['k_min']:+.1f} N/m")
    print("   quasi-static loops, 300 V - 2.3 kV, centring spring at 3.80 mm:")
    for k, f in st["loop_figures"].items():
        h = f["hysteresis_V"]
        hs = f"{h[0]:.0f}-{h[1]:.0f} V, jump up to {f['max_gap_mm']:.2f} mm" if h else "none"
        print(f"   k = {k:5.0f} N/m: stroke {f['stroke_mm']:.2f} mm, bistable band {hs}")
    sweep, traces = stiffness_sweep()
    print(f"2. 0.5 Hz sine, {SINE_FROM:g}-{SINE_STOP:g} s (d_hat - d):")
    print("   k [N/m]  stroke [mm]  range [mm]   load [mN]      mean/RMS/peak [um]   RMS [% stroke]")
    for k, f in sweep.items():
        print(f"   {k:7.0f}  {f['stroke_mm']:11.2f}  {f['d_min_mm']:.2f}-{f['d_max_mm']:.2f}  "
              f"{f['F_min_mN']:6.1f}..{f['F_max_mN']:5.1f}   {f['mean_um']:+6.1f} / {f['rms_um']:5.1f} / "
              f"{f['peak_um']:+6.1f}   {f['rms_pct']:6.2f}")
    steps, step_traces = load_step()
    print(f"3. load step at {STEP_V:g} V from {STEP_AT:g} s; the upper well holds "
          f"{steps['holding_mN']:.1f} mN:")
    for frac in (0.5, 1.2):
        s = steps[frac]
        b, a, tr = s["before"], s["after"], s["transient"]
        print(f"   {s['force_mN']:5.1f} mN ({frac:g} x): d {b['d_max_mm']:.2f} -> {a['d_min_mm']:.2f}.."
              f"{a['d_max_mm']:.2f} mm; error before {b['mean_um']:+.1f} um (RMS {b['rms_um']:.1f}), "
              f"first 0.5 s peak {tr['peak_um']:+.1f} um, settled {a['mean_um']:+.1f} um "
              f"(RMS {a['rms_um']:.1f})")
    cp = coupling()
    b, a = cp["before"], cp["after"]
    print(f"4. the shipped ssp/ActuatorWithLoad.ssp (runner, FMUs, 1 ms): stroke {b['d_min_mm']:.2f}-"
          f"{b['d_max_mm']:.2f} mm before the 10 mN step, {a['d_min_mm']:.2f}-{a['d_max_mm']:.2f} mm "
          f"after; error RMS {b['rms_um']:.1f} / {a['rms_um']:.1f} um, peak {b['peak_um']:+.1f} / "
          f"{a['peak_um']:+.1f} um")
    for predict in (1, 0):
        c = cp[f"predict{predict}"]
        print(f"   1 ms against 50 us coupling, load.predict = {predict}: |d difference| max "
              f"{c['max_um']:.2f} um, RMS {c['rms_um']:.2f} um")
    print(f"wrote {figure(st, traces, step_traces, steps, Path(args.figure))}")
    if args.json:
        data = {"statics": {"rest": {str(v): r for v, r in st["rest"].items()},
                            "k_min": st["k_min"], "loops": {str(k): f for k, f in st["loop_figures"].items()}},
                "stiffness_sweep": {str(k): f for k, f in sweep.items()},
                "load_step": {str(k): v for k, v in steps.items()}, "coupling": cp}
        Path(args.json).write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
