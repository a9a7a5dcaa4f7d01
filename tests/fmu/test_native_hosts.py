"""The FMUs, FMI 2 and FMI 3, in hosts other than fmpy, with no LD_PRELOAD, from folders
whose names need percent-encoding: fmusim (the Reference-FMUs C host,
../shared/tools/fmusim; skipped where absent), the project's minimal C host (tests/c_host,
compiled here, both versions), every shared libpython 3.8-3.13 found under pyenv,
valgrind, and the three SSP hosts (runner, stock simulate_ssp, libcosim) with such a
TMPDIR.  Results must equal fmpy's to the last digit."""
from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from native_host import (AWKWARD, FMUSIM, ROOT, Host, c_host_command, compile_c_host, extract,
                         fmi, fmus, fmus3, table_names)

__all__ = ["fmi", "fmus", "fmus3"]  # fixtures
H = 50e-6
NAMES = ("DEAPlant", "Amplifier", "SelfSensingEstimator", "PositionController")
PYENV = Path("/root/.pyenv/versions")
#: what each FMU is given in the fmusim runs: start values / the estimator's input file
RUNS = {
    "DEAPlant": (["--start-value", "v", "1500"], {"start_values": {"v": 1500.0}}),
    "Amplifier": (["--start-value", "waveform", "3"], {"start_values": {"waveform": 3}}),
    "SelfSensingEstimator": (["--input-file", str(ROOT / "fmus" / "SelfSensingEstimator_input.csv")],
                             {"input": "csv"}),
    # engaged from t = 0 on a measured stroke off the reference: the PID works
    "PositionController": (["--start-value", "t_start", "0", "--start-value", "d_meas", "0.0031"],
                           {"start_values": {"t_start": 0.0, "d_meas": 0.0031}}),
}
needs_fmusim = pytest.mark.skipif(not FMUSIM.exists(),
                                  reason="../shared/tools/fmusim is absent (a user's clone)")


def clean_env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH", "PYTHONHOME")}
    env.update(extra)
    return env


