"""Thin pythonfmu adapters over the cores (see :mod:`.base`)."""
