"""The numbers the paper device's page quotes besides `deasense table --device paper` and
`deasense reproduce`, regenerated (docs/guide/paper_device.md).

* Table IV of the paper configuration on the paper device for several noise seed sets, each
  with its calibration refitted on the device's calibration run (the calibration run takes
  the first seed of a set, the four validation runs the others);
* how far the viscoelastic C moves C from C(d) (the device without the session drift);
* the sensing bench's Tables II and III on the ideal and the paper device, per cell / paper;
* the ideal device's best chain (CHAIN_CONFIG: the best configuration without its stroke
  observer), unchanged, against the paper configuration under each single non-ideality of
  `deasense reproduce`.

    python studies/paper_device_checks.py      # about 5 min on 2 cores
"""
from __future__ import annotations

import multiprocessing as mp

import numpy as np

from deasense.analysis import bench, device
from deasense.analysis.accuracy import error_figures
from deasense.analysis.best import CHAIN_CONFIG, fit_calibration_for
from deasense.analysis.reproduce import NONIDEAL, validation_job
from deasense.core.plant.plant import DEAPlantCore
from deasense.cosim import project as projects
from deasense.cosim.experiments import (BENCH_MECHANICAL, BENCH_SENSING, EXPERIMENTS,
                                        VALIDATION)
from deasense.cosim.system import run_system

SEED_SETS = ((1, 2, 3, 4, 5), (101, 102, 103, 104, 105), (201, 202, 203, 204, 205),
             (301, 302, 303, 304, 305), (401, 402, 403, 404, 405), (501, 502, 503, 504, 505))


def seed_table(seeds):
    dev = device.read_device()
    ssp = projects.current().ssp
    calib, _ = fit_calibration_for({**dev, "amplifier.seed": seeds[0]}, ssp("Calibration"))
    rows = {}
    for name, seed in zip(VALIDATION, seeds[1:]):
        e = error_figures(run_system(ssp(name), parameters={**dev, **calib, "amplifier.seed": seed}))
        rows[name] = {"mean": e.mean, "rms": e.rms, "peak": e.peak}
    return seeds, rows


def visco_deviation(name):
    p = {k: v for k, v in device.read_device().items() if k not in ("plant.drift_c0", "plant.drift_cs")}
    r = run_system(projects.current().ssp(name), parameters=p, record=["plant.C", "plant.d"])
    core = DEAPlantCore()
    c0, w = core.constants["c0"], core.constants["w"]
    k = r.time > 0.05
    dev = r["plant.C"][k] / (c0 * (1 + r["plant.d"][k] ** 2 / w ** 2)) - 1
    return name, float(np.sqrt(np.mean(dev ** 2))), float(np.abs(dev).max())


def bench_cell(job):
    fm, fe, paper_device = job
    pars = device.read_device() if paper_device else {}
    r = bench.run_bench(fm, fe, periods=2.0 if fm < 2 else 4.0, parameters=pars)
    return job, bench.table_cells(r)


def nonideal_rows(job):
    key, best = job
    _, common, vonly = NONIDEAL[key]
    return job, validation_job(key, {**common, **(CHAIN_CONFIG if best else {})}, vonly, {})["rows"]


def main():
    paper = {n: EXPERIMENTS[n].paper_errors for n in VALIDATION}
    with mp.Pool(2) as pool:
        seeds = pool.map(seed_table, SEED_SETS)
        visco = pool.map(visco_deviation, ["Sine0p5Hz", "Sweep0to10Hz"])
        cells = dict(pool.map(bench_cell, [(fm, fe, d) for d in (False, True)
                                           for fm in BENCH_MECHANICAL for fe in BENCH_SENSING]))
        ni = dict(pool.map(nonideal_rows, [(k, b) for k in NONIDEAL for b in (False, True)]))
    print("Table IV on the paper device, mean / RMS / peak [%], calibration refitted per seed set:")
    for s, rows in seeds:
        verdict = device.paper_criteria(rows, paper)
        print(f"  seeds {s[0]}-{s[-1]}: " + "  ".join(
            f"{n} {r['mean']:.2f} / {r['rms']:.2f} / {abs(r['peak']):.2f}" for n, r in rows.items())
            + f"  targets met on {sum(v['ok'] for v in verdict.values())} of {len(verdict)} runs")
    print("\nThe viscoelastic C (device without the drift): C / C(d) - 1")
    for name, rms, top in visco:
        print(f"  {name}: RMS {100 * rms:.2f} %, largest {100 * top:.2f} %")
    print("\nSensing bench, cells / paper:")
    for t, ref, k in (("Table II", bench.PAPER_TABLE_II, 0), ("Table III", bench.PAPER_TABLE_III, 1)):
        for d in (False, True):
            r = [cells[(fm, fe, d)][k] * 1e3 / ref[fm][j] for fm in BENCH_MECHANICAL
                 for j, fe in enumerate(BENCH_SENSING)]
            print(f"  {t}, {'paper' if d else 'ideal'} device: {min(r):.2f}-{max(r):.2f}")
    print("\nThe ideal device's best chain (no observer) unchanged / paper configuration (peak, RMS):")
    for key in NONIDEAL:
        p, b = ni[(key, False)], ni[(key, True)]
        print(f"  {key:10s} " + "  ".join(
            f"{n} {abs(b[n]['peak']) / abs(p[n]['peak']):.2f}, {b[n]['rms'] / p[n]['rms']:.2f}"
            for n in VALIDATION))


if __name__ == "__main__":
    main()
