"""Microseconds per sample of the estimator core step: model 2, prefilter, comb (the defaults).

Run: ``python benchmarks/bench_estimator.py [n_samples] [--against REV] [--options] [--short]``.
Prints the core next to the bare loop of benchmarks/common.py, measured in the
same process and interleaved (best of 7 each, in this process's CPU time), and checks the
1.5 us target.
The inputs are precomputed lists so the figure is the estimator's own cost
plus the unavoidable per-sample call from a Python loop (the FMU adapter pays
that call too).

The best configuration (src/deasense/data/ssp/best.ssv, the estimator parameters of
ssp/Best.ssv) is measured beside the paper's in the same process, interleaved, and the ratio
best / paper is printed with its 3 us budget.  The mechanisms added for the non-ideal devices
and the stroke observer, the channel matching (``v_match_tau`` 5 us, on the best
configuration: the lag device's best), the stroke observer (on the best configuration), the
viscoelastic-aware map and the drift tracker (on the paper device's best,
``ssp/PaperDeviceBest.ssv``), are measured against the same configurations without them,
their sum against the 3 us they may cost together.  ``--options``
also measures each of the options those configurations are made of alone on top of the
paper's configuration.

``--against REV`` also measures the estimator core of git revision REV (e.g. ``main``,
extracted with ``git archive`` into a temporary folder and imported beside this one) on
every configuration measured, interleaved, and prints the ratio this / REV per
configuration: the cost of a change (the time check and the excitation monitor cost
1.17-1.22x, +0.15-0.19 us on a loaded 2-core machine: 0.86 -> 1.03 us per sample).
``--short`` (or ``DEASENSE_BENCH_SHORT=1``): 2,000 samples and 2 repeats, a smoke run
for the test suite (the ratios are then rough).
"""
from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SRC = os.path.join(HERE, "..", "src")
sys.path.insert(0, HERE)

from common import SHORT, argv, bare_loop, best_of, report  # noqa: E402

TARGET_US = 1.5
#: CPU time of this process: the loops are single-threaded, and on a shared machine the wall
#: time also counts the other processes' share of the CPU
CLOCK = time.process_time
BEST_BUDGET_US = 3.0


def best_parameters(name: str = "best.ssv"):
    """Estimator keyword arguments of a shipped configuration (src/deasense/data/ssp/<name>:
    best.ssv, paper_device_best.ssv)."""
    from xml.etree import ElementTree as ET
    path = os.path.join(HERE, "..", "src", "deasense", "data", "ssp", name)
    ns = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
    out = {}
    for par in ET.parse(path).getroot().iter(f"{ns}Parameter"):
        (val,) = list(par)
        kind = val.tag.replace(ns, "")
        x = val.get("value")
        out[par.get("name").split(".", 1)[1]] = int(x) if kind == "Integer" else float(x)
    return out


def load_core(src_root):
    """SelfSensingEstimatorCore imported from the ``deasense`` package under ``src_root``."""
    for m in [m for m in sys.modules if m == "deasense" or m.startswith("deasense.")]:
        del sys.modules[m]
    sys.path.insert(0, src_root)
    try:
        return importlib.import_module("deasense.core.estimator").SelfSensingEstimatorCore
    finally:
        sys.path.remove(src_root)


