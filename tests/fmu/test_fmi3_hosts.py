"""The FMI 3 FMUs (the project's FMI 3 binary) in hosts other than fmpy, with no
LD_PRELOAD, from folders whose names need percent-encoding: fmusim (the Reference-FMUs C
host, ../shared/tools/fmusim; skipped where absent), the project's minimal C host
(tests/c_host, compiled here), every shared libpython 3.8-3.13 found under pyenv, and
valgrind.  Results must equal fmpy's to the last digit."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy.fmi3")

from native_host import AWKWARD, FMUSIM, ROOT, Host3, c_host_command, compile_c_host, extract  # noqa: E402
from test_fmi3_native import fmus3, table_names  # noqa: E402,F401  (the fixture)
from test_native_hosts import RUNS, clean_env, parse, shared_pythons  # noqa: E402

H = 50e-6
NAMES = ("DEAPlant", "Amplifier", "SelfSensingEstimator", "PositionController")
needs_fmusim = pytest.mark.skipif(not FMUSIM.exists(),
                                  reason="../shared/tools/fmusim is absent (a user's clone)")


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    exe = compile_c_host(tmp_path_factory.mktemp("c_host"))
    if exe is None:
        pytest.skip("no C compiler for tests/c_host/mini_host.c")
    return exe


def fmusim(work, fmu, *args, timeout=300):
    return subprocess.run([str(FMUSIM), "--interface-type", "cs", *args, str(fmu)], cwd=work,
                          env=clean_env(), capture_output=True, text=True, timeout=timeout)


# ---- fmusim ------------------------------------------------------------------------
@needs_fmusim
@pytest.mark.parametrize("name", table_names())
def test_fmusim_runs_every_fmi3_fmu_like_fmpy_to_the_last_digit(fmus3, tmp_path, name):
    from fmpy import read_csv, simulate_fmu
    if name not in fmus3:
        pytest.skip(f"fmus/fmi3/{name}.fmu is not built")
    work = tmp_path / AWKWARD
    work.mkdir()
    fmu = work / f"{name}.fmu"
    fmu.write_bytes(Path(fmus3[name]).read_bytes())
    args, kwargs = RUNS.get(name, ([], {}))   # an FMU new to this test: its defaults
    proc = fmusim(work, fmu, "--stop-time", "0.05", "--output-interval", "5e-5", *args,
                  "--output-file", "out.csv")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    if kwargs.get("input") == "csv":
        kwargs = {"input": read_csv(str(ROOT / "fmus" / "SelfSensingEstimator_input.csv"))}
    ref = simulate_fmu(str(fmus3[name]), stop_time=0.05, output_interval=5e-5, **kwargs)
    with open(work / "out.csv", newline="") as f:
        rows = list(csv.reader(f))
    head, rows = rows[0], rows[1:]
    assert len(rows) == len(ref) == 1001 and set(head) <= set(ref.dtype.names)
    moving = 0
    for j, col in enumerate(head):
        mine = [float(r[j]) for r in rows]
        # fmusim prints %.16g: fmpy's doubles printed the same way must give the same numbers
        assert mine == [float(f"{x:.16g}") for x in ref[col]], col
        moving += np.ptp(mine) > 0
    if name in NAMES:
        assert moving >= 2  # not a run of constants


@needs_fmusim
def test_fmusim_reports_a_bad_parameter_and_a_bad_call_without_crashing(fmus3, tmp_path):
    work = tmp_path / AWKWARD
    work.mkdir()
    for extra, expected in ((["--start-value", "drive", "7"], "drive = 7"),
                            (["--start-value", "v_dea", "3"], "cannot set output v_dea")):
        proc = fmusim(work, fmus3["DEAPlant"], "--stop-time", "0.001", *extra,
                      "--output-file", "o.csv", timeout=120)
        out = proc.stdout + proc.stderr
        assert proc.returncode not in (0, -11, -6, 139, 134), out  # failed, did not crash
        assert expected in out, out


@needs_fmusim
def test_fmusim_runs_on_through_a_model_warning(fmus3, tmp_path):
    """The controller's command clips at v_max from t = 0.12 s: a logged warning, not a
    warning status of fmi3DoStep (at which fmusim would end the run)."""
    work = tmp_path / AWKWARD
    work.mkdir()
    proc = fmusim(work, fmus3["PositionController"], "--stop-time", "0.2", "--output-interval",
                  "5e-5", *RUNS["PositionController"][0], "--output-file", "o.csv")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "[Warning]" in out and "clipped" in out, out
    assert len((work / "o.csv").read_text().splitlines()) == 4002


@needs_fmusim
def test_fmusim_continues_from_a_serialized_fmu_state(fmus3, tmp_path):
    """fmusim saves the final FMU state (fmi3SerializeFMUState) and starts a second run from
    it (fmi3DeserializeFMUState + fmi3SetFMUState): the second half equals the full run."""
    work = tmp_path / AWKWARD
    work.mkdir()
    base = ["--output-interval", "5e-5", "--start-value", "v", "1500"]

    def run(*args):
        proc = fmusim(work, fmus3["DEAPlant"], *base, *args)
        assert proc.returncode == 0, proc.stdout + proc.stderr

    run("--stop-time", "0.02", "--output-file", "full.csv")
    run("--stop-time", "0.01", "--output-file", "first.csv", "--final-fmu-state-file", "state.bin")
    run("--start-time", "0.01", "--stop-time", "0.02", "--output-file", "second.csv",
        "--initial-fmu-state-file", "state.bin")
    assert (work / "state.bin").read_bytes().startswith(b"DEASTAT2")
    full = np.array(list(csv.reader(open(work / "full.csv")))[1:], dtype=float)
    second = np.array(list(csv.reader(open(work / "second.csv")))[1:], dtype=float)
    assert second[0, 0] == pytest.approx(0.01) and second[-1, 0] == pytest.approx(0.02)
    # as in FMI 2: fmusim's time grid from t0 = 0.01 differs from the full run's in the
    # last digit of some step sizes; the FMU state itself restores exactly
    np.testing.assert_allclose(second, full[-len(second):], rtol=1e-9, atol=1e-300)
    assert np.ptp(second[:, 3]) > 0  # d moves


# ---- the project's own C host ------------------------------------------------------
def c_host_case(fmu):
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"][:6]
    name = md.coSimulation.modelIdentifier
    reals = {"DEAPlant": lambda: [(vr["v"], 1500.0)],
             "Amplifier": lambda: [(vr["sense_amplitude"], 80.0)],
             "SelfSensingEstimator": lambda: [(vr["v"], 300.0), (vr["i"], 1e-5)],
             "PositionController": lambda: [(vr["t_start"], 0.0), (vr["d_meas"], 3.1e-3)],
             }.get(name, lambda: [])()
    ints = [(vr["waveform"], 3)] if name == "Amplifier" else []
    return reals, ints, outs


def fmpy_reference(fmu, steps, reals, ints, outs, folder, t0=0.0):
    h = Host3(fmu, folder)
    try:
        if reals:
            h.fmu.setFloat64([vr for vr, _ in reals], [v for _, v in reals])
        if ints:
            h.fmu.setInt32([vr for vr, _ in ints], [v for _, v in ints])
        h.fmu.enterInitializationMode(startTime=t0)
        h.fmu.exitInitializationMode()
        lines, t = [], t0
        for _ in range(steps):
            h.fmu.doStep(t, H)
            t += H
            lines.append([t] + list(h.fmu.getFloat64(list(outs))))
        return lines
    finally:
        h.close()


@pytest.mark.parametrize("name", table_names())
def test_c_host_runs_every_fmi3_fmu_like_fmpy_across_threads_misuse_and_state(fmus3, c_host,
                                                                             tmp_path, name):
    """200 steps alternating between two host threads after 450 invalid calls and a NaN
    refused after initialization, the state saved at step 100, serialized, restored after
    step 200 and the second half repeated."""
    if name not in fmus3:
        pytest.skip(f"fmus/fmi3/{name}.fmu is not built")
    d = extract(fmus3[name], tmp_path / AWKWARD / name)
    reals, ints, outs = c_host_case(fmus3[name])
    cmd = c_host_command(c_host, d, 200, reals, ints, outs,
                         ["--threads", "--misuse", "--state", "--start-time", "0.125"])
    proc = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "fmi3DoStep is not allowed" in proc.stderr  # the misuse was reported
    ref = fmpy_reference(fmus3[name], 200, reals, ints, outs, tmp_path / "ref", t0=0.125)
    assert parse(proc.stdout) == ref + ref[100:]


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name,param,bad,good", [("Amplifier", "v_max", -5.0, 2500.0),
                                                 ("SelfSensingEstimator", "mu", 0.0, 0.7),
                                                 ("PositionController", "Kp", -1.0, 120.0)])
def test_c_host_sees_an_invalid_parameter_refused_at_exit_and_a_corrected_retry(
        fmus3, built, c_host, tmp_path, fmi, name, param, bad, good):
    """The exit of initialization mode with an invalid parameter is an error; the instance
    stays in initialization mode, the corrected value is set and the exit retried: the run
    then equals fmpy's with the good value from the start."""
    from fmpy import read_model_description
    fmu = fmus3[name] if fmi == 3 else built["fmus"][name]
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    d = extract(fmu, tmp_path / AWKWARD / name)
    if fmi == 2:
        from test_native_hosts import c_host_case as case2, fmpy_reference as reference2
        reals, ints, outs = case2(fmu)
    else:
        reals, ints, outs = c_host_case(fmu)
    reals = reals + [(vr[param], good)]
    cmd = c_host_command(c_host, d, 50, reals, ints, outs, ["--bad-real", f"{vr[param]}={bad!r}"])
    proc = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert param in proc.stderr and "[3]" in proc.stderr, proc.stderr
    if fmi == 2:
        ref = parse("\n".join(reference2(fmu, 50, reals, ints, outs, tmp_path / "ref")))
    else:
        ref = fmpy_reference(fmu, 50, reals, ints, outs, tmp_path / "ref")
    assert parse(proc.stdout) == ref


