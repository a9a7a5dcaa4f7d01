"""The ``deasense`` command line (:mod:`deasense.cli.main`)."""
from .main import main

__all__ = ["main"]
