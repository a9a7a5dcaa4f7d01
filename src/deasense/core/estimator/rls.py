"""Recursive least squares with forgetting, eqs. (12)-(13) of the paper.

The estimator's kernels (:mod:`.full_model`, :mod:`.rc_series`, :mod:`.capacitor`)
inline this update per regression size n = 1, 2, 3, the covariance held as the
individual entries of its upper triangle; the readable reference the tests compare them
with, bit for bit, is ``tests/references/rls.py``.  This module holds what the kernels
share with it: the two forms, selected by ``rls_form``:

``FORM_PLAIN`` (0)
    eq. (12) as printed::

        g = P phi,  s = 1 + phi' g,  e = y - phi' theta
        theta <- theta + g e / s
        P     <- (P - g g' / s) / mu

``FORM_BOUNDED`` (1), the numerically robust form
    the same update followed by a bound on the covariance:
    if trace(P) / n exceeds ``p_max`` the whole matrix is scaled down to
    trace(P) / n = p_max, and a (round-off) loss of positive definiteness
    resets P to p0 I.

    Why this is robust.  With mu < 1 and no excitation (phi = 0, e.g. the
    sensing injection switched off) eq. (12) gives P_k = P_0 / mu^k: with
    mu = 0.7 it grows by 1/0.7 per sample, reaches 1e15 after ~100 samples
    and overflows float64 after ~2000 ("covariance wind-up").  When the
    excitation comes back the gain g / s of a wound-up P is huge and the
    estimate jumps wildly (the classic RLS "burst"), and once P is inf the
    products inf * 0 make theta NaN.  Bounding trace(P) keeps every entry of
    P below n p_max (|P_ij| <= sqrt(P_ii P_jj) <= trace for a positive
    definite matrix), so P stays finite for ever and the first excited sample
    gets a gain no larger than that of a fresh start with P = p_max I.  The
    bound also keeps phi' P phi far below 1 / eps (with the scaled regressors
    of :mod:`.models`, |phi|^2 <~ 1e5 and p_max ~ 1e4, so
    phi' P phi <~ 1e9 << 4.5e15), which is the condition under which the
    subtraction P - g g' / s keeps P positive definite in float64; the
    leading-minor test catches what round-off still breaks.  Symmetry holds by
    construction because only the upper triangle is stored.  Under persistent
    excitation P settles at ~(1 - mu) (sum phi phi')^-1, orders of magnitude
    below p_max, and the bounded form is bit-for-bit the plain form.

Both forms share one last safety net: if an update produces a non-finite
theta or P (only the plain form can, after wind-up overflow), that update is
discarded, P is reset to p0 I and ``n_reset`` counts it, so an estimate never
becomes NaN or inf.  The plain form also resets P to p0 I (and counts it) when
an update leaves P not positive definite: after wind-up, or after one huge
sample (a current of 1e12 A gives phi' P phi ~ 1e36), P - g g' / s cancels to
0 or below, and P = 0 would freeze theta at a wrong value for ever; with the
reset the plain form starts afresh and recovers.  Under excitation P stays
positive definite, so this test never fires and the form is eq. (12) exactly.
(The estimator's excitation monitor, :mod:`deasense.core.estimator.excitation`,
also stops the RLS from updating at all during a gap, so neither form winds up
there.)

Units: theta, y and phi are whatever the caller's regression uses; the
estimator uses the scaled regressions of :mod:`.models` (volts and
O(1) parameters), for which p0 = 1e4 is "large" (no prior) and p_max = p0.
"""
from __future__ import annotations

FORM_PLAIN = 0
FORM_BOUNDED = 1
FORMS = {FORM_PLAIN: "plain eq. (12)", FORM_BOUNDED: "bounded covariance (robust)"}