def fmusim(work, fmu, *args, timeout=300):
    return subprocess.run([str(FMUSIM), "--interface-type", "cs", *args, str(fmu)], cwd=work,
                          env=clean_env(), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    exe = compile_c_host(tmp_path_factory.mktemp("c_host"))
    if exe is None:
        pytest.skip("no C compiler for tests/c_host/mini_host.c")
    return exe


# ---- fmusim ------------------------------------------------------------------------
@needs_fmusim
@pytest.mark.parametrize("name", table_names())
def test_fmusim_runs_every_fmu_like_fmpy_to_the_last_digit(fmi, tmp_path, name):
    from fmpy import read_csv, simulate_fmu
    fmus = fmi[0]
    if name not in fmus:
        pytest.skip(f"{name}.fmu is not built")
    work = tmp_path / AWKWARD
    work.mkdir()
    fmu = work / f"{name}.fmu"
    fmu.write_bytes(Path(fmus[name]).read_bytes())
    args, kwargs = RUNS.get(name, ([], {}))   # an FMU new to this test: its defaults
    proc = fmusim(work, fmu, "--stop-time", "0.05", "--output-interval", "5e-5", *args,
                  "--output-file", "out.csv")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    if kwargs.get("input") == "csv":
        kwargs = {"input": read_csv(str(ROOT / "fmus" / "SelfSensingEstimator_input.csv"))}
    ref = simulate_fmu(str(fmus[name]), stop_time=0.05, output_interval=5e-5, **kwargs)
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
def test_fmusim_reports_a_bad_parameter_and_a_bad_call_without_crashing(fmi, tmp_path):
    work = tmp_path / AWKWARD
    work.mkdir()
    for extra, expected in ((["--start-value", "drive", "7"], "drive = 7"),
                            (["--start-value", "v_dea", "3"], "cannot set output v_dea")):
        proc = fmusim(work, fmi[0]["DEAPlant"], "--stop-time", "0.001", *extra,
                      "--output-file", "o.csv", timeout=120)
        out = proc.stdout + proc.stderr
        assert proc.returncode not in (0, -11, -6, 139, 134), out  # failed, did not crash
        assert expected in out, out


def test_c_host_without_any_libpython_gets_null_and_a_message_saying_what_to_do(fmus, c_host, tmp_path):
    """Every libpython the loader knows hidden (bind-mounted /dev/null in a private mount
    namespace), no python3 on PATH, no DEASENSE_LIBPYTHON: fmi2Instantiate returns NULL
    after a message naming what to install or set; nothing crashes."""
    if not shutil.which("unshare") or subprocess.run(
            ["unshare", "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("no private mount namespace here (unshare -m)")
    ldconfig = subprocess.run(["/sbin/ldconfig", "-p"], capture_output=True, text=True).stdout
    libs = sorted({os.path.realpath(line.split("=>")[-1].strip())
                   for line in ldconfig.splitlines() if "libpython3" in line})
    d = extract(fmus["DEAPlant"], tmp_path / AWKWARD)
    cmd = " ".join(f"'{c}'" for c in c_host_command(c_host, d, 3))
    # the shell needs /bin; python3 is hidden from the library by a PATH of its own
    mounts = "".join(f"mount --bind /dev/null '{lib}' && " for lib in libs)
    cmd = f"PATH=/nonexistent {cmd}"
    proc = subprocess.run(["unshare", "-m", "sh", "-c", f"{mounts}{cmd}"], capture_output=True,
                          text=True, timeout=120, env=clean_env(PATH="/bin:/usr/bin:/sbin"))
    assert proc.returncode == 3, proc.stderr
    assert "no shared library of CPython >= 3.8 found" in proc.stderr
    assert "DEASENSE_LIBPYTHON" in proc.stderr and "apt install" in proc.stderr


@needs_fmusim
def test_fmusim_runs_on_through_a_model_warning(fmi, tmp_path):
    """The controller's command clips at v_max from t = 0.12 s: a logged warning, not a
    warning status of doStep (at which fmusim would end the run)."""
    work = tmp_path / AWKWARD
    work.mkdir()
    proc = fmusim(work, fmi[0]["PositionController"], "--stop-time", "0.2", "--output-interval",
                  "5e-5", *RUNS["PositionController"][0], "--output-file", "o.csv")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "[Warning]" in out and "clipped" in out, out
    assert len((work / "o.csv").read_text().splitlines()) == 4002


@needs_fmusim
def test_fmusim_continues_from_a_serialized_fmu_state(fmi, tmp_path):
    """fmusim saves the final FMU state (serialize) and starts a second run from it
    (deserialize + set FMU state): the second half equals the full run."""
    work = tmp_path / AWKWARD
    work.mkdir()
    base = ["--output-interval", "5e-5", "--start-value", "v", "1500"]

    def run(*args):
        proc = fmusim(work, fmi[0]["DEAPlant"], *base, *args)
        assert proc.returncode == 0, proc.stdout + proc.stderr

    run("--stop-time", "0.02", "--output-file", "full.csv")
    run("--stop-time", "0.01", "--output-file", "first.csv", "--final-fmu-state-file", "state.bin")
    run("--start-time", "0.01", "--stop-time", "0.02", "--output-file", "second.csv",
        "--initial-fmu-state-file", "state.bin")
    assert (work / "state.bin").read_bytes().startswith(b"DEASTAT2")
    full = np.array(list(csv.reader(open(work / "full.csv")))[1:], dtype=float)
    second = np.array(list(csv.reader(open(work / "second.csv")))[1:], dtype=float)
    assert second[0, 0] == pytest.approx(0.01) and second[-1, 0] == pytest.approx(0.02)
    # fmusim computes the step size from its time grid (t0 = 0.01 gives h = 5.000000000000001e-05
    # at some steps), so the two runs differ in the last digit; the FMU state itself restores
    # exactly (test_native_binary's round trips are bit-identical)
    np.testing.assert_allclose(second, full[-len(second):], rtol=1e-9, atol=1e-300)
    assert np.ptp(second[:, 3]) > 0  # d moves


# ---- the project's own C host ------------------------------------------------------
def fmpy_reference(fmu, steps, reals, ints, outs, folder, t0=0.0):
    """What fmpy gives for the C host's run: "t out..." rows after each step."""
    from native_host import Host3
    from fmpy import read_model_description
    host = Host3 if read_model_description(str(fmu)).fmiVersion.startswith("3") else Host
    h = host(fmu, folder)
    try:
        if reals:
            h.fn("setReal")([vr for vr, _ in reals], [v for _, v in reals])
        if ints:
            h.fn("setInteger")([vr for vr, _ in ints], [v for _, v in ints])
        h.start(t0)
        h.fmu.exitInitializationMode()
        lines, t = [], t0
        for _ in range(steps):
            h.fmu.doStep(t, H)
            t += H
            lines.append([t] + list(h.fn("getReal")(list(outs))))
        return lines
    finally:
        h.close()


def c_host_case(fmu):
    """Start values and outputs of the C host's run of ``fmu`` (any FMU of the table)."""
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


def parse(stdout):
    # %.17g and repr give the same double; compare the numbers
    return [[float(x) for x in line.split()] for line in stdout.splitlines()]


@pytest.mark.parametrize("name", table_names())
def test_c_host_runs_every_fmu_like_fmpy_across_threads_misuse_and_state(fmi, c_host, tmp_path,
                                                                       name):
    """200 steps from t0 = 0.125 s alternating between two host threads, after 450 invalid
    calls and a NaN refused after initialization; the state saved at step 100, serialized,
    restored after step 200 and the second half repeated."""
    fmus = fmi[0]
    if name not in fmus:
        pytest.skip(f"{name}.fmu is not built")
    d = extract(fmus[name], tmp_path / AWKWARD / name)
    reals, ints, outs = c_host_case(fmus[name])
    cmd = c_host_command(c_host, d, 200, reals, ints, outs,
                         ["--threads", "--misuse", "--state", "--start-time", "0.125"])
    proc = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"fmi{fmi[1].FMI}DoStep is not allowed" in proc.stderr  # the misuse was reported
    ref = fmpy_reference(fmus[name], 200, reals, ints, outs, tmp_path / "ref", t0=0.125)
    assert parse(proc.stdout) == ref + ref[100:]


@pytest.mark.parametrize("name,param,bad,good", [("Amplifier", "v_max", -5.0, 2500.0),
                                                 ("SelfSensingEstimator", "mu", 0.0, 0.7),
                                                 ("PositionController", "Kp", -1.0, 120.0)])
def test_c_host_sees_an_invalid_parameter_refused_at_exit_and_a_corrected_retry(
        fmi, c_host, tmp_path, name, param, bad, good):
    """The exit of initialization mode with an invalid parameter is an error; the instance
    stays in initialization mode, the corrected value is set and the exit retried: the run
    then equals fmpy's with the good value from the start."""
    fmu = fmi[0][name]
    h = fmi[1](fmu, tmp_path / "md")
    vr = h.vr
    h.close()
    d = extract(fmu, tmp_path / AWKWARD / name)
    reals, ints, outs = c_host_case(fmu)
    reals = reals + [(vr[param], good)]
    cmd = c_host_command(c_host, d, 50, reals, ints, outs, ["--bad-real", f"{vr[param]}={bad!r}"])
    proc = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert param in proc.stderr and "[3]" in proc.stderr, proc.stderr
    assert parse(proc.stdout) == fmpy_reference(fmu, 50, reals, ints, outs, tmp_path / "ref")


def shared_pythons():
    found = []
    for minor in range(8, 14):
        libs = sorted(PYENV.glob(f"3.{minor}.*/lib/libpython3.{minor}.so.1.0"))
        if libs:
            found.append(libs[-1])
    return found


def test_c_host_with_every_shared_python_3_8_to_3_13(fmi, c_host, tmp_path):
    """Bit-identical with each; pythonfmu3's own code in an FMI 3 FMU needs 3.9
    (list[float] annotations), so there 3.8 gets a message saying so instead."""
    libs = shared_pythons()
    if not libs:
        pytest.skip("no pyenv Pythons with a shared libpython on this machine")
    name = "SelfSensingEstimator"
    fmu = fmi[0][name]
    d = extract(fmu, tmp_path / AWKWARD)
    reals, ints, outs = c_host_case(fmu)
    cmd = c_host_command(c_host, d, 100, reals, ints, outs, ["--logging-on"])
    ref = fmpy_reference(fmu, 100, reals, ints, outs, tmp_path / "ref")
    for lib in libs:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                              env=clean_env(DEASENSE_LIBPYTHON=str(lib)))
        version = lib.name.split(".so")[0].replace("libpython", "")
        if version == "3.8" and fmi[1].FMI == 3:
            assert proc.returncode == 3, proc.stderr
            assert "pythonfmu3 in this FMU needs Python >= 3.9, this is 3.8" in proc.stderr
            continue
        assert proc.returncode == 0, (lib, proc.stderr[-2000:])
        assert f"Python {version}" in proc.stderr, proc.stderr
        assert parse(proc.stdout) == ref, lib   # bit for bit (the cores avoid sum(), 3.12)
    old = sorted(PYENV.glob("3.7.*/lib/libpython3.7m.so.1.0"))
    if old:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                              env=clean_env(DEASENSE_LIBPYTHON=str(old[-1])))
        assert proc.returncode == 3 and "not CPython >= 3.8" in proc.stderr, proc.stderr


def test_c_host_uses_a_libpython_already_loaded_privately(fmus, c_host, tmp_path):
    """A libpython the host (or a plug-in) loaded with RTLD_LOCAL is found and used, not a
    second one: its symbols are made global."""
    libs = shared_pythons()
    if not libs:
        pytest.skip("no pyenv Pythons with a shared libpython on this machine")
    lib = libs[-1]
    d = extract(fmus["DEAPlant"], tmp_path / AWKWARD)
    cmd = c_host_command(c_host, d, 3, extra=["--logging-on", "--dlopen-local", str(lib)])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=clean_env())
    assert proc.returncode == 0, proc.stderr
    version = lib.name.split(".so")[0].replace("libpython", "")
    assert f"Python {version}" in proc.stderr and "already loaded in the process" in proc.stderr, proc.stderr


