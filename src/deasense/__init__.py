"""deasense: self-sensing dielectric elastomer actuators as FMI co-simulation components.

The package is layered: the cores (plant, amplifier, estimator and their parts)
are plain Python with no FMI inside and use only the standard library, so they
can run inside the FMUs; ``deasense.fmi`` holds the thin pythonfmu adapters;
``deasense.system``, ``deasense.runner`` and ``deasense.cli`` sit on top.
"""

__version__ = "0.1.0"
