"""The paper's self-sensing runs (Sec. IV.B, Fig. 11-14, Table IV) as named experiments.

Each experiment is a parameter set ``experiments/<name>.ssv`` of the shipped sources (names
``component.variable``) bound on top of the base system ``DEASelfSensing.ssd``,
plus a stop time.  The validation runs also bind the calibration
``calibration.ssv`` written by ``deasense calibrate``.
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
    ssd: str = "DEASelfSensing"  # the base system <ssd>.ssd of the sources


EXPERIMENTS = {
    e.name: e for e in (
        Experiment("Calibration", "Unipolar sine at 0.5 Hz, calibration run (uncalibrated estimator)",
                   "Fig. 11", 10.0, False, None),
        Experiment("Sine0p5Hz", "Sinewave at 0.5 Hz", "Fig. 11", 10.0, True, (-0.12, 1.71, 1.74)),
        Experiment("Sweep0to2Hz", "Sinesweep from 0 to 2 Hz", "Fig. 13", 20.0, True,
                   (-0.02, 1.17, 1.89)),
        Experiment("Sweep0to10Hz", "Sinesweep from 0 to 10 Hz", "Fig. 14", 20.0, True,
                   (-0.18, 1.11, 1.73)),
        Experiment("SquareWave", "Increasing square wave", "Fig. 12", 10.0, True,
                   (-0.66, 1.40, 1.86)),
        # Sec. IV.A, Fig. 7: linear stage 5 mm, 300 V + 100 V sensing sine; select the run with
        # plant.stage_freq, amplifier.sense_freq, estimator.f_e, estimator.model (SENSING_BENCH).
        Experiment("SensingBench", "Sensing bench: linear stage 5 mm, 300 V bias + 100 V sensing sine",
                   "Fig. 7-10", 2.0, False, None),
    )
}

#: Closed-loop position control: the PositionController on the self-sensed stroke
#: and, for comparison, on the true stroke; each has its own base SSD (four components).
CLOSED_LOOP = {
    e.name: e for e in (
        Experiment("ClosedLoop", "Closed-loop position control on the self-sensed stroke",
                   "docs/CONTROL.md", 4.1, True, None, ssd="ClosedLoop"),
        Experiment("ClosedLoopSensor", "Closed-loop position control on the true stroke",
                   "docs/CONTROL.md", 4.1, True, None, ssd="ClosedLoopSensor"),
    )
}

#: Systems around the one-FMU self-sensing actuator (its own base SSD).  The calibration's
#: estimator.* parameters go to the component whose FMU holds the estimator
#: (:func:`deasense.cosim.packaging.compose_ssd`).  Not in :data:`SYSTEMS`: what iterates over
#: those expects the three-FMU components (plant, amplifier, estimator).
ACTUATOR = {
    e.name: e for e in (
        Experiment("ActuatorWithLoad", "Self-sensing actuator against a spring load with a load step",
                   "docs/studies/actuator_load.md", 10.0, True, None, ssd="ActuatorWithLoad"),
    )
}

#: The systems of the three-FMU self-sensing chain by name (packed by
#: :mod:`deasense.cosim.packaging`, with :data:`ACTUATOR`).
SYSTEMS = {**EXPERIMENTS, **CLOSED_LOOP}

#: The experiment packed as the default system ssp/DEASelfSensing.ssp.
DEFAULT = "Sweep0to2Hz"

#: Table IV order of the paper.  The 0.5 Hz sine row is a fresh run of the calibration
#: waveform with another noise seed, evaluated with the calibration fitted on the first.
VALIDATION = ("Sine0p5Hz", "Sweep0to2Hz", "Sweep0to10Hz", "SquareWave")

#: The measurement noise switched off (the calibration, filters and delays unchanged): what
#: is left of the self-sensing error is the estimator's systematic part, the calibration map
#: and the filter delay (the noise-free pass of ``deasense table`` and the studies).
NOISE_FREE = {"amplifier.v_noise": 0.0, "amplifier.i_noise": 0.0}

#: The sensing bench grid of Sec. IV.A (Tables II, III; Fig. 9, 10): mechanical (stage)
#: frequencies and sensing frequencies [Hz].
BENCH_MECHANICAL = (0.5, 1.0, 2.0)
BENCH_SENSING = (200.0, 400.0, 600.0, 800.0, 1000.0)


def bench_parameters(stage_freq: float, sense_freq: float, model: int = 2) -> dict:
    """``component.variable`` overrides of ssp/SensingBench.ssp selecting one bench run."""
    return {"plant.stage_freq": stage_freq, "amplifier.sense_freq": sense_freq,
            "estimator.f_e": sense_freq, "estimator.model": model}
