"""The main job's independent runs in parallel processes give the serial job's results.

The whole `deasense table --jobs 2` against `--jobs 1` (same stdout but for the seconds,
same table_iv.txt, byte-identical data files and figures) was checked by hand: it takes
minutes, too long for the suite.  Here: the function the job maps, on the two shorter
noise-free runs, serially in this process and on two worker processes.
"""
from __future__ import annotations

import dataclasses


def test_main_job_runs_give_the_same_results_serially_and_on_two_processes(built, tmp_path):
    from deasense.analysis.table import table_job
    from deasense.cosim.parallel import imap
    jobs = [(name, "noise-free", "cores", str(tmp_path), False, False, None)
            for name in ("Sine0p5Hz", "SquareWave")]
    serial = list(imap(table_job, jobs, 1))
    parallel = list(imap(table_job, jobs, 2))
    assert [r.name for r in parallel] == ["Sine0p5Hz", "SquareWave"]
    for a, b in zip(serial, parallel):
        a, b = dataclasses.asdict(a), dataclasses.asdict(b)
        a.pop("wall"), b.pop("wall")  # seconds: the only thing that may differ
        assert a == b
    # and they are the figures of the runs: noise-free peak errors of about 0.5-1 %
    for r in serial:
        assert 0.1 < abs(r.errors.peak) < 2.0 and r.errors.stroke > 2.5e-3, r
