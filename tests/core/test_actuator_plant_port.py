"""The plant's mechanical port F_ext: a constant external force is the same physics as the
linear bias spring moved by F / k_lbs (an independent route through the force balance), the
sign convention is out of plane, and F_ext = 0 is bit for bit the unloaded plant."""
from __future__ import annotations

import math

import numpy as np
import pytest

from deasense.core.errors import StepError
from deasense.core.plant import DEAPlantCore
from deasense.core.plant.plant import PARAMETERS, static_stroke

H = 50e-6
K_LBS = next(p.default for p in PARAMETERS if p.name == "k_lbs")
X_LBS = next(p.default for p in PARAMETERS if p.name == "x_lbs")


def sweep(core, n=40000, **inputs):
    """A 1 Hz sine 300 V - 2.3 kV with a 1 kHz injection (snap-through both ways in 2 s)."""
    rows = []
    for k in range(n):
        t = k * H
        v = 1300.0 - 1000.0 * math.cos(2 * math.pi * t) + 100.0 * math.sin(2 * math.pi * 1e3 * t)
        core.step(t, H, v, 0.0, 0.0, **inputs)
        rows.append((core.d, core.velocity, core.i, core.C))
    return np.array(rows)


@pytest.mark.parametrize("force", [0.02, -0.02])
def test_a_constant_force_is_the_bias_spring_moved_by_force_over_its_rate(force):
    loaded = DEAPlantCore()
    loaded.initialize(0.0, F_ext=force)
    shifted = DEAPlantCore(x_lbs=X_LBS + force / K_LBS)
    shifted.initialize(0.0)
    a = sweep(loaded, F_ext=force)
    b = sweep(shifted)
    assert np.ptp(a[:, 0]) > 5e-4  # it moves (by 0.7 mm pushed back, through the snap pulled out)
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-15)


def test_positive_is_out_of_plane_and_the_static_balance_agrees():
    p = {q.name: q.default for q in PARAMETERS}
    d_free = static_stroke(p, 0.0)
    for force in (0.01, -0.01):
        core = DEAPlantCore()
        core.initialize(0.0)
        for k in range(60000):  # 3 s: the step response settles (damping ratio 0.5, tau_v 50 ms)
            core.step(k * H, H, 0.0, 0.0, 0.0, F_ext=force)
        assert math.copysign(1.0, core.d - d_free) == math.copysign(1.0, force)
        assert core.d == pytest.approx(static_stroke(p, 0.0, d_free, f_ext=force), abs=1e-8)


def test_zero_force_is_the_unloaded_plant_bit_for_bit():
    runs = []
    for inputs in ({}, {"F_ext": 0.0}, {"F_ext": -0.0}):
        core = DEAPlantCore(hold=1)
        core.initialize(0.0)
        runs.append(sweep(core, n=20000, **inputs))
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


def test_the_stage_drives_ignore_the_force_and_a_non_finite_one_is_refused():
    free, stage = DEAPlantCore(drive=1), DEAPlantCore(drive=1)
    for c in (free, stage):
        c.initialize(0.0)
    for k in range(200):
        free.step(k * H, H, 500.0)
        stage.step(k * H, H, 500.0, 0.0, 0.0, 0.5)
    assert free.get_state() == stage.get_state()
    before = stage.get_state()
    with pytest.raises(StepError, match="input F_ext = inf"):
        stage.step(200 * H, H, 500.0, 0.0, 0.0, math.inf)
    assert stage.get_state() == before