def test_c_host_with_every_shared_python_3_9_to_3_13(fmus3, c_host, tmp_path):
    """Bit-identical with each; pythonfmu3's own code in the FMU needs 3.9 (list[float]
    annotations), so 3.8 gets a message saying so instead."""
    libs = shared_pythons()
    if not libs:
        pytest.skip("no pyenv Pythons with a shared libpython on this machine")
    name = "SelfSensingEstimator"
    d = extract(fmus3[name], tmp_path / AWKWARD)
    reals, ints, outs = c_host_case(fmus3[name])
    cmd = c_host_command(c_host, d, 100, reals, ints, outs, ["--logging-on"])
    ref = fmpy_reference(fmus3[name], 100, reals, ints, outs, tmp_path / "ref")
    for lib in libs:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                              env=clean_env(DEASENSE_LIBPYTHON=str(lib)))
        version = lib.name.split(".so")[0].replace("libpython", "")
        if version == "3.8":
            assert proc.returncode == 3, proc.stderr
            assert "pythonfmu3 in this FMU needs Python >= 3.9, this is 3.8" in proc.stderr
            continue
        assert proc.returncode == 0, (lib, proc.stderr[-2000:])
        assert f"Python {version}" in proc.stderr, proc.stderr
        assert parse(proc.stdout) == ref, lib   # bit for bit


