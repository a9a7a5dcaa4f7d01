"""The README's commands, run as a user would run them, and what each one claims checked."""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


def _readme():
    return (ROOT / "README.md").read_text()


def _sh_lines(prefix):
    lines = []
    for block in re.findall(r"```sh\n(.*?)```", _readme(), re.S):
        lines += [ln.split("#", 1)[0].strip() for ln in block.splitlines()
                  if ln.strip().startswith(prefix)]
    return lines


def _load(csv):
    data = np.genfromtxt(csv, delimiter=",", names=True, deletechars="")
    return {n.strip('"'): np.asarray(data[n]) for n in data.dtype.names}


def _plant_step(r):
    assert r["v_dea"][-1] == pytest.approx(1500.0, rel=1e-3)
    assert r["d"][0] == pytest.approx(2.31e-3, abs=0.01e-3) and r["d"][-1] == pytest.approx(2.59e-3, abs=0.01e-3)
    assert r["C"][0] == pytest.approx(102e-12, abs=1e-12) and r["C"][-1] == pytest.approx(107e-12, abs=1e-12)


def _amplifier(r):
    t, v_out, v_act = r["time"], r["v_out"], r["v_act"]
    assert v_act[0] == pytest.approx(300.0) and np.all(np.diff(v_act) >= 0)   # the sine from its low level
    late = t >= 0.03
    inj = v_out[late] - v_act[late]
    assert np.max(inj) == pytest.approx(100.0, rel=0.03) and np.min(inj) == pytest.approx(-100.0, rel=0.03)
    # 1 kHz: 20 periods in the 20 ms, two zero crossings each
    crossings = np.count_nonzero(np.diff(np.sign(inj)) != 0)
    assert 38 <= crossings <= 41, crossings


def _estimator(r):
    assert r["C_hat"][-1] == pytest.approx(0.119e-9, abs=0.0005e-9)
    assert r["Rs_hat"][-1] == pytest.approx(1.81e6, abs=0.005e6)


def _stage(r):
    d, C = r["d"], r["C"]
    assert d[0] == pytest.approx(0.0, abs=1e-9) and d[-1] == pytest.approx(0.0, abs=1e-7)
    assert np.max(d) == pytest.approx(5e-3, rel=1e-3)
    assert np.min(C) == pytest.approx(84e-12, abs=1e-12) and np.max(C) == pytest.approx(168e-12, abs=1e-12)


CLAIMS = {  # output file in the README line -> the check of what the comment beside it says
    "results/fmpy/plant_step.csv": _plant_step,
    "results/fmpy/amplifier.csv": _amplifier,
    "results/fmpy/estimator.csv": _estimator,
    "results/fmpy/stage.csv": _stage,
}


def _run(args, cwd, **kw):
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300, **kw)


def test_the_readme_fmpy_lines_write_what_they_claim(built, tmp_path):
    lines = _sh_lines("fmpy simulate")
    outputs = {}
    for line in lines:
        args = shlex.split(line)
        assert "--show-plot" not in args, "headless --show-plot shows and writes nothing"
        out = args[args.index("--output-file") + 1]
        outputs[out] = args
    assert set(outputs) == set(CLAIMS), "a README fmpy line without a check here, or the reverse"
    (tmp_path / "results" / "fmpy").mkdir(parents=True)
    os.symlink(ROOT / "fmus", tmp_path / "fmus")
    for out, args in outputs.items():
        proc = _run(args, tmp_path)
        assert proc.returncode == 0, proc.stderr
        CLAIMS[out](_load(tmp_path / out))
    # and the plot line beside them
    plot = [shlex.split(line) for line in _sh_lines("deasense plot") if "results/fmpy/" in line]
    assert plot
    for args in plot:
        proc = _run(args, tmp_path)
        assert proc.returncode == 0, proc.stderr
        png = tmp_path / Path(args[2]).with_suffix(".png")
        assert png.stat().st_size > 10_000 and f"wrote {png.relative_to(tmp_path)}" in proc.stdout


def test_show_plot_works_now_that_plotly_is_installed(built, tmp_path):
    """fmpy 0.3.32 plots with plotly: the setup installs it (no ModuleNotFoundError)."""
    import plotly  # noqa: F401
    from fmpy.util import create_plotly_figure
    args = ["fmpy", "simulate", str(ROOT / "fmus" / "DEAPlant.fmu"), "--start-values", "v", "1500",
            "--output-file", str(tmp_path / "x.csv")]
    assert _run(args, tmp_path).returncode == 0
    import fmpy.util
    fig = create_plotly_figure(fmpy.util.read_csv(str(tmp_path / "x.csv")), names=["d"])
    assert fig.data


def test_the_readme_python_snippet_writes_under_results_not_into_the_root(built, tmp_path):
    block = re.search(r"From Python:\n\n```python\n(.*?)```", _readme(), re.S).group(1)
    os.symlink(ROOT / "ssp", tmp_path / "ssp")
    proc = _run([sys.executable, "-c", block], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results", "ssp"]
    written = sorted(p.relative_to(tmp_path).as_posix() for p in (tmp_path / "results").rglob("*.*"))
    assert written and all(p.startswith("results/") for p in written), written


def test_the_readme_says_where_results_go():
    text = _readme()
    for needle in ("results/table/", "results/runs/<run name>/", "results/calibration/", "--csv",
                   "--output-interval"):
        assert needle in text, needle