def test_c_host_finds_python_without_help(fmus, c_host, tmp_path):
    """No DEASENSE_LIBPYTHON and no python3 on PATH: the usual library names (or, with
    python3 on PATH, its sysconfig) are enough where a shared libpython is installed."""
    d = extract(fmus["DEAPlant"], tmp_path / AWKWARD)
    cmd = c_host_command(c_host, d, 3, extra=["--logging-on"])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=clean_env())
    if shutil.which("python3"):
        assert proc.returncode == 0, proc.stderr
        assert "(python3 on PATH)" in proc.stderr or "(usual name)" in proc.stderr, proc.stderr
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120,
                          env=clean_env(PATH="/nonexistent"))
    # either a libpython is found by name, or the message says what to install or set
    if proc.returncode == 0:
        assert "(usual name)" in proc.stderr, proc.stderr
    else:
        assert "DEASENSE_LIBPYTHON" in proc.stderr and "install" in proc.stderr, proc.stderr


def test_hundreds_of_short_processes_all_exit_cleanly(fmi, c_host, tmp_path):
    """Load, instantiate, step, free, unload, exit: 200 processes (two at a time), the FMUs
    in turn, every other one stepping from two threads; every exit code must be 0."""
    cases = []
    for name in NAMES:
        d = extract(fmi[0][name], tmp_path / AWKWARD / name)
        reals, ints, outs = c_host_case(fmi[0][name])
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
def test_c_host_is_valgrind_clean(fmi, c_host, tmp_path):
    """memcheck finds no invalid read or write, no use of uninitialized memory and no
    invalid free in a run with misuse, two threads and an FMU state round trip (Python's
    own allocator is switched to malloc so memcheck sees every block; CPython's own
    reports inside libpython are suppressed, tests/c_host/valgrind-python.supp; leaks are
    not counted: Python is never finalized, by design)."""
    fmu = fmi[0]["DEAPlant"]
    d = extract(fmu, tmp_path / AWKWARD)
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


