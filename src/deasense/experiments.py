"""The paper's self-sensing runs (Sec. IV.B, Fig. 11-14, Table IV) as named experiments.

Each experiment is a parameter set ``ssp/src/experiments/<name>.ssv`` (names
``component.variable``) bound on top of the base system ``ssp/src/DEASelfSensing.ssd``,
plus a stop time.  The validation runs also bind the calibration
``ssp/src/calibration.ssv`` written by ``deasense calibrate``.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    figure: str
    stop_time: float
    calibrated: bool            # binds calibration.ssv (the validation runs)
    paper_errors: tuple | None  # Table IV: mean, RMS, peak error in % of the stroke range


EXPERIMENTS = {
    e.name: e for e in (
        Experiment("Calibration", "Unipolar sine at 0.5 Hz (calibration run)", "Fig. 11",
                   8.0, False, (-0.12, 1.71, 1.74)),
        Experiment("SquareWave", "Filtered increasing-amplitude square wave", "Fig. 12",
                   8.0, True, (-0.66, 1.40, 1.86)),
        Experiment("Sweep0to2Hz", "Sinesweep from 0 to 2 Hz", "Fig. 13",
                   8.0, True, (-0.02, 1.17, 1.89)),
        Experiment("Sweep0to10Hz", "Sinesweep from 0 to 10 Hz", "Fig. 14",
                   8.0, True, (-0.18, 1.11, 1.73)),
    )
}

#: The experiment packed as the default system ssp/DEASelfSensing.ssp.
DEFAULT = "Sweep0to2Hz"

#: Table IV order of the paper.
VALIDATION = ("Calibration", "Sweep0to2Hz", "Sweep0to10Hz", "SquareWave")
