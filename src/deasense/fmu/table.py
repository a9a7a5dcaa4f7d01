"""The one table of the project's FMUs: model identifier, SSD component, core, description
and, for an FMU made of other FMUs' cores, its parts.

Everything that lists the FMUs (the builder, the entry modules generated into each FMU,
the in-process system, the SSP packaging, the CLI, the calibration fingerprint) reads
this table.  Standard library only: it is carried inside every FMU.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class FMUSpec:
    """One FMU of the project.

    Attributes
    ----------
    name : str
        modelIdentifier, also the file name ``fmus/<name>.fmu`` and the FMU class name.
    component : str
        the component's name in the project's SSD files (``../shared/INTERFACE.md``).
    core : str
        the core's folder under :mod:`deasense.core` (with those of ``parts``, the cores the
        FMU carries).
    core_class : str
        the core class exported by that folder.
    description : str
        the model description's ``description`` attribute.
    parts : tuple of str
        components of this table whose cores run inside this FMU's core (the self-sensing
        actuator holds the plant, amplifier and estimator); empty for an FMU of one core.
    """

    name: str
    component: str
    core: str
    core_class: str
    description: str
    parts: tuple[str, ...] = ()

    @property
    def cores(self) -> tuple[str, ...]:
        """The core folders the FMU carries: its own, then those of its parts."""
        return (self.core,) + tuple(BY_COMPONENT[c].core for c in self.parts)

    def load_core(self, package: str | None = None):
        """The core class, imported from ``<package>.core.<core>`` (default: this package)."""
        root = package or __name__.rsplit(".", 2)[0]
        return getattr(importlib.import_module(f"{root}.core.{self.core}"), self.core_class)


FMUS: tuple[FMUSpec, ...] = (
    FMUSpec("DEAPlant", "plant", "plant", "DEAPlantCore",
            "Circular out-of-plane dielectric elastomer actuator biased by a negative-rate "
            "bistable spring and a linear spring: membrane electro-mechanics and the RC "
            "circuit of eq. (3) with C(d), Rs(d), Rl(d) (Rizzello et al., Sec. II)."),
    FMUSpec("Amplifier", "amplifier", "amplifier", "AmplifierCore",
            "High-voltage amplifier with sensing injection (Trek 610E-like limits) and the "
            "voltage/current measurement chain: noise, anti-alias filter, ADC quantization."),
    FMUSpec("SelfSensingEstimator", "estimator", "estimator", "SelfSensingEstimatorCore",
            "Self-sensing estimator of Rizzello et al., Sec. III: RLS on the DEA "
            "electrical model, prefilter F(z), comb/notch post filter and the "
            "C -> d calibration polynomial."),
    FMUSpec("PositionController", "controller", "controller", "PositionControllerCore",
            "Sensorless closed-loop position control of the DEA on the self-sensed stroke: "
            "reference profiles, feedforward of the plant's static voltage-stroke map, PID "
            "with filtered derivative, anti-windup and rate limit against the amplifier's range."),
    FMUSpec("SelfSensingActuator", "actuator", "actuator", "SelfSensingActuatorCore",
            "The self-sensing DEA as one drop-in actuator: the DEAPlant, Amplifier and "
            "SelfSensingEstimator cores coupled as in ssp/DEASelfSensing.ssp, stepped at the "
            "inner step h_int (50 us) within any communication step that is a whole multiple of "
            "it; every parameter of the three under its SSP name (plant.C10, amplifier.waveform, "
            "estimator.mu, ...); inputs v_ref (actuation command) and F_ext (mechanical port: "
            "external force on the inner frame, positive out of plane).",
            parts=("amplifier", "plant", "estimator")),
    FMUSpec("SpringLoad", "load", "load", "SpringLoadCore",
            "Mechanical load on the actuator's port: preload, linear spring and viscous damper "
            "acting on the stroke; output F, the force on the actuator, positive out of plane "
            "(connect it to F_ext)."),
)

#: modelIdentifier -> FMUSpec
BY_NAME = {f.name: f for f in FMUS}

#: SSD component name -> FMUSpec
BY_COMPONENT = {f.component: f for f in FMUS}

#: DefaultExperiment stop time: 1000 steps of 50 us, so that `fmpy simulate` keeps the 50 us
#: step (it widens the output interval until a run has at most 1000 steps).
STOP_TIME = 0.05
