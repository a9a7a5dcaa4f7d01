"""The physics calibration map (estimator ``calib_map`` = 1): against the plant's
own C(d), the kernels against the reference function, the fit, refusals and state."""

import numpy as np
import pytest

from deasense.analysis.calibration_fit import calibration_map, fit_calibration, fit_physics_map
from deasense.core.errors import ParameterError
from deasense.core.estimator import SelfSensingEstimatorCore
from deasense.core.estimator.calibration import physics_map, polynomial, stroke
from deasense.core.plant.plant import DEAPlantCore, derived_constants


def _plant_constants():
    core = DEAPlantCore()
    k = derived_constants(core.params)
    return k["c0"], k["w"]


def test_physics_map_inverts_the_plants_capacitance():
    """With c_ref = C0 and a1 = w the map is the exact inverse of the plant's C(d) = C0 (1 + d^2/w^2)
    (the plant's own constants and its own capacitance function)."""
    from deasense.core.plant import membrane
    c0, w = _plant_constants()
    for d in np.linspace(0.0, 6e-3, 61):
        C = membrane.capacitance(float(d), c0, w)
        assert physics_map(C, c0, 0.0, w, 0.0, 0.0) == pytest.approx(d, abs=1e-15)
    # below the flat membrane the square root is clipped at 0, not NaN
    assert physics_map(0.9 * c0, c0, 1e-4, w, 0.0, 0.0) == 1e-4


def test_stroke_dispatch_and_the_default_is_the_polynomial():
    args = (1.3e-10, 1.2e-10, 1e-3, 2e-3, -3e-3, 4e-3)
    assert stroke(*args) == polynomial(*args)
    assert stroke(*args, calib_map=1) == physics_map(*args)
    assert SelfSensingEstimatorCore().params["calib_map"] == 0


def _signals(n=3000, Ts=50e-6):
    """A series RC with a slowly rising C under 300 V + 100 V at 1 kHz (exact steady state per
    sample is not needed: the test compares the estimator with itself)."""
    t = np.arange(n) * Ts
    C = 1.1e-10 * (1 + 0.3 * t / t[-1])
    v = 300 + 100 * np.sin(2 * np.pi * 1000 * t)
    i = C * 100 * 2 * np.pi * 1000 * np.cos(2 * np.pi * 1000 * t) + 1e-8 * np.sin(7 * t)
    return v, i


@pytest.mark.parametrize("kw", [dict(post_filter=1), dict(post_filter=2), dict(post_filter=0),
                                dict(model=5), dict(model=3), dict(model=1),
                                dict(f_e=600.0, comb_fractional=1)])
def test_kernels_with_the_physics_map_equal_the_reference_function(kw):
    """Every kernel and post filter: C_hat bit-identical to the polynomial's run, d_hat
    physics_map(C_hat) to rounding (the kernels multiply by 1/c_ref, the function divides)."""
    cal = dict(c_ref=9e-11, calib_a0=-3e-5, calib_a1=5e-3, calib_a2=1e-4, calib_a3=-2e-5)
    v, i = _signals()
    a = SelfSensingEstimatorCore(**kw, **cal).process(v, i, t0=0.0, outputs=("C_hat", "d_hat"))
    b = SelfSensingEstimatorCore(**kw, **cal, calib_map=1).process(v, i, t0=0.0,
                                                                  outputs=("C_hat", "d_hat"))
    assert a["C_hat"] == b["C_hat"]
    ref = [physics_map(c, *cal.values()) for c in b["C_hat"]]
    assert b["d_hat"][1:] == pytest.approx(ref[1:], rel=1e-13, abs=0.0)
    assert b["d_hat"] != a["d_hat"]
    assert b["d_hat"][0] == pytest.approx(physics_map(SelfSensingEstimatorCore().params["C_init"], *cal.values()),
                                          rel=1e-13)


def test_calib_map_refusals():
    for bad in (2, -1, 0.5):
        with pytest.raises(ParameterError, match="calib_map"):
            SelfSensingEstimatorCore(calib_map=bad)


def test_state_round_trip_with_the_physics_map():
    v, i = _signals(1200)
    e = SelfSensingEstimatorCore(calib_map=1, c_ref=9e-11, calib_a1=5e-3)
    e.process(v[:500], i[:500], t0=0.0)
    st = e.get_state()
    first = e.process(v[500:], i[500:])
    e.set_state(st)
    again = e.process(v[500:], i[500:])
    assert first == again


def test_fit_physics_map_recovers_a_cone_with_a_constant_factor():
    """A constant factor on C_hat (model 2's forward-Euler bias) and a stroke offset are
    absorbed exactly: c_ref = k C0, a1 = w, a0 = the offset."""
    c0, w = _plant_constants()
    d = np.linspace(2.3e-3, 5.6e-3, 2000)
    C_hat = 0.9918 * c0 * (1 + d ** 2 / w ** 2)
    fit = fit_physics_map(C_hat, d + 2e-5)
    assert fit["calib_map"] == 1
    assert fit["c_ref"] == pytest.approx(0.9918 * c0, rel=1e-6)
    assert fit["calib_a1"] == pytest.approx(w, rel=1e-5)
    assert fit["calib_a0"] == pytest.approx(2e-5, abs=1e-8)
    assert fit["calib_a2"] == fit["calib_a3"] == 0.0
    assert np.max(np.abs(calibration_map(fit)(C_hat) - d - 2e-5)) < 1e-9
    # the cubic cannot: its residual on the same cone is tens of micrometres (the cubic's 0.6 %)
    cub = fit_calibration(C_hat, d)
    assert np.max(np.abs(calibration_map(cub)(C_hat) - d)) > 5e-6


def test_fit_physics_map_refusals():
    with pytest.raises(ParameterError):
        fit_physics_map([1e-10, 1.1e-10], [1e-3, 2e-3])
    with pytest.raises(ParameterError):
        fit_physics_map(np.linspace(1, 2, 10) * 1e-10, np.ones(9))
    with pytest.raises(ParameterError):
        fit_physics_map(np.linspace(1, 2, 10) * 1e-10, np.ones(10), order=4)
