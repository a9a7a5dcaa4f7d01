"""Progress: every master shows it, and a log gets each line once."""
from __future__ import annotations

import io

import pytest

from deasense.cli import main
from deasense.cosim.progress import ProgressBar


def test_the_final_line_is_written_once_in_a_log():
    log = io.StringIO()
    bar = ProgressBar(1000, "x.ssp", stream=log)
    for k in range(1, 1001):
        if k % bar.every == 0:
            bar.update(k)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 10 and sum("100.0%" in line for line in lines) == 1


def test_a_sweep_logs_every_failure_and_about_fifty_lines():
    log = io.StringIO()
    bar = ProgressBar(200, "sweep", stream=log, unit="points", done=100, lines=50)
    for k in range(100):
        bar.step("; point", failed=(k == 7))
    lines = log.getvalue().splitlines()
    assert lines[-1].startswith("sweep [") and "200/200 points" in lines[-1]
    assert sum("1 failed" in line for line in lines) >= 1
    assert 20 <= len(lines) <= 30      # 100 of 200 points, one line every 4, and the failure


@pytest.mark.parametrize("master", ["runner", "cores", "stock"])
def test_every_master_reports_progress(built, tmp_path, capsys, master):
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.02", "--master", master,
               "--out", str(tmp_path), "--no-plot"])
    err = capsys.readouterr().err.splitlines()
    assert rc == 0
    bars = [line for line in err if line.startswith("Sine0p5Hz.ssp [")]
    assert [line.split("]")[1].split("%")[0].strip() for line in bars] == \
        [f"{p:.1f}" for p in range(10, 101, 10)], err


def test_progress_callbacks_of_the_cores_and_the_stock_master(built):
    from deasense.cosim.stock import run_stock
    from deasense.cosim.system import run_system
    for run in (lambda cb: run_system(built["ssp"] / "Sine0p5Hz.ssp", stop_time=0.02, progress=cb),
                lambda cb: run_stock(built["ssp"] / "Sine0p5Hz.ssp", 0.02, 5e-5,
                                     built["ssp"] / "Sine0p5Hz.ssv", progress=cb)):
        seen = []
        run(lambda k, n: seen.append((k, n)))
        ks = [k for k, _ in seen]
        assert ks == sorted(ks) and ks[-1] == 400 and ks.count(400) == 1 and len(ks) >= 100
        assert {n for _, n in seen} == {400}


def test_the_noise_free_pass_says_what_it_does(built, tmp_path, capsys, monkeypatch):
    """`deasense table` announces the second pass and reports each of its runs (it printed
    nothing for about 10 s); run here on a shortened validation list."""
    from deasense.analysis import table
    monkeypatch.setattr(table, "VALIDATION", ("SquareWave",))
    monkeypatch.setattr(table, "calibration_state", lambda project: "current")
    rc = main(["table", "--master", "cores", "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "noise-free pass: the same 1 runs with v_noise = i_noise = 0" in out
    assert "SquareWave without noise: 10.0 s simulated in" in out
    assert (tmp_path / "table" / "table_iv.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table"]
