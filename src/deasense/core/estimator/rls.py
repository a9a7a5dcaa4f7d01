"""Recursive least squares with forgetting, eqs. (12)-(13) of the paper.

Scalar float code for parameter vectors of size n = 1, 2 and 3: the covariance
is held as the individual entries of its upper triangle, so there is no list
or numpy on the per-sample path (this module runs inside the FMU, standard
library only).  The estimator core inlines the same arithmetic in its
per-model kernels; this class is the readable reference, used by the tests and
offline tools, and the two are checked against each other.

Two forms, selected by ``form``:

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
    of :mod:`deasense.core.estimator.models`, |phi|^2 <~ 1e5 and p_max ~ 1e4, so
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
estimator uses the scaled regressions of :mod:`deasense.core.estimator.models` (volts and
O(1) parameters), for which p0 = 1e4 is "large" (no prior) and p_max = p0.
"""
from __future__ import annotations

from ..errors import ParameterError

FORM_PLAIN = 0
FORM_BOUNDED = 1
FORMS = {FORM_PLAIN: "plain eq. (12)", FORM_BOUNDED: "bounded covariance (robust)"}


class RLS:
    """RLS estimator of an n-vector theta in y_k = phi_k' theta_k (eq. (8)).

    ``theta0``: initial estimate (length n); the initial covariance is
    ``p0`` times the identity.  ``mu``: forgetting factor, 0 < mu <= 1 (13).
    ``update(y, phi1[, phi2[, phi3]])`` returns the a-priori prediction error
    e = y - phi' theta_{k-1}.
    """

    def __init__(self, n: int, mu: float = 0.7, theta0=None, p0: float = 1e4,
                 form: int = FORM_BOUNDED, p_max: float | None = None):
        if n not in (1, 2, 3):
            raise ParameterError(f"RLS size n = {n!r} must be 1, 2 or 3")
        if not (0.0 < mu <= 1.0):
            raise ParameterError(f"parameter mu = {mu!r} must satisfy 0 < mu <= 1")
        if not p0 > 0.0:
            raise ParameterError(f"parameter p0 = {p0!r} must be positive")
        if form not in FORMS:
            raise ParameterError(f"parameter rls_form = {form!r} must be one of {sorted(FORMS)}")
        self.n = n
        self.mu = float(mu)
        self.p0 = float(p0)
        self.form = form
        self.p_max = float(p0 if p_max is None else p_max)
        if not self.p_max > 0.0:
            raise ParameterError(f"parameter p_max = {p_max!r} must be positive")
        theta0 = [0.0] * n if theta0 is None else [float(x) for x in theta0]
        if len(theta0) != n:
            raise ParameterError(f"theta0 has {len(theta0)} entries, expected {n}")
        self._theta0 = theta0
        self.update = (self._update1, self._update2, self._update3)[n - 1]
        self.reset()

    def reset(self) -> None:
        """theta = theta0, P = p0 I."""
        self.t1, self.t2, self.t3 = (self._theta0 + [0.0, 0.0])[:3]
        self._reset_p()
        self.n_reset = 0

    def _reset_p(self) -> None:
        p0 = self.p0
        self.P11 = self.P22 = self.P33 = p0
        self.P12 = self.P13 = self.P23 = 0.0

    @property
    def theta(self) -> tuple:
        return (self.t1, self.t2, self.t3)[: self.n]

    @property
    def P(self) -> list:
        """The full (symmetric) covariance as a list of rows."""
        full = [[self.P11, self.P12, self.P13],
                [self.P12, self.P22, self.P23],
                [self.P13, self.P23, self.P33]]
        return [row[: self.n] for row in full[: self.n]]

    def trace(self) -> float:
        return (self.P11, self.P11 + self.P22, self.P11 + self.P22 + self.P33)[self.n - 1]

    # The three updates are written out per size: generic loops over lists cost
    # several times more per sample in CPython than the unrolled arithmetic.

    def _update1(self, y, p1, p2=0.0, p3=0.0):
        P11 = self.P11
        g1 = P11 * p1
        e = y - self.t1 * p1
        s = 1.0 / (1.0 + p1 * g1)
        t1 = self.t1 + g1 * e * s
        P11 = (P11 - g1 * g1 * s) * (1.0 / self.mu)
        if self.form == FORM_BOUNDED:
            if P11 > self.p_max:
                P11 = self.p_max
            if not P11 > 0.0:
                P11 = self.p0
        elif not P11 > 0.0:            # plain form: positive definiteness lost (cancellation)
            P11 = self.p0
            self.n_reset += 1
        chk = t1 + P11
        if chk - chk != 0.0:           # NaN or inf somewhere: discard the update
            self._reset_p()
            self.n_reset += 1
            return e
        self.t1, self.P11 = t1, P11
        return e

    def _update2(self, y, p1, p2, p3=0.0):
        P11, P12, P22 = self.P11, self.P12, self.P22
        g1 = P11 * p1 + P12 * p2
        g2 = P12 * p1 + P22 * p2
        e = y - (self.t1 * p1 + self.t2 * p2)
        s = 1.0 / (1.0 + p1 * g1 + p2 * g2)
        k = e * s
        t1 = self.t1 + g1 * k
        t2 = self.t2 + g2 * k
        imu = 1.0 / self.mu
        P11 = (P11 - g1 * g1 * s) * imu
        P12 = (P12 - g1 * g2 * s) * imu
        P22 = (P22 - g2 * g2 * s) * imu
        if self.form == FORM_BOUNDED:
            tr = P11 + P22
            lim = 2.0 * self.p_max
            if tr > lim:
                f = lim / tr
                P11 *= f
                P12 *= f
                P22 *= f
            if not (P11 > 0.0 and P11 * P22 > P12 * P12):
                P11, P12, P22 = self.p0, 0.0, self.p0
        elif not (P11 > 0.0 and P11 * P22 > P12 * P12):
            P11, P12, P22 = self.p0, 0.0, self.p0
            self.n_reset += 1
        chk = t1 + t2 + P11 + P22
        if chk - chk != 0.0:
            self._reset_p()
            self.n_reset += 1
            return e
        self.t1, self.t2 = t1, t2
        self.P11, self.P12, self.P22 = P11, P12, P22
        return e

    def _update3(self, y, p1, p2, p3):
        P11, P12, P13, P22, P23, P33 = self.P11, self.P12, self.P13, self.P22, self.P23, self.P33
        g1 = P11 * p1 + P12 * p2 + P13 * p3
        g2 = P12 * p1 + P22 * p2 + P23 * p3
        g3 = P13 * p1 + P23 * p2 + P33 * p3
        e = y - (self.t1 * p1 + self.t2 * p2 + self.t3 * p3)
        s = 1.0 / (1.0 + p1 * g1 + p2 * g2 + p3 * g3)
        k = e * s
        t1 = self.t1 + g1 * k
        t2 = self.t2 + g2 * k
        t3 = self.t3 + g3 * k
        imu = 1.0 / self.mu
        P11 = (P11 - g1 * g1 * s) * imu
        P12 = (P12 - g1 * g2 * s) * imu
        P13 = (P13 - g1 * g3 * s) * imu
        P22 = (P22 - g2 * g2 * s) * imu
        P23 = (P23 - g2 * g3 * s) * imu
        P33 = (P33 - g3 * g3 * s) * imu
        if self.form == FORM_BOUNDED:
            tr = P11 + P22 + P33
            lim = 3.0 * self.p_max
            if tr > lim:
                f = lim / tr
                P11 *= f; P12 *= f; P13 *= f; P22 *= f; P23 *= f; P33 *= f
            if not pd3(P11, P12, P13, P22, P23, P33):
                P11 = P22 = P33 = self.p0
                P12 = P13 = P23 = 0.0
        elif not pd3(P11, P12, P13, P22, P23, P33):
            P11 = P22 = P33 = self.p0
            P12 = P13 = P23 = 0.0
            self.n_reset += 1
        chk = t1 + t2 + t3 + P11 + P22 + P33
        if chk - chk != 0.0:
            self._reset_p()
            self.n_reset += 1
            return e
        self.t1, self.t2, self.t3 = t1, t2, t3
        self.P11, self.P12, self.P13, self.P22, self.P23, self.P33 = P11, P12, P13, P22, P23, P33
        return e

    _KEYS = ("t1", "t2", "t3", "P11", "P12", "P13", "P22", "P23", "P33", "n_reset")

    def get_state(self) -> dict:
        return {k: getattr(self, k) for k in self._KEYS}

    def set_state(self, state: dict) -> None:
        for k in self._KEYS:
            setattr(self, k, int(state[k]) if k == "n_reset" else float(state[k]))


def pd3(P11, P12, P13, P22, P23, P33) -> bool:
    """Sylvester's criterion for a symmetric 3x3 matrix given by its upper triangle."""
    m2 = P11 * P22 - P12 * P12
    det = P11 * (P22 * P33 - P23 * P23) - P12 * (P12 * P33 - P23 * P13) + P13 * (P12 * P23 - P22 * P13)
    return P11 > 0.0 and m2 > 0.0 and det > 0.0
