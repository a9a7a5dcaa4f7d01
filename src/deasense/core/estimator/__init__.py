"""The self-sensing estimator (Sec. III): the facade :class:`SelfSensingEstimatorCore`.

Its modules, one concept each: :mod:`.estimator` (the facade), :mod:`.parameters`
(declarations and combination checks), the RLS kernels :mod:`.full_model` (model 1),
:mod:`.rc_series` (models 2, 5) and :mod:`.capacitor` (models 3, 4) with what they share
(:mod:`.kernel_common`), :mod:`.excitation` (the excitation monitor), :mod:`.post_filter`
and :mod:`.comb_kalman` (the post filters), :mod:`.charge` (the charge fusion),
:mod:`.calibration` (the calibration maps), :mod:`.models` (the regressions), :mod:`.rls`
(the RLS forms) and :mod:`.filters` (comb length, notch coefficients, fractional comb).
Every module of this folder rides in the estimator FMU.
"""
from .estimator import SelfSensingEstimatorCore

__all__ = ["SelfSensingEstimatorCore"]
