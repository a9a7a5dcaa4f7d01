"""The figures: Figure objects that never touch pyplot's backend, and what they must show."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from deasense.analysis import plots
from deasense.analysis.accuracy import SETTLE_TIME
from deasense.cosim.results import Result

ROOT = Path(__file__).resolve().parents[2]


def synthetic(duration=2.0, h=5e-5, transient=5.7e-3, seed=0):
    """A run like the bench's: 1 kHz injection on the voltage and current, a 1 Hz stroke
    between 2.3 and 2.7 mm, d_hat = d + noise, with a start-up transient to 5.7 mm."""
    t = np.arange(int(round(duration / h)) + 1) * h
    rng = np.random.default_rng(seed)
    d = 2.5e-3 - 0.2e-3 * np.cos(2 * np.pi * t)
    d_hat = d + 5e-6 * rng.standard_normal(t.size)
    d_hat[t < 0.01] = transient
    v = 1300 - 1000 * np.cos(2 * np.pi * t) + 100 * np.sin(2 * np.pi * 1000 * t)
    i = 0.4e-6 * np.sin(2 * np.pi * t) + 75e-6 * np.cos(2 * np.pi * 1000 * t)
    meta = {"step_size": h, "parameters": {"estimator": {"f_e": 1000.0}}}
    return Result(t, {"amplifier.v_meas": v, "amplifier.i_meas": i, "plant.d": d,
                      "estimator.d_hat": d_hat}, meta)


def test_figures_are_built_without_pyplot_and_leave_the_backend_alone(tmp_path):
    """matplotlib.use("Agg") at call time switched a notebook user's backend."""
    code = f"""
import sys, matplotlib
matplotlib.use("svg")
sys.path.insert(0, {str(ROOT / 'tests' / 'analysis')!r})
from test_plots import synthetic
from deasense.analysis import plots
r = synthetic(0.3)
figs = [plots.run_figure(r, "x"), plots.signals_figure(r.time, {{"plant.d": r["plant.d"]}})]
poly = lambda c: 1e-3 * (c / 1e-10)
figs.append(plots.calibration_figure(np.linspace(1e-10, 2e-10, 500), np.linspace(1e-3, 2e-3, 500), poly,
                                     1.2e-10))
plots.plot_run(r, {str(tmp_path / 'r.png')!r})
assert all(type(f).__name__ == "Figure" for f in figs)
print(matplotlib.get_backend(), "matplotlib.pyplot" in sys.modules)
""".replace("from deasense.analysis import plots", "import numpy as np\nfrom deasense.analysis import plots")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["svg", "False"]
    assert (tmp_path / "r.png").stat().st_size > 10_000


def _axes(fig):
    return fig.axes


def test_the_measured_stroke_is_drawn_thick_under_a_thin_distinct_estimate():
    fig = plots.run_figure(synthetic())
    stroke = _axes(fig)[2]
    true, est = stroke.lines[0], stroke.lines[1]
    assert "measured" in true.get_label() and "self-sensed" in est.get_label()
    assert true.get_linewidth() >= 2 * est.get_linewidth()
    assert true.get_color() != est.get_color() and est.get_linestyle() == "-"
    assert true.get_zorder() <= est.get_zorder()       # drawn first, the estimate over it


def test_the_start_up_transient_does_not_set_the_stroke_scale():
    fig = plots.run_figure(synthetic(transient=5.7e-3))
    lo, hi = _axes(fig)[2].get_ylim()
    assert 2.2 < lo < 2.3 and 2.7 < hi < 2.8          # the data after 50 ms: 2.3-2.7 mm
    assert any("leaves the scale" in t.get_text() for t in _axes(fig)[2].texts)


def test_the_settling_span_is_marked_in_the_error_panel():
    fig = plots.run_figure(synthetic())
    err = _axes(fig)[3]
    spans = [p for p in err.patches if abs(p.get_x() - 0.0) < 1e-12
             and p.get_width() == pytest.approx(SETTLE_TIME)]
    assert spans, [(p.get_x(), p.get_width()) for p in err.patches]
    assert any("settling" in t.get_text() for t in err.texts)
    assert "last 25 %" in err.get_title()


