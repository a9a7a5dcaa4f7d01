"""Where `deasense run`, `calibrate` and `table` write, in which format, and how much."""
from __future__ import annotations

import hashlib
import pickle

import numpy as np
import pytest

from deasense.analysis.table import table_job, table_run
from deasense.cli import main
from deasense.analysis.layout import OUTPUT_INTERVAL, decimation, run_name, save_result
from deasense.cosim.results import Result
from deasense.cosim.system import run_system


def _digest(folder):
    return {p.name: (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(folder.iterdir())}


def test_a_run_writes_its_own_folder_and_leaves_the_main_job_alone(built, tmp_path, capsys):
    table = tmp_path / "table"
    table.mkdir()
    # the main job's file names, which every `deasense run` used to overwrite
    for name in ("Sine0p5Hz.npz", "Sine0p5Hz.png", "Sine0p5Hz.csv", "calibration_check.png",
                 "table_iv.txt"):
        (table / name).write_bytes(b"main job " + name.encode())
    before = _digest(table)
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--out", str(tmp_path),
               "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    folder = tmp_path / "runs" / "Sine0p5Hz+stop0.2"
    assert sorted(p.name for p in folder.iterdir() if p.name != ".lock") == [
        "Sine0p5Hz.npz", "Sine0p5Hz.png", "summary.txt"]
    assert f"wrote {folder}/" in out
    assert _digest(table) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs", "table"]
    summary = (folder / "summary.txt").read_text()
    assert "--stop-time 0.2" in summary and "note: after the 50 ms settling time" in summary

    # other settings: another folder; the same settings again: the same folder, replaced
    main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--set", "amplifier.seed=4",
          "--out", str(tmp_path), "--quiet", "--no-plot"])
    main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--out", str(tmp_path),
          "--quiet", "--no-plot", "--master", "cores"])
    capsys.readouterr()
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "Sine0p5Hz+stop0.2", "Sine0p5Hz+stop0.2+amplifier.seed=4", "Sine0p5Hz+stop0.2+cores"]
    main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--out", str(tmp_path),
          "--quiet", "--no-plot"])
    assert "replaced the earlier run with the same settings" in capsys.readouterr().out
    assert sorted(p.name for p in folder.iterdir() if p.name != ".lock") == ["Sine0p5Hz.npz", "summary.txt"]
    assert _digest(table) == before


def test_npz_by_default_csv_on_request_both_thinned_to_the_output_interval(built, tmp_path, capsys):
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--out", str(tmp_path),
               "--quiet", "--csv", "--name", "mine"])
    assert rc == 0 and "Sine0p5Hz.csv" in capsys.readouterr().out
    folder = tmp_path / "runs" / "mine"
    a, b = Result.load(folder / "Sine0p5Hz.csv"), Result.load(folder / "Sine0p5Hz.npz")
    assert len(a.time) == len(b.time) == 801        # 0.2 s / 0.25 ms + row 0
    assert a.names == b.names
    np.testing.assert_array_equal(a["plant.d"], b["plant.d"])
    assert b.meta["output_interval"] == pytest.approx(OUTPUT_INTERVAL) and b.meta["output_stride"] == 5
    full = run_system(built["ssp"] / "Sine0p5Hz.ssp", stop_time=0.2)
    np.testing.assert_array_equal(b.time, full.time[::5])
    np.testing.assert_array_equal(b["estimator.d_hat"], full["estimator.d_hat"][::5])

    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--out", str(tmp_path),
               "--quiet", "--no-plot", "--output-interval", "0", "--name", "every"])
    assert rc == 0 and len(Result.load(tmp_path / "runs" / "every" / "Sine0p5Hz.npz").time) == 4001
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.2", "--out", str(tmp_path),
               "--quiet", "--output-interval", "7e-5"])
    assert rc == 1 and "not a whole number of 5e-05 s" in capsys.readouterr().err


def test_saved_data_keep_results_under_60_mb_after_the_main_job(built, tmp_path):
    """The main job saves 70 s of simulated data (the calibration run and the four validation
    runs) plus about 10 figures: at the default output interval that must stay well under the
    target of 60 MB (it was 457 MB of CSV and NPZ at every step)."""
    r = run_system(built["ssp"] / "Sweep0to10Hz.ssp", stop_time=2.0)
    files = save_result(r, tmp_path, "x", every=decimation(OUTPUT_INTERVAL, 5e-5))
    per_second = files[0].stat().st_size / 2.0
    assert per_second < 0.5e6, per_second            # measured 0.36 MB/s
    assert 70 * per_second + 10 * 0.5e6 < 40e6


def test_the_main_jobs_run_writes_its_files_into_the_table_folder(built, tmp_path):
    """table_run: the unit of work of `deasense table` (a parallel main job maps it over the runs)."""
    from deasense.analysis.accuracy import error_figures
    r = table_run("SquareWave", tmp_path / "table", master="cores", progress=False)
    assert sorted(p.name for p in (tmp_path / "table").iterdir()) == ["SquareWave.npz", "SquareWave.png"]
    ref = error_figures(run_system(built["ssp"] / "SquareWave.ssp"))
    assert r.errors == ref                      # figures from the full record, not the thinned one
    assert r.late.stroke > 2.5e-3 and abs(r.late.peak) < 3.0
    assert (tmp_path / "table" / "SquareWave.npz").stat().st_size < 5e6
    assert pickle.loads(pickle.dumps(r)) == r      # small, and can come back from a worker process
    quiet = table_job(("SquareWave", "noise-free", "runner", str(tmp_path / "none"), False, False, None))
    assert not (tmp_path / "none").exists() and abs(quiet.errors.peak) < abs(r.errors.peak)
    assert quiet.files == []


def test_the_stock_masters_rows_are_thinned_at_the_same_points(built):
    """The stock master has no row at t0 (its first is t0 + h): the kept rows are still the
    multiples of the output interval."""
    from deasense.analysis.layout import thinned
    from deasense.cosim.stock import run_stock
    r = run_stock(built["ssp"] / "Sine0p5Hz.ssp", 0.01, 5e-5, built["ssp"] / "Sine0p5Hz.ssv")
    t = thinned(r, 5)
    np.testing.assert_allclose(t.time, np.arange(1, 41) * 2.5e-4, rtol=0, atol=1e-12)
    ref = thinned(run_system(built["ssp"] / "Sine0p5Hz.ssp", stop_time=0.01), 5)
    np.testing.assert_allclose(t.time, ref.time[1:], rtol=0, atol=1e-12)


def test_run_names():
    assert run_name("ssp/Sweep0to2Hz.ssp") == "Sweep0to2Hz"
    assert run_name("ssp/Sweep0to2Hz.ssp", stop_time=5, master="cores",
                    overrides={"estimator.mu": 0.8, "amplifier.seed": 7}) == \
        "Sweep0to2Hz+stop5+cores+estimator.mu=0.8+amplifier.seed=7"
    assert run_name("a.ssp", step_size=2.5e-5, parameter_set="x/Best.ssv") == "a+step2.5e-05+pset-Best"
    long = run_name("a.ssp", overrides={f"plant.p{k}": 1.0 for k in range(40)})
    assert len(long) <= 100
    assert long != run_name("a.ssp", overrides={f"plant.p{k}": 2.0 for k in range(40)})
