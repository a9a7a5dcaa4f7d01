"""The self-sensing actuator: amplifier, plant and estimator cores in one core (one FMU)."""
from .actuator import SelfSensingActuatorCore

__all__ = ["SelfSensingActuatorCore"]