def test_voltage_and_current_show_the_actuation_part():
    r = synthetic()
    fig = plots.run_figure(r)
    v_ax, i_ax = _axes(fig)[0], _axes(fig)[1]
    v_line = v_ax.lines[0].get_ydata()
    keep = (r.time > 0.05) & (r.time < 1.95)
    actuation = (1300 - 1000 * np.cos(2 * np.pi * r.time)) / 1e3
    np.testing.assert_allclose(v_line[keep], actuation[keep], atol=2e-3)   # kV: the injection removed
    assert v_ax.collections, "the raw voltage as a band"
    lo, hi = i_ax.get_ylim()
    assert hi - lo < 2.0                       # uA: the 0.4 uA actuation current, not the 75 uA injection
    zoom = _axes(fig)[4]
    assert np.ptp(zoom.lines[0].get_ydata()) > 140    # the raw current with its injection, close up


def test_moving_average_over_one_period_removes_the_injection():
    t = np.arange(4000) * 5e-5
    x = 1000.0 + 100.0 * np.sin(2 * np.pi * 1000 * t)
    np.testing.assert_allclose(plots.moving_average(x, 20), 1000.0, atol=1e-9)


@pytest.mark.parametrize("duration", [0.02, 0.05])
def test_runs_shorter_than_the_settling_time_get_a_figure_with_a_note(duration):
    fig = plots.run_figure(synthetic(duration))
    assert isinstance(fig, Figure)
    assert any("no error figures" in t.get_text() for t in _axes(fig)[3].texts)


def test_a_run_without_stroke_gets_a_figure_with_a_note():
    r = synthetic(0.5)
    r.signals["plant.d"] = np.full_like(r.time, 2.3e-3)
    fig = plots.run_figure(r)
    assert any("does not move" in t.get_text() for t in _axes(fig)[3].texts)


def test_binned_residual_shows_the_systematic_part_under_the_noise():
    rng = np.random.default_rng(1)
    d = rng.uniform(2.3, 5.3, 200_000)
    systematic = 6.0 * np.sin(2 * np.pi * (d - 2.3) / 3.0)
    stats = plots.binned_residual(d, systematic + 12.0 * rng.standard_normal(d.size))
    assert len(stats) == 30
    centre, mean = stats[:, 0], stats[:, 1]
    np.testing.assert_allclose(mean, 6.0 * np.sin(2 * np.pi * (centre - 2.3) / 3.0), atol=0.6)
    assert np.all(stats[:, 2] < mean) and np.all(stats[:, 5] > mean)


def test_calibration_check_is_titled_and_drawn_apart_from_the_fit():
    rng = np.random.default_rng(2)
    c = rng.uniform(1.0e-10, 1.8e-10, 200_000)
    d = 2.3e-3 + 3e-3 * (c - 1e-10) / 0.8e-10 + 10e-6 * rng.standard_normal(c.size)
    poly = lambda x: 2.3e-3 + 3e-3 * (x - 1e-10) / 0.8e-10  # noqa: E731
    fit = plots.calibration_figure(c, d, poly, 1.5e-10, kind="fit", run="Calibration")
    check = plots.calibration_figure(c, d, poly, 1.5e-10, kind="check", run="0.5 Hz validation run")
    assert "Calibration fit" in fit._suptitle.get_text()
    head = check._suptitle.get_text()
    assert head.startswith("Calibration check") and "0.5 Hz validation" in head
    assert fit.axes[0].get_ylabel() != check.axes[0].get_ylabel()
    for fig in (fit, check):
        residual = fig.axes[1]
        drawn = sum(len(line.get_xdata()) for line in residual.lines)
        assert drawn < 100, "bin statistics, not 200k raw points"
        assert "systematic" in residual.get_title()
