"""Closed-loop position control on the self-sensed stroke: reference, feedforward, PID."""
from .controller import PositionControllerCore

__all__ = ["PositionControllerCore"]
