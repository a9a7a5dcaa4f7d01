"""Reference RLS with forgetting, eqs. (12)-(13), for the tests.

The estimator's kernels inline this arithmetic (same operation order, so bit-identical:
``tests/core/test_estimator_references.py``); this class is the readable form, checked
itself against batch least squares (``tests/core/test_rls.py``).  The two forms, plain
eq. (12) and bounded covariance, are described in :mod:`deasense.core.estimator.rls`.
"""
from __future__ import annotations

from deasense.core.errors import ParameterError
from deasense.core.estimator.rls import FORM_BOUNDED, FORMS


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
