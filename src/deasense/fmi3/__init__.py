"""Thin pythonfmu3 (FMI 3.0 co-simulation) adapters over the cores (see :mod:`.base`).

Built by :mod:`.build` (``python -m deasense.fmi3.build``) into ``fmus/fmi3/``.
"""
