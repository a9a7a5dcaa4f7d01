"""The stroke observer inside the estimator (observer; deasense.core.estimator.stroke_observer):
only d_hat changes, its state round-trips, a bad state and the combinations it cannot run are
refused in one line, the map's general slope (Newton on its argument) agrees with the cone's
closed form.  Its estimate of a membrane's stroke is checked against a lumped membrane
integrated by solve_ivp in tests/analysis/test_stroke_observer_fit.py."""
import numpy as np
import pytest

from deasense.core.errors import ParameterError
from deasense.core.estimator import SelfSensingEstimatorCore as Core
from estimator_signals import ramp_signals

TS = 50e-6
#: the physics map of the cone (the ideal device's Best.ssv)
MAP = dict(model=5, c_ref=8.41e-11, calib_a0=-2.2e-6, calib_a1=5.0e-3, calib_map=1)
#: mechanics of the size the calibration run identifies (the plant's stroke in mm about 3.8)
MECH = dict(observer=1, obs_m=4e-3, obs_c=0.61, obs_r0=0.0236, obs_r1=-0.0204, obs_r2=0.0237,
            obs_r3=0.0354, obs_r4=0.0087, obs_r5=-0.0027, obs_r6=-0.0008, obs_r7=0.0003,
            obs_bv=3.0e5, obs_tau_v=0.05, obs_d0=3.8e-3)


def test_only_d_hat_changes_and_not_before_the_start():
    v, i = ramp_signals()
    out = ("C_hat", "Rs_hat", "d_hat", "excited")
    plain = Core(**MAP).process(v, i, t0=0.0, outputs=out)
    observed = Core(**MAP, **MECH).process(v, i, t0=0.0, outputs=out)
    assert observed["C_hat"] == plain["C_hat"] and observed["Rs_hat"] == plain["Rs_hat"]
    # until obs_start (10 ms = 200 samples) d_hat is the chain's; the observer starts there
    assert observed["d_hat"][:200] == plain["d_hat"][:200]
    assert observed["d_hat"][200] != plain["d_hat"][200]
    assert np.max(np.abs(np.subtract(observed["d_hat"], plain["d_hat"]))) > 1e-7
    assert np.all(np.isfinite(observed["d_hat"]))


def test_off_it_changes_nothing():
    v, i = ramp_signals()
    plain = Core(**MAP).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    assert Core(**MAP, **dict(MECH, observer=0)).process(
        v, i, t0=0.0, outputs=("d_hat",))["d_hat"] == plain


def test_state_round_trip_and_refusals():
    v, i = ramp_signals()
    p = dict(MAP, **MECH)
    whole = Core(**p).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    for cut in (3333, 3340):             # inside a sensing period and at its start
        a = Core(**p)
        a.process(v[:cut], i[:cut], t0=0.0, outputs=())
        b = Core(**p)
        b.set_state(a.get_state())
        assert b.process(v[cut:], i[cut:], outputs=("d_hat",))["d_hat"] == whole[cut:]
    st = a.get_state()
    good = list(st["kernel"]["stroke_observer"])
    for bad in (good[:-1], [good[0], 20.0, *good[2:]], [good[0], 1.5, *good[2:]],
                [*good[:3], float("nan"), *good[4:]]):
        st["kernel"]["stroke_observer"] = bad
        with pytest.raises(ParameterError, match="stroke_observer"):
            a.set_state(st)
    assert "stroke_observer" not in Core(**MAP).get_state()["kernel"]


@pytest.mark.parametrize("bad, name", [
    (dict(obs_tau_v=1e-5), "obs_tau_v"),
    (dict(calib_a1=0.0), "calib_a1"),
    (dict(obs_m=0.0), "obs_m"),
])
def test_combinations_it_cannot_run_are_refused_in_one_line(bad, name):
    with pytest.raises(ParameterError) as err:
        Core(**{**MAP, **MECH, **bad})
    assert name in str(err.value) and "\n" not in str(err.value)


def test_the_maps_slope_by_newton_is_the_cones_closed_form():
    """A physics map with a vanishing a2 takes the general path (the map's argument tracked by
    Newton steps): the same stroke as the cone's closed form, to rounding."""
    v, i = ramp_signals()
    cone = Core(**MAP, **MECH).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    general = Core(**dict(MAP, calib_a2=1e-300), **MECH).process(
        v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    np.testing.assert_allclose(general, cone, rtol=0.0, atol=1e-12)


def test_the_cubic_map_runs_and_stays_finite():
    """The paper's cubic (calib_map 0): C = c_ref (1 + x), the slope through the cubic's
    argument; the observer starts and follows the chain."""
    v, i = ramp_signals()
    cubic = dict(model=5, c_ref=1.2e-10, calib_a0=3.3e-3, calib_a1=5.6e-3, calib_a2=-4.3e-3,
                 calib_a3=3.0e-3, calib_map=0)
    plain = np.array(Core(**cubic).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"])
    obs = np.array(Core(**cubic, **MECH).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"])
    assert np.all(np.isfinite(obs)) and np.any(obs != plain)


def test_a_covariance_that_lost_its_sign_starts_the_observer_again():
    """A state whose covariance is negative (as rounding could leave it) is not divided by:
    the next correction starts the observer again at the chain's stroke, no exception."""
    v, i = ramp_signals()
    p = dict(MAP, **MECH)
    a = Core(**p)
    a.process(v[:3339], i[:3339], t0=0.0, outputs=())
    st = a.get_state()
    obs = list(st["kernel"]["stroke_observer"])
    assert obs[1] == 19                   # the next sample ends a sensing period
    obs[8:11] = [-1.0, 0.0, 0.0]          # P11, P12, P22
    st["kernel"]["stroke_observer"] = obs
    a.set_state(st)
    a.process(v[3339:3340], i[3339:3340], outputs=())
    after = a.get_state()["kernel"]["stroke_observer"]
    assert after[8:11] == [MECH.get("obs_noise", 31.6e-6) ** 2, 0.0, 0.01 ** 2]
    assert np.isfinite(a.d_hat) and after[3] == a.d_hat
