"""The viscoelastic-aware map's calibration (deasense.analysis.calibration_fit): the vectorised
static capacitance is the estimator's recursion, and (visco_k, visco_tau) are identified from a
calibration-like run whose C relaxes as a continuous-time first-order model says."""
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from deasense.analysis.calibration_fit import fit_map, fit_viscoelastic_map, static_capacitance
from deasense.core.estimator.viscoelastic_map import viscoelastic_map

sys.path.insert(0, str(Path(__file__).parents[1] / "core"))
from test_estimator_viscoelastic_map import TS, _measured  # noqa: E402

K, TAU = -0.045, 0.05


def _run(n=200000):
    """A 10 s calibration-like run: five smooth snaps up and down between 102 and 180 pF, the
    stroke a cubic of the static C, the measured C relaxing with (K, TAU)."""
    t = np.arange(n) * TS
    ph = (t % 2.0) / 2.0
    x = np.clip((ph - 0.2) / 0.02, 0, 1) - np.clip((ph - 0.7) / 0.02, 0, 1)
    cs = 1.02e-10 + 0.78e-10 * (3 * x ** 2 - 2 * x ** 3)
    u = cs / 1.2e-10 - 1.0
    d = 3.3e-3 + 5.6e-3 * u - 4.3e-3 * u ** 2 + 3.0e-3 * u ** 3
    return t, _measured(t, cs, K, TAU), d


def test_vectorised_static_capacitance_is_the_estimators_recursion():
    rng = np.random.default_rng(7)
    c = 1.1e-10 * (1.0 + 0.3 * np.cumsum(rng.standard_normal(5000)) / 70.0)
    p = dict(visco_k=K, visco_tau=TAU, T_s=TS, C_init=1e-10, c_ref=1e-10, calib_a0=0.0,
             calib_a1=1.0, calib_a2=0.0, calib_a3=0.0, calib_map=0, drift_track=0)
    core = SimpleNamespace(C_hat=0.0, d_hat=0.0, excited=1.0)
    it = iter(c)

    def kstep(t, h, v, i):
        core.C_hat = next(it)
        core.d_hat = core.C_hat / 1e-10 - 1.0
    step = viscoelastic_map(core, p, (kstep, dict, lambda st: None))[0]
    online = []
    for j in range(c.size):
        step(j * TS, TS, 0.0, 0.0)
        online.append((core.d_hat + 1.0) * 1e-10)   # the map: x = C_s / c_ref - 1
    np.testing.assert_allclose(static_capacitance(c, K, TAU, TS), online, rtol=1e-12)


def test_the_calibration_run_identifies_the_relaxation():
    t, c, d = _run()
    keep = t >= 0.05
    k, tau = fit_viscoelastic_map(c, d, keep, TS)
    assert k == pytest.approx(K, rel=0.03) and tau == pytest.approx(TAU, rel=0.05)
    fit, cs = fit_map(c, d, keep, 0, True, TS)
    assert (fit["visco_k"], fit["visco_tau"]) == (k, tau)
    plain, _ = fit_map(c, d, keep, 0, False, TS)
    assert "visco_k" not in plain
    resid = lambda f, x: np.max(np.abs(                                  # noqa: E731
        f["calib_a0"] + (x / f["c_ref"] - 1) * (f["calib_a1"] + (x / f["c_ref"] - 1) * (
            f["calib_a2"] + (x / f["c_ref"] - 1) * f["calib_a3"])) - d)[keep])
    assert resid(fit, cs) < 0.02 * resid(plain, c)
