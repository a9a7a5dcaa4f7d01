"""What a user is told when a request is wrong, or a run too short to judge: one line, the same
for every master, before anything runs."""
from __future__ import annotations

import re

import pytest

from deasense.cli import main
from deasense.cli.overrides import UsageError, check_overrides
from deasense.cosim.ssp import read_ssp

MASTERS = ("runner", "cores", "stock")


def _refusal(capsys, argv):
    rc = main(argv)
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 1, (rc, cap.out, cap.err)
    assert len(lines) == 1 and "Traceback" not in cap.err, cap.err
    assert cap.out == ""
    return lines[0]


@pytest.mark.parametrize("typed,hint", [("Sweep0to2hz.ssp", "did you mean"), ("Nope.ssp", None)])
def test_a_mistyped_path_says_it_does_not_exist_and_lists_the_runs(built, tmp_path, capsys, typed, hint):
    messages = set()
    for master in MASTERS:
        msg = _refusal(capsys, ["run", str(built["ssp"] / typed), "--master", master,
                                "--out", str(tmp_path)])
        messages.add(msg)
        assert "does not exist" in msg and "not an .ssp archive" not in msg
        for run in ("Calibration", "Sine0p5Hz", "Sweep0to2Hz", "Sweep0to10Hz", "SquareWave"):
            assert run in msg
        if hint:
            assert "did you mean" in msg and "Sweep0to2Hz.ssp?" in msg
        else:
            assert "did you mean" not in msg
    assert len(messages) == 1, messages
    assert not (tmp_path / "runs").exists()


def test_a_folder_is_not_taken_for_a_run(built, tmp_path, capsys):
    msg = _refusal(capsys, ["run", str(built["ssp"]), "--out", str(tmp_path)])
    assert "is a folder" in msg and "Sweep0to2Hz.ssp" in msg


@pytest.mark.parametrize("setting,needles", [
    ("plant.d=0.001", ("plant.d is an output of DEAPlant", "changes parameters only")),
    ("plant.v=100", ("plant.v is an input of DEAPlant", "connected to amplifier.v_out",
                     "changes parameters only")),
    ("plant.d_in=0.001", ("plant.d_in is an input", "not connected")),
    ("plant.nope=1", ("no variable 'nope'",)),
    ("estimator.mue=0.8", ("no variable 'mue'", "did you mean mu?")),
    ("estimatr.mu=0.8", ("no component 'estimatr'", "did you mean estimator?")),
    ("estimator.mu=2", ("mu = 2", "above its maximum 1")),
    ("estimator.model=2.5", ("model must be an integer",)),
    ("estimator.mu=fast", ("'fast' is not a real number",)),
    ("estimator.mu", ("--set expects component.variable=value",)),
])
def test_set_refuses_what_is_not_a_parameter_alike_for_every_master(built, tmp_path, capsys,
                                                                     setting, needles):
    """Before this, the runner ended in an FMICallException traceback for an output and
    silently ignored a connected input, while the cores refused it: now all say the same."""
    messages = set()
    for master in MASTERS:
        msg = _refusal(capsys, ["run", str(built["ssp"] / "Sweep0to2Hz.ssp"), "--stop-time", "0.01",
                                "--master", master, "--set", setting, "--out", str(tmp_path),
                                "--quiet"])
        messages.add(msg)
        for needle in needles:
            assert needle in msg, msg
    assert len(messages) == 1, messages
    assert not (tmp_path / "runs").exists()


def test_a_parameter_set_file_is_checked_like_set(built, tmp_path, capsys):
    ssv = tmp_path / "bad.ssv"
    ssv.write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
        'version="1.0" name="bad"><ssv:Parameters>'
        '<ssv:Parameter name="plant.i"><ssv:Real value="1e-6"/></ssv:Parameter>'
        '</ssv:Parameters></ssv:ParameterSet>\n')
    for master in MASTERS:
        msg = _refusal(capsys, ["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.01",
                                "--master", master, "--parameter-set", str(ssv),
                                "--out", str(tmp_path)])
        assert "bad.ssv" in msg and "plant.i is an output" in msg


def test_set_values_take_the_declared_type():
    """No int/float guessing; the cores' Param declarations decide."""
    structure = read_ssp_of("Sweep0to2Hz")
    out = check_overrides(structure, {"amplifier.seed": "7", "amplifier.waveform": "2.0",
                                      "estimator.mu": "1", "plant.k_lbs": "24"})
    assert out == {"amplifier.seed": 7, "amplifier.waveform": 2, "estimator.mu": 1.0,
                   "plant.k_lbs": 24.0}
    assert [type(out[k]) for k in out] == [int, int, float, float]
    with pytest.raises(UsageError, match="must be an integer"):
        check_overrides(structure, {"amplifier.seed": "7.5"})
    with pytest.raises(UsageError, match="is not one of"):
        check_overrides(structure, {"estimator.post_filter": "4"})
    with pytest.raises(UsageError, match="finite"):
        check_overrides(structure, {"estimator.mu": "nan"})


def read_ssp_of(name):
    from deasense.cosim.project import current
    return read_ssp(current().ssp(name))


@pytest.mark.parametrize("master", MASTERS)
def test_a_set_value_reaches_every_master_with_its_type(built, tmp_path, capsys, master):
    from deasense.cosim.results import Result
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.01", "--master", master,
               "--set", "amplifier.seed=7", "--set", "estimator.mu=0.8", "--out", str(tmp_path),
               "--quiet", "--no-plot"])
    assert rc == 0, capsys.readouterr().err
    folder = tmp_path / "runs" / f"Sine0p5Hz+stop0.01{'' if master == 'runner' else '+' + master}" \
                                 "+amplifier.seed=7+estimator.mu=0.8"
    meta = Result.load(folder / "Sine0p5Hz.npz").meta
    assert meta["parameters"]["amplifier"]["seed"] == 7
    assert type(meta["parameters"]["amplifier"]["seed"]) is int
    assert meta["parameters"]["estimator"]["mu"] == 0.8


@pytest.mark.parametrize("master", MASTERS)
def test_a_run_shorter_than_the_settling_time_plots_and_prints_a_note(built, tmp_path, capsys, master):
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.02", "--master", master,
               "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "no error figures" in out and "50 ms settling time" in out
    assert not re.search(r"\d\s*%", out), out
    pngs = list((tmp_path / "runs").glob("*/Sine0p5Hz.png"))
    assert len(pngs) == 1 and pngs[0].stat().st_size > 10_000


@pytest.mark.parametrize("master", MASTERS)
def test_a_run_whose_stroke_hardly_moves_gets_the_note_not_percentages(built, tmp_path, capsys, master):
    """0.06 s: 10 ms after the settling time, in which the stroke moves 0.4 um; the old output
    began "peak 10966 % of the 0.000 mm stroke"."""
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "0.06", "--master", master,
               "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0
    lines = out.splitlines()
    assert lines[1].startswith("note: after the 50 ms settling time the stroke moves only"), out
    assert not re.search(r"\d\s*%", out) and " um" in lines[1], out


def test_a_long_enough_run_prints_the_figures_and_the_last_part(built, tmp_path, capsys):
    rc = main(["run", str(built["ssp"] / "Sine0p5Hz.ssp"), "--stop-time", "4", "--master", "cores",
               "--out", str(tmp_path), "--quiet", "--no-plot"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "self-sensing error d_hat - d after the 50 ms settling time, in % of the" in out
    late = [line for line in out.splitlines() if line.startswith("in the last 25 % of the run")]
    assert len(late) == 1 and "stroke range there" in late[0]
    assert "note:" not in out
