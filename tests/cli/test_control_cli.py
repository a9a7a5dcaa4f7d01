"""`deasense run` on a closed-loop system draws the closed-loop figure and prints the tracking."""
from __future__ import annotations


def test_run_of_a_closed_loop_ssp_writes_the_control_figure(built, tmp_path, capsys):
    from deasense.cli import main
    rc = main(["run", str(built["ssp"] / "ClosedLoop.ssp"), "--master", "cores",
               "--stop-time", "0.7", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    out = capsys.readouterr().out
    folder = tmp_path / "runs" / "ClosedLoop+stop0.7+cores"
    png = folder / "ClosedLoop_control.png"
    assert png.exists() and png.stat().st_size > 20000
    assert (folder / "ClosedLoop.png").exists()            # the standard figure as well
    assert "tracking error d_ref - d: RMS" in (folder / "summary.txt").read_text()
    assert "tracking error d_ref - d: RMS" in out and "reference span" in out


def test_open_loop_runs_draw_no_control_figure(built, tmp_path, capsys):
    from deasense.cli import main
    assert main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--master", "cores",
                 "--stop-time", "0.1", "--out", str(tmp_path), "--quiet"]) == 0
    folder = tmp_path / "runs" / "Sine0p5Hz+stop0.1+cores"
    assert (folder / "Sine0p5Hz.png").exists() and not (folder / "Sine0p5Hz_control.png").exists()
    assert "tracking error" not in capsys.readouterr().out
