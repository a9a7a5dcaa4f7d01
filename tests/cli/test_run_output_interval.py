"""`deasense run --stream`: the master writes the rows at the output interval while it runs."""
from __future__ import annotations

import numpy as np

from deasense.cli import main
from deasense.cosim.results import Result
from deasense.cosim.system import run_system


def test_run_streamed_at_the_output_interval(built, tmp_path, capsys):
    ssp = built["ssp"] / "Sine0p5Hz.ssp"
    out = tmp_path / "s.csv"
    rc = main(["run", str(ssp), "--master", "cores", "--stop-time", "0.1", "--output-interval", "1e-3",
               "--stream", str(out), "--quiet"])
    assert rc == 0 and "101 rows (one every 1 ms) streamed" in capsys.readouterr().out
    streamed = Result.load(out)
    ref = run_system(ssp, stop_time=0.1, output_interval=1e-3)
    assert streamed.names == ref.names and streamed.meta["output_stride"] == 20
    for n in ref.names:
        np.testing.assert_array_equal(streamed[n], ref[n])


def test_streaming_refuses_the_stock_master_and_other_suffixes(built, tmp_path, capsys):
    ssp = str(built["ssp"] / "Sine0p5Hz.ssp")
    assert main(["run", ssp, "--master", "stock", "--stop-time", "0.01", "--stream",
                 str(tmp_path / "s.npz"), "--quiet"]) != 0
    assert "cannot stream" in capsys.readouterr().err
    assert main(["run", ssp, "--master", "cores", "--stop-time", "0.01", "--stream",
                 str(tmp_path / "s.txt"), "--quiet"]) != 0
    assert ".npz or .csv" in capsys.readouterr().err
