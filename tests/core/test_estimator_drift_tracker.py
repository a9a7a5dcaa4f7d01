"""The drift tracker inside the estimator (drift_track; deasense.core.estimator.drift_tracker):
only d_hat changes, its state round-trips, a bad state and the combinations it cannot run are
refused in one line.  Its tracking of a drifted map is checked against a lumped membrane in
tests/analysis/test_drift_tracker_fit.py."""
import numpy as np
import pytest

from deasense.core.errors import ParameterError
from deasense.core.estimator import SelfSensingEstimatorCore as Core
from estimator_signals import ramp_signals

TS = 50e-6
MAP = dict(c_ref=1.2e-10, calib_a0=3.3e-3, calib_a1=5.6e-3, calib_a2=-4.3e-3, calib_a3=3.0e-3,
           calib_map=0, visco_k=-0.04, visco_tau=0.05)
MECH = dict(drift_track=1, drift_m=4e-3, drift_c=0.6, drift_r0=0.015, drift_r1=0.07,
            drift_r2=-0.07, drift_r3=0.02, drift_r4=0.01, drift_r5=-0.006, drift_bv=2.5e5,
            drift_d0=2.5e-3, drift_c_well=1.28e-10, drift_ridge=1.5e-3)


def test_only_d_hat_and_the_drift_outputs_change():
    v, i = ramp_signals()
    out = ("C_hat", "Rs_hat", "d_hat", "drift_gain", "drift_offset")
    plain = Core(**MAP).process(v, i, t0=0.0, outputs=out)
    core = Core(**MAP, **MECH)
    tracked = core.process(v, i, t0=0.0, outputs=out)
    assert tracked["C_hat"] == plain["C_hat"] and tracked["Rs_hat"] == plain["Rs_hat"]
    # the first 20 ms (the map's warm-up) and one sensing period are untouched
    assert tracked["d_hat"][:420] == plain["d_hat"][:420]
    assert np.max(np.abs(np.subtract(tracked["d_hat"], plain["d_hat"]))) > 1e-7
    # the outputs are the tracker's estimates (0 without it), gamma and c_ref o
    assert set(plain["drift_gain"]) == set(plain["drift_offset"]) == {0.0}
    g, o = core.get_state()["kernel"]["drift_tracker"][4:6]
    assert (tracked["drift_gain"][-1], tracked["drift_offset"][-1]) == (g, MAP["c_ref"] * o)
    assert g != 0.0


def test_state_round_trip_and_refusals():
    v, i = ramp_signals()
    p = dict(MAP, **MECH)
    whole = Core(**p).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    a = Core(**p)
    a.process(v[:3333], i[:3333], t0=0.0, outputs=())
    b = Core(**p)
    b.set_state(a.get_state())
    assert (b.drift_gain, b.drift_offset) == (a.drift_gain, a.drift_offset)
    assert b.process(v[3333:], i[3333:], outputs=("d_hat",))["d_hat"] == whole[3333:]
    st = a.get_state()
    st["kernel"]["drift_tracker"] = st["kernel"]["drift_tracker"][:-1]
    with pytest.raises(ParameterError, match="drift_tracker"):
        a.set_state(st)
    assert "drift_tracker" not in Core(**MAP).get_state()["kernel"]


@pytest.mark.parametrize("bad, name", [
    (dict(visco_tau=0.0), "visco_tau"),
    (dict(calib_map=1), "calib_map"),
    (dict(drift_fc=300.0), "drift_fc"),
])
def test_combinations_it_cannot_run_are_refused_in_one_line(bad, name):
    with pytest.raises(ParameterError) as err:
        Core(**{**MAP, **MECH, **bad})
    assert name in str(err.value) and "\n" not in str(err.value)


def test_without_identified_mechanics_it_changes_nothing():
    """drift_c_well at its default (0): no period enters the fit, d_hat is the map's."""
    v, i = ramp_signals()
    plain = Core(**MAP).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"]
    assert Core(**MAP, drift_track=1).process(v, i, t0=0.0, outputs=("d_hat",))["d_hat"] == plain