def checkout(rev, folder):
    """src/deasense/core of git revision ``rev`` (with a package __init__) under ``folder``."""
    top = subprocess.run(["git", "-C", HERE, "rev-parse", "--show-toplevel"], capture_output=True,
                         text=True, check=True).stdout.strip()
    archive = subprocess.run(["git", "-C", top, "archive", rev, "src/deasense/core"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", folder], input=archive, check=True)
    root = os.path.join(folder, "src")
    with open(os.path.join(root, "deasense", "__init__.py"), "w"):
        pass
    return root


#: the best configuration's options one at a time (``--options``), each on top of the paper's
#: configuration
OPTIONS = {
    "calib_map 1": dict(calib_map=1, c_ref=8.3e-11, calib_a1=5e-3),
    "tau_hp 1.59 ms": dict(tau_hp=1.59e-3),
    "+ v_clean_tau 5 ms": dict(tau_hp=1.59e-3, v_clean_tau=5e-3),
    "post_filter 3": dict(post_filter=3, kf_rate=241.0, kf_lead=0.8e-3),
    "post_filter 3 + kf_rest_rate 40": dict(post_filter=3, kf_rate=241.0, kf_lead=0.8e-3,
                                            kf_rest_rate=40.0, kf_motion=3.0, kf_motion_tau=5e-3),
    "v_match_tau 5 us": dict(v_match_tau=5e-6),
    "visco_tau 56 ms, visco_k -0.044": dict(visco_tau=0.0558, visco_k=-0.044),
    "model 5 + charge_fusion 1": dict(model=5, charge_fusion=1),
    "+ post_filter 3, cf_comb_lag 0.8 ms": dict(model=5, charge_fusion=1, post_filter=3,
                                              kf_lead=0.8e-3, cf_comb_lag=0.8e-3),
    "best before the charge fusion": dict(tau_hp=1.59e-3, v_clean_tau=5e-3, post_filter=3,
                                          kf_rate=241.0, kf_lead=0.8e-3, kf_rest_rate=40.0,
                                          kf_motion=3.0, kf_motion_tau=5e-3, calib_map=1,
                                          c_ref=8.3e-11, calib_a1=5e-3),
}


def main(n: int = 20000, against: str | None = None, options: bool = False,
         repeats: int = 7, rounds: int = 3) -> float:
    Ts = 50e-6
    w = 2.0 * math.pi * 1000.0 * Ts
    # A series RC at 1 kHz in steady state (phasor solution) so the RLS does real work
    C, Rs = 0.12e-9, 1.6e6
    z = complex(Rs, -1.0 / (2.0 * math.pi * 1000.0 * C))
    I = 100.0 / z
    v = [300.0 + 100.0 * math.sin(k * w) for k in range(n)]
    i = [(I * complex(math.cos(k * w), math.sin(k * w))).imag for k in range(n)]
    t = [k * Ts for k in range(n)]
    configs = {"paper": {}, "best": best_parameters()}
    # the lag device's best configuration: the best with the voltage matched to a 5 us lag
    configs["best, channel matched"] = dict(configs["best"], v_match_tau=5e-6)
    configs["best without the observer"] = dict(configs["best"], observer=0)
    # the paper device's best: the cubic, the viscoelastic-aware map and the drift tracker;
    # without the tracker; without the tracker and the map
    configs["paper device best"] = best_parameters("paper_device_best.ssv")
    configs["paper device best without the tracker"] = {
        k: v for k, v in configs["paper device best"].items() if not k.startswith("drift_")}
    configs["paper device best without the tracker and the map"] = {
        k: v for k, v in configs["paper device best without the tracker"].items()
        if not k.startswith("visco_")}
    if options:
        configs.update(OPTIONS)
    with tempfile.TemporaryDirectory() as tmp:
        classes = {"this": load_core(SRC)}
        if against:
            classes[against] = load_core(checkout(against, tmp))
        cores = {}

        def runner(code, name):
            def run(m):
                core = cores[code, name] = classes[code](**configs[name])
                step = core.step
                for k in range(m):
                    step(t[k], Ts, v[k], i[k])
            return run

        results = {(code, name): [] for name in configs for code in classes}
        bare = []
        for _ in range(rounds):      # interleave cores and baseline against machine noise
            for code, name in results:
                results[code, name].append(best_of(runner(code, name), n, repeats, CLOCK))
            bare.append(best_of(bare_loop, n, repeats, CLOCK))
    us = {key: min(r) for key, r in results.items()}
    us_core = us["this", "paper"]
    us_bare = min(bare)
    print(report("estimator core (model 2, prefilter, comb)", us_core, us_bare, TARGET_US))
    core = cores["this", "paper"]
    print(f"  final C_hat = {core.C_hat:.6e} F, Rs_hat = {core.Rs_hat:.6e} Ohm")
    us_best = us["this", "best"]
    print(report("best configuration (ssp/Best.ssv)", us_best, us_bare, BEST_BUDGET_US))
    print(f"  best / paper configuration = {us_best / us_core:.3f} ({us_best - us_core:+.3f} us/step)")
    # the mechanisms added for the non-ideal devices: their cost on top of the configuration
    # without them, against the 3 us they may cost together
    us_match = us["this", "best, channel matched"]
    us_dev = us["this", "paper device best"]
    us_notrack = us["this", "paper device best without the tracker"]
    us_nomap = us["this", "paper device best without the tracker and the map"]
    us_noobs = us["this", "best without the observer"]
    added = (us_match - us_best) + (us_best - us_noobs) + (us_notrack - us_nomap) + (us_dev - us_notrack)
    print(f"paper device best (ssp/PaperDeviceBest.ssv): {us_dev:.3f} us/step, / paper "
          f"configuration {us_dev / us_core:.3f}")
    print(f"  new mechanisms: channel matching {us_match - us_best:+.3f} us/step and the stroke "
          f"observer {us_best - us_noobs:+.3f} us/step (on the best "
          f"configuration), viscoelastic-aware map {us_notrack - us_nomap:+.3f} us/step and drift "
          f"tracker {us_dev - us_notrack:+.3f} us/step (on the paper device's best); together "
          f"{added:+.3f} us/step, budget {BEST_BUDGET_US:g} us: "
          f"{'within' if added <= BEST_BUDGET_US else 'ABOVE'}")
    for name in OPTIONS if options else ():
        print(f"  option {name:36s}: {us['this', name]:.3f} us/step, / paper "
              f"{us['this', name] / us_core:.3f}")
    if against:
        worst = 0.0
        for name in configs:
            ref = us[against, name]
            ratio = us["this", name] / ref
            worst = max(worst, ratio)
            print(f"  against {against}, {name:36s}: {ref:.3f} -> {us['this', name]:.3f} us/step, "
                  f"this / {against} = {ratio:.3f} ({us['this', name] - ref:+.3f} us/step)")
        print(f"  against {against}: the largest ratio this / {against} is {worst:.3f}")
    return us_core


if __name__ == "__main__":
    args = argv()
    rev = None
    if "--against" in args:
        j = args.index("--against")
        rev = args[j + 1]
        del args[j:j + 2]
    opts = "--options" in args
    args = [a for a in args if a != "--options"]
    if SHORT:
        main(int(args[0]) if args else 2000, rev, opts, repeats=2, rounds=1)
    else:
        main(int(args[0]) if args else 20000, rev, opts)
