"""Per-step cost of each FMU, FMI 2 (fmus/) and FMI 3 (fmus/fmi3/), in fmusim (a C host,
the FMUs' native binary, no LD_PRELOAD) against the same FMU stepped by fmpy in this
process.  Target: fmusim at most 1.5x fmpy.

Run: ``python benchmarks/bench_fmusim.py [--fmi 2|3] [--quick | --short] [--pythonfmu]`` (after
build_fmus.py; needs shared/tools/fmusim/fmusim beside the checkout, skipped otherwise).
``--quick`` (or ``--short``, ``DEASENSE_BENCH_SHORT=1``, as the suite runs it): fewer steps and repeats (a smoke run, the ratios are rough).

* fmusim: CPU time (user + system, of the child process) of a run of N2 steps minus that
  of N1 steps, over N2 - N1: the process start, Python's initialization and the model
  import cancel out, and CPU time is not inflated by other load on a shared machine.  fmusim records
  every output at every step (output interval = communication step = 50 us).
* fmpy: FMU2Slave / FMU3Slave in this process doing what fmusim does per step: one
  doStep and one read of all Real / Float64 outputs (process CPU time over N2 - N1 steps
  the same way).
* With ``--pythonfmu``, also pythonfmu 0.7.0's / pythonfmu3's binary in fmusim (built into
  a temporary folder without a compiler, loaded with LD_PRELOAD of libpython): "before".
All timings are interleaved, best of 5.
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
#: shared/tools/fmusim beside the checkout, or beside a folder above it (a git worktree)
FMUSIM = next((p / "shared" / "tools" / "fmusim" / "fmusim" for p in ROOT.parents
               if (p / "shared" / "tools" / "fmusim" / "fmusim").exists()),
              ROOT.parent / "shared" / "tools" / "fmusim" / "fmusim")
H = 50e-6
QUICK = bool({"--quick", "--short"} & set(sys.argv)) or bool(os.environ.get("DEASENSE_BENCH_SHORT"))
N1, N2 = (1000, 6000) if QUICK else (2000, 42000)
REPEATS = 2 if QUICK else 5
TARGET = 1.5
ARGS = {"DEAPlant": ["--start-value", "v", "1500"], "Amplifier": [], "SelfSensingEstimator": [],
        "PositionController": ["--start-value", "t_start", "0", "--start-value", "d_meas", "0.0031"]}
START = {"DEAPlant": {"v": 1500.0}, "PositionController": {"t_start": 0.0, "d_meas": 0.0031}}


def fmusim_seconds(fmu: Path, steps: int, work: Path, env: dict) -> float:
    cmd = [str(FMUSIM), "--interface-type", "cs", "--stop-time", repr(steps * H),
           "--output-interval", repr(H), *ARGS[fmu.stem], "--output-file", str(work / "o.csv"),
           str(fmu)]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    dt = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if proc.returncode != 0:
        raise RuntimeError(f"fmusim failed on {fmu.name}: {proc.stdout}{proc.stderr}")
    return dt


class FmpyLoop:
    def __init__(self, fmu: Path, work: Path, fmi: int):
        from fmpy import extract, read_model_description
        md = read_model_description(str(fmu))
        self.fmi = fmi
        self.name = fmu.stem
        self.dir = extract(str(fmu), unzipdir=str(work / f"fmpy{fmi}_{fmu.stem}"))
        real = "Real" if fmi == 2 else "Float64"
        self.outs = [v.valueReference for v in md.modelVariables
                     if v.causality == "output" and v.type == real]
        self.start = {v.name: v.valueReference for v in md.modelVariables}
        kwargs = dict(guid=md.guid, unzipDirectory=self.dir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
        if fmi == 2:
            from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
            self.fmu = FMU2Slave(**kwargs)
            self._cb = fmi2CallbackFunctions()
            self._cb.logger = fmi2CallbackLoggerTYPE(lambda *args: None)  # fmusim logs to a file
            self.fmu.instantiate(callbacks=self._cb)
        else:
            from fmpy.fmi3 import FMU3Slave
            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(logMessage=lambda *args: None)

    def seconds(self, steps: int) -> float:
        fmu = self.fmu
        fmu.reset()
        if self.fmi == 2:
            fmu.setupExperiment(startTime=0.0)
        for var, value in START.get(self.name, {}).items():
            (fmu.setReal if self.fmi == 2 else fmu.setFloat64)([self.start[var]], [value])
        if self.fmi == 2:
            fmu.enterInitializationMode()
        else:
            fmu.enterInitializationMode(startTime=0.0)
        fmu.exitInitializationMode()
        outs, step = self.outs, fmu.doStep
        get = fmu.getReal if self.fmi == 2 else fmu.getFloat64
        t0 = time.process_time()
        for k in range(steps):
            step(k * H, H)
            get(outs)
        return time.process_time() - t0

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def pythonfmu_build(name: str, dest: Path, fmi: int) -> Path:
    env = dict(os.environ, CC="/nonexistent/cc")
    code = ("import sys; sys.path.insert(0, 'src'); from deasense.fmu.build import build_fmu;"
            f"from pathlib import Path; build_fmu({name!r}, Path({str(dest)!r}), fmi={fmi})")
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, check=True,
                   capture_output=True)
    return dest / f"{name}.fmu"


def bench(name: str, fmi: int, work: Path, env: dict, libpython: str,
          with_pythonfmu: bool) -> str:
    fmu = ROOT / "fmus" / ("fmi3" if fmi == 3 else "") / f"{name}.fmu"
    loop = FmpyLoop(fmu, work, fmi)
    old = pythonfmu_build(name, work / f"pythonfmu{fmi}", fmi) if with_pythonfmu else None
    best = {"fmusim": float("inf"), "fmpy": float("inf"), "pythonfmu": float("inf")}
    for _ in range(REPEATS):
        a = fmusim_seconds(fmu, N1, work, env)
        b = fmusim_seconds(fmu, N2, work, env)
        best["fmusim"] = min(best["fmusim"], (b - a) / (N2 - N1))
        best["fmpy"] = min(best["fmpy"], (loop.seconds(N2) - loop.seconds(N1)) / (N2 - N1))
        if old:
            pre = dict(env, LD_PRELOAD=libpython)
            a = fmusim_seconds(old, N1, work, pre)
            b = fmusim_seconds(old, N2, work, pre)
            best["pythonfmu"] = min(best["pythonfmu"], (b - a) / (N2 - N1))
    loop.close()
    ratio = best["fmusim"] / best["fmpy"]
    verdict = "within" if ratio <= TARGET else "ABOVE"
    line = (f"FMI {fmi} {name}: fmusim {best['fmusim'] * 1e6:.2f} us/step, fmpy "
            f"{best['fmpy'] * 1e6:.2f} us/step, ratio {ratio:.2f}x; target {TARGET}x: {verdict}")
    if old:
        exporter = "pythonfmu 0.7.0's" if fmi == 2 else "pythonfmu3's"
        line += (f"; {exporter} binary in fmusim (LD_PRELOAD) "
                 f"{best['pythonfmu'] * 1e6:.2f} us/step ({best['pythonfmu'] / best['fmpy']:.2f}x)")
    return line


def main() -> int:
    if not FMUSIM.exists():
        print(f"skipped: {FMUSIM} not found")
        return 0
    with_pythonfmu = "--pythonfmu" in sys.argv
    versions = [int(sys.argv[sys.argv.index("--fmi") + 1])] if "--fmi" in sys.argv else [2, 3]
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    libpython = os.path.join(sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME"))
    work = Path(tempfile.mkdtemp(prefix="bench_fmusim_"))
    try:
        for fmi in versions:
            for name in ARGS:
                print(bench(name, fmi, work, env, libpython, with_pythonfmu), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
