"""A mechanical load for the actuator's port: preload, spring and damper."""
from .load import SpringLoadCore

__all__ = ["SpringLoadCore"]
