"""The project folder: where the commands find the FMUs and SSPs, and where the shipped
sources of the systems are.

A project folder holds what ``deasense build`` writes::

    <root>/fmus/*.fmu            FMI 2.0 co-simulation FMUs
    <root>/fmus/fmi3/*.fmu       the same as FMI 3.0
    <root>/ssp/*.ssp, *.ssv      the systems of the paper's runs, packed with those FMUs
    <root>/ssp/src/*.ssv         calibrations written by ``deasense calibrate`` in this folder

The SSD and SSV sources (the systems, each experiment's parameter set, the shipped
calibrations) are package data (``deasense/data/ssp``), so an installed package builds and
runs anywhere.  A calibration written in a project folder shadows the shipped one of the same
name; in the checkout (an editable install) ``deasense calibrate`` rewrites the shipped file
itself, which is how a developer re-stamps it.

The root is, in this order: the folder given with ``--root`` (:func:`use_root`),
``$DEASENSE_ROOT``, the current folder when it holds ``fmus/`` or ``ssp/``, the checkout this
package lives in (an editable install), else the current folder.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

#: the package's shipped SSD/SSV sources
SOURCES = Path(__file__).resolve().parents[1] / "data" / "ssp"
#: the checkout an editable install lives in (None for an installed package)
CHECKOUT = (lambda c: c if (c / "build_fmus.py").is_file() and (c / "src" / "deasense").is_dir()
            else None)(Path(__file__).resolve().parents[3])

_explicit: Path | None = None


def use_root(root: str | os.PathLike | None) -> None:
    """Make ``root`` the project folder of this process and of the worker processes it starts
    (``--root``: it also sets ``$DEASENSE_ROOT``); None: the default rules."""
    global _explicit
    _explicit = None if root is None else Path(root).resolve()
    if _explicit is not None:
        os.environ["DEASENSE_ROOT"] = str(_explicit)


def find_root() -> Path:
    """The project folder by the rules of the module docstring."""
    if _explicit is not None:
        return _explicit
    if os.environ.get("DEASENSE_ROOT"):
        return Path(os.environ["DEASENSE_ROOT"]).resolve()
    cwd = Path.cwd()
    if (cwd / "fmus").is_dir() or (cwd / "ssp").is_dir() or CHECKOUT is None:
        return cwd
    return CHECKOUT


@dataclass(frozen=True)
class Project:
    """The folders of one project root."""

    root: Path

    @property
    def fmu_dir(self) -> Path:
        """``<root>/fmus``: the FMI 2.0 FMUs."""
        return self.root / "fmus"

    @property
    def fmi3_dir(self) -> Path:
        """``<root>/fmus/fmi3``: the FMI 3.0 FMUs."""
        return self.fmu_dir / "fmi3"

    @property
    def ssp_dir(self) -> Path:
        """``<root>/ssp``: the packed systems."""
        return self.root / "ssp"

    @property
    def is_checkout(self) -> bool:
        """True for the checkout of an editable install (its calibrations are the shipped ones)."""
        return CHECKOUT is not None and self.root == CHECKOUT

    @property
    def local_sources(self) -> Path:
        """Where ``deasense calibrate`` writes in this folder: the shipped sources in the
        checkout, ``<root>/ssp/src`` elsewhere."""
        return SOURCES if self.is_checkout else self.ssp_dir / "src"

    def source(self, name: str) -> Path:
        """The SSD/SSV source ``name`` (e.g. ``"calibration.ssv"``, ``"experiments/Sine0p5Hz.ssv"``):
        this folder's own if it has one, else the shipped one."""
        local = self.local_sources / name
        return local if local.is_file() else SOURCES / name

    def ssp(self, name: str) -> Path:
        """``<root>/ssp/<name>.ssp``."""
        return self.ssp_dir / f"{name}.ssp"

    def display(self, path: Path) -> str:
        """``path`` relative to the root where it lies inside it (for messages)."""
        path = Path(path)
        try:
            return str(path.resolve().relative_to(self.root))
        except ValueError:
            return str(path)


def current() -> Project:
    """The project of this process (:func:`find_root`)."""
    return Project(find_root())