# ---- the SSP hosts with a TMPDIR that needs percent-encoding --------------------------
SSP_SCRIPT = r"""
import json, sys, tempfile
import numpy as np
from deasense.cosim.runner import run_ssp
from deasense.cosim.stock import run_stock
from deasense.cosim.libcosim_host import run_libcosim
ssp, ssv, out = sys.argv[1], sys.argv[2], sys.argv[3]
assert "+" in tempfile.gettempdir()
res = {"runner": run_ssp(ssp, stop_time=0.01), "stock": run_stock(ssp, 0.01, 5e-5, ssv),
       "libcosim": run_libcosim(ssp, stop_time=0.01)}
np.savez(out, **{f"{h}|{n}": r[n] for h, r in res.items() for n in r.names})
"""


def test_ssp_hosts_run_with_a_tmpdir_that_needs_percent_encoding(fmus, built, tmp_path):
    pytest.importorskip("libcosimpy")
    from deasense.cosim.libcosim_host import run_libcosim
    from deasense.cosim.runner import run_ssp
    from deasense.cosim.stock import run_stock
    tmpdir = tmp_path / AWKWARD
    tmpdir.mkdir()
    ssp, ssv = built["ssp"] / "DEASelfSensing.ssp", built["ssp"] / "DEASelfSensing.ssv"
    out = tmp_path / "awkward.npz"
    proc = subprocess.run([sys.executable, "-c", SSP_SCRIPT, str(ssp), str(ssv), str(out)],
                          env=clean_env(TMPDIR=str(tmpdir), PYTHONPATH=str(ROOT / "src")),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = np.load(out)
    expected = {"runner": run_ssp(ssp, stop_time=0.01), "stock": run_stock(ssp, 0.01, 5e-5, ssv),
                "libcosim": run_libcosim(ssp, stop_time=0.01)}
    for host, res in expected.items():
        for n in res.names:
            np.testing.assert_array_equal(got[f"{host}|{n}"], res[n], err_msg=f"{host} {n}")
    assert np.ptp(expected["runner"]["plant.d"]) > 0
