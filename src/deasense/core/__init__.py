"""What runs inside the FMUs: the cores and their parts, standard library only.

Four cores, one per FMU: :mod:`.plant` (DEAPlant), :mod:`.amplifier` (Amplifier),
:mod:`.estimator` (SelfSensingEstimator) and :mod:`.controller` (PositionController).
Each FMU carries exactly its own core's folder plus :mod:`.errors` and :mod:`.params`
(:func:`deasense.fmu.build.runtime_files`); nothing here imports numpy, FMI or anything
outside the standard library (``tests/core/test_stdlib_only.py`` enforces it).
"""