def test_hundreds_of_short_processes_all_exit_cleanly(fmus3, c_host, tmp_path):
    """Load, instantiate, step, free, unload, exit: 200 processes (two at a time), the FMUs
    in turn, every other one stepping from two threads; every exit code must be 0."""
    cases = []
    for name in NAMES:
        d = extract(fmus3[name], tmp_path / AWKWARD / name)
        reals, ints, outs = c_host_case(fmus3[name])
        cases.append(c_host_command(c_host, d, 10, reals, ints, outs[:2]))
    cmds = [cases[k % len(cases)] + (["--threads"] if k % 2 else []) for k in range(200)]

    def run(cmd):
        p = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), timeout=300)
        return p.returncode, len(p.stdout.splitlines()), p.stderr[-500:]

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(run, cmds))
    bad = [r for r in results if r[0] != 0 or r[1] != 10]
    assert not bad, bad[:3]


@pytest.mark.skipif(not shutil.which("valgrind"), reason="valgrind is not installed")
@pytest.mark.parametrize("fmi", [2, 3])
def test_c_host_is_valgrind_clean(fmus3, built, c_host, tmp_path, fmi):
    """memcheck finds no invalid read or write, no use of uninitialized memory and no
    invalid free in a run with misuse, two threads and an FMU state round trip (Python's
    own allocator is switched to malloc so memcheck sees every block; CPython's own
    reports inside libpython are suppressed, tests/c_host/valgrind-python.supp; leaks are
    not counted: Python is never finalized, by design)."""
    fmu = fmus3["DEAPlant"] if fmi == 3 else built["fmus"]["DEAPlant"]
    d = extract(fmu, tmp_path / AWKWARD)
    if fmi == 2:
        from test_native_hosts import c_host_case as case2
        reals, ints, outs = case2(fmu)
    else:
        reals, ints, outs = c_host_case(fmu)
    cmd = c_host_command(c_host, d, 20, reals, ints, outs[:2], ["--misuse", "--threads",
                                                                "--state"])
    log = tmp_path / "valgrind.log"
    supp = ROOT / "tests" / "c_host" / "valgrind-python.supp"
    proc = subprocess.run(["valgrind", "--error-exitcode=99", "--leak-check=no",
                           f"--suppressions={supp}", f"--log-file={log}", *cmd],
                          capture_output=True, text=True, timeout=900,
                          env=clean_env(PYTHONMALLOC="malloc"))
    report = log.read_text()
    assert proc.returncode == 0, report[-4000:] + proc.stderr[-2000:]
    assert "ERROR SUMMARY: 0 errors" in report, report[-4000:]
    assert len(proc.stdout.splitlines()) == 30
