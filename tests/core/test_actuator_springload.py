"""The SpringLoad core: the force on the actuator's port from its stroke and velocity, by hand."""
from __future__ import annotations

import math

import pytest

from deasense.core.errors import StepError
from deasense.core.load import SpringLoadCore

H = 1e-3


def test_force_is_preload_spring_and_damper_against_the_stroke_with_the_prediction():
    load = SpringLoadCore(preload=0.01, stiffness=40.0, d_0=3.8e-3, damping=0.2)
    assert load.F == -0.01  # at t0: the force at d_0, at rest
    d, vel = 4.5e-3, 0.02
    load.step(0.0, H, d, vel)
    # the spring acts on the stroke extrapolated to t + h
    assert load.F == pytest.approx(-(0.01 + 40.0 * (d + H * vel - 3.8e-3) + 0.2 * vel), rel=1e-15)
    lagged = SpringLoadCore(preload=0.01, stiffness=40.0, d_0=3.8e-3, damping=0.2, predict=0)
    lagged.step(0.0, H, d, vel)
    assert lagged.F == pytest.approx(-(0.01 + 40.0 * (d - 3.8e-3) + 0.2 * vel), rel=1e-15)
    # below d_0 a stiff spring pushes the frame out of plane (positive F)
    lagged.step(H, H, 3.0e-3, 0.0)
    assert lagged.F == pytest.approx(-0.01 + 40.0 * 0.8e-3, rel=1e-12) and lagged.F > 0


def test_the_load_step_adds_to_the_preload_from_step_time_on():
    load = SpringLoadCore(preload=0.005, step_time=2 * H, step_force=0.02)
    forces = []
    for k in range(4):
        load.step(k * H, H, 0.0, 0.0)
        forces.append(load.F)
    assert forces == [-0.005, -0.025, -0.025, -0.025]  # the output at t + h = 2 ms has it


@pytest.mark.parametrize("name", ["d", "velocity"])
def test_non_finite_inputs_and_a_wrong_time_are_refused_without_change(name):
    load = SpringLoadCore(stiffness=10.0)
    load.step(0.0, H, 1e-3, 0.0)
    before = load.get_state()
    with pytest.raises(StepError, match=f"input {name} = nan"):
        load.step(H, H, **{"d": 1e-3, "velocity": 0.0, name: math.nan})
    with pytest.raises(StepError, match="the load is at t = 0.001"):
        load.step(3 * H, H, 1e-3, 0.0)
    assert load.get_state() == before
