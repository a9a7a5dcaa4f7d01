"""ssp/ActuatorWithLoad.ssp: the actuator FMU and a SpringLoad at 1 ms, on both masters; the
coupling against the load's formula, the loaded equilibrium against the plant's static force
balance with the spring; the three-FMU SSPs untouched by the new port."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from deasense.core.plant.plant import PARAMETERS as PLANT, static_net_force
from deasense.cosim import ssp as sspfile
from deasense.cosim.runner import run_ssp
from deasense.cosim.project import SOURCES
from deasense.cosim.system import run_system

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def system(built):
    return built["ssp"] / "ActuatorWithLoad.ssp"


def test_both_masters_agree_bit_for_bit_and_the_load_follows_its_formula(system):
    a = run_system(system, stop_time=0.6)
    b = run_ssp(system, stop_time=0.6)
    assert a.names == b.names and a.meta["step_size"] == 1e-3
    for name in a.names:
        assert np.array_equal(a[name], b[name]), name
    p = sspfile.read_ssv(system.with_suffix(".ssv"))
    k, d0, h = p["load.stiffness"], p["load.d_0"], 1e-3
    d, vel, F = a["actuator.d"], a["actuator.velocity"], a["load.F"]
    # Jacobi at 1 ms: the force at t + h from the stroke and velocity at t, extrapolated
    expected = -(p["load.preload"] + k * (d[:-1] + h * vel[:-1] - d0) + p["load.damping"] * vel[:-1])
    np.testing.assert_allclose(F[1:], expected, rtol=1e-13, atol=1e-18)
    assert np.ptp(F) > 1e-3  # the load acts (mN)


def _spring_equilibrium(p, v, k, d0, lo, hi):
    """The stroke in [lo, hi] where the relaxed membrane under v balances the spring."""
    def net(d):
        return static_net_force(p, d, v) - k * (d - d0)
    assert net(lo) > 0 > net(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if net(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("k", [20.0, 80.0])
def test_the_settled_stroke_is_the_static_balance_with_the_spring(system, k):
    """Constant 1.8 kV, no injection: the stroke settles where membrane, bias springs,
    electrostatic force and the load's spring balance (an independent bisection on the
    plant's static force balance)."""
    v, d0 = 1800.0, 3.8e-3
    res = run_system(system, stop_time=3.0, parameters={
        "actuator.amplifier.waveform": 1, "actuator.amplifier.v_const": v,
        "actuator.amplifier.sense_mode": 0, "load.stiffness": k, "load.d_0": d0,
        "load.step_force": 0.0})
    p = {q.name: q.default for q in PLANT}
    expected = _spring_equilibrium(p, v, k, d0, 1e-3, 7e-3)
    d = res["actuator.d"]
    assert np.ptp(d[-500:]) < 1e-8  # settled
    assert d[-1] == pytest.approx(expected, abs=1e-7)
    assert res["load.F"][-1] == pytest.approx(-k * (expected - d0), abs=1e-8)


def test_the_three_fmu_ssps_do_not_connect_the_port_and_an_unset_force_is_zero(built):
    for ssd in ("DEASelfSensing", "ClosedLoop", "ClosedLoopSensor"):
        structure = sspfile.parse_ssd((SOURCES / f"{ssd}.ssd").read_bytes())
        assert "F_ext" not in [c.name for c in structure.components["plant"].connectors]
    ssp = built["ssp"] / "Sine0p5Hz.ssp"
    free = run_ssp(ssp, stop_time=0.1)
    zero = run_ssp(ssp, stop_time=0.1, parameters={"plant.F_ext": 0.0})
    pushed = run_ssp(ssp, stop_time=0.1, parameters={"plant.F_ext": 0.01})
    for name in free.names:
        assert np.array_equal(free[name], zero[name]), name
    assert pushed["plant.d"][-1] - free["plant.d"][-1] > 1e-5  # out of plane: d grows
    assert math.isfinite(pushed["estimator.d_hat"][-1])
