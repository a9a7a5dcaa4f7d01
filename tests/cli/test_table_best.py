"""`deasense table --config best`: the second table and the ratios, from the runs'
figures (the runs themselves are tests/cosim/test_best.py's)."""
from deasense.analysis.accuracy import Errors, format_table
from deasense.analysis.table import TableRun, best_tables
from deasense.cli import main


def _run(name, rms, peak):
    e = Errors(0.01, rms, -peak, 3.3e-3, 1000)
    return TableRun(name, name, e, e, 10.0, 1.0)


def test_best_tables_prints_both_configurations_and_the_ratios():
    names = ("Sine0p5Hz", "Sweep0to2Hz", "Sweep0to10Hz", "SquareWave")
    paper = [_run(n, 0.4, 2.0) for n in names]
    quiet = [_run(n, 0.2, 1.0) for n in names]
    best = iter([_run(n, 0.3, 1.5) for n in names] + [_run(n, 0.1, 0.8) for n in names])

    def table(rs):
        return format_table([(r.title, r.errors) for r in rs], {}, {r.title: r.late for r in rs})
    text = best_tables(best, paper, quiet, table)
    assert "The best configuration (ssp/Best.ssv" in text
    assert "The best configuration without measurement noise" in text
    assert text.count("peak 0.75  RMS 0.75") == 4          # 1.5 / 2.0, 0.3 / 0.4
    assert text.count("(no noise)") == 4 and text.count("peak 0.80  RMS 0.50") == 4


def test_table_config_is_an_option(capsys):
    import pytest
    with pytest.raises(SystemExit):
        main(["table", "--config", "nonsense"])
    assert "invalid choice" in capsys.readouterr().err
