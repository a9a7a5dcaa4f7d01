"""`deasense reproduce --quick`: every figure and table code path on short runs (< 1 min)."""
from __future__ import annotations

import json

from deasense.cli import main


def test_reproduce_quick_writes_the_report(built, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--quick", "--workers", "2"]) == 0
    rep = json.loads((out / "report.json").read_text())
    md = (out / "report.md").read_text()
    # Tables II / III: all 15 cells, each with the paper's number beside it
    for t in ("table_II", "table_III"):
        assert sorted(rep[t]) == ["0.5", "1.0", "2.0"] and all(len(r) == 5 for r in rep[t].values())
        assert all(v is not None and v > 0 for r in rep[t].values() for v in r)
    assert "1.91" in md and "18.52" in md                 # paper cells (Tables II, III, 1 Hz, 1 kHz)
    # Table IV: paper, default, noise-free, every non-ideality, the paper device and the device
    # with each of its mechanisms off; verdicts with numbers
    assert set(rep["table_IV"]) == {"default", "noise_free", "thinning", "visco_C", "drift", "phase_lag",
                                    "paper_device", "paper_device_no_drift", "paper_device_no_visco",
                                    "paper_device_no_noise", "thinning_best", "visco_C_best",
                                    "drift_best", "phase_lag_best", "paper_device_best"}
    assert set(rep["best_per_device"]) == {"thinning", "visco_C", "drift", "phase_lag", "paper_device"}
    assert set(rep["paper_device"]["verdicts"]) == set(rep["paper_device"]["rows"])
    assert "## The paper device" in md
    assert "-0.66 / 1.40 / 1.86" in md
    assert len(rep["verdicts"]) >= 12
    assert all(v["verdict"] in ("reproduced", "partly", "not") and v["number"] for v in rep["verdicts"])
    # every figure exists, is a PNG and is linked from the report
    names = [f for f, _ in rep["figures"]]
    for must in ("fig03_static_C.png", "fig09_models_by_fe.png", "fig10_rc_by_fm.png",
                 "fig11_calibration.png", "fig12_square.png", "fig13_sweep_2Hz.png",
                 "fig14_sweep_10Hz.png", "fig15_pure_capacitor.png", "fig16_comb.png",
                 "stroke_amplitude.png", "table_iv_nonideal.png"):
        assert must in names
        assert (out / must).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({must})" in md
    assert "reproduced" in capsys.readouterr().out
