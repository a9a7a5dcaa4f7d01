"""The FMU adapters add nothing: same numbers as the cores, exact state, clean refusals."""
from __future__ import annotations

import math

import pytest

from fmu_driver import FMUDriver

H = 50e-6
N = 400


def plant_inputs(k):
    t = k * H
    return {"v": 300.0 + 1500.0 * min(t / 0.01, 1.0) + 100.0 * math.sin(2 * math.pi * 1000 * t),
            "d_in": 0.0,
            "dv": (1500.0 / 0.01 if t < 0.01 else 0.0) + 2e5 * math.pi * math.cos(2 * math.pi * 1000 * t),
            "F_ext": 0.01 if t >= 0.005 else 0.0}  # a force step on the mechanical port


def amplifier_inputs(k):
    t = k * H
    return {"v_ref": 0.0, "v_load": 800.0 + 100.0 * math.sin(2 * math.pi * 1000 * t),
            "i_load": 4e-5 * math.cos(2 * math.pi * 1000 * t)}


def estimator_inputs(k):
    # steady state of a series RC (C = 0.12 nF, Rs = 1.6 MOhm) under 300 V + 100 V at 1 kHz
    t = k * H
    w, C, Rs = 2 * math.pi * 1000, 0.12e-9, 1.6e6
    z = complex(Rs, -1 / (w * C))
    i = 100.0 / z
    return {"v": 300.0 + 100.0 * math.sin(w * t),
            "i": abs(i) * math.sin(w * t + math.atan2(i.imag, i.real))}


def controller_inputs(k):
    # a membrane oscillating about the reference while the loop engages at 2 ms
    t = k * H
    return {"d_meas": 3.0e-3 + 0.3e-3 * math.sin(2 * math.pi * 40 * t)}


CONTROLLER = {"t_engage": 0.002, "ref_mode": 3, "t_start": 0.0, "sine_freq": 30.0,
              "d_start": 2.8e-3, "d_end": 4.6e-3}


CASES = {
    "DEAPlant": ("deasense.core.plant.plant", "DEAPlantCore", plant_inputs, {}),
    "Amplifier": ("deasense.core.amplifier.amplifier", "AmplifierCore", amplifier_inputs, {"seed": 7}),
    "SelfSensingEstimator": ("deasense.core.estimator.estimator", "SelfSensingEstimatorCore", estimator_inputs, {}),
    "PositionController": ("deasense.core.controller.controller", "PositionControllerCore",
                           controller_inputs, CONTROLLER),
}


def _core(name, params):
    import importlib
    mod, cls, _, _ = CASES[name]
    c = getattr(importlib.import_module(mod), cls)(**params)
    c.initialize(0.0)
    return c


def _outputs(core):
    return [getattr(core, s.name) for s in core.OUTPUTS]


@pytest.mark.parametrize("name", list(CASES))
def test_fmu_equals_core_and_state_is_exact(built, name):
    _, _, inputs, params = CASES[name]
    core = _core(name, params)
    out_names = [s.name for s in core.OUTPUTS]
    in_names = [s.name for s in core.INPUTS]
    fmu = FMUDriver(built["fmus"][name], parameters=params)
    try:
        assert fmu.get(*out_names) == _outputs(core)
        saved = None
        rows = []
        for k in range(N):
            u = inputs(k)
            core.step(k * H, H, *[u[n] for n in in_names])
            fmu.step(k * H, H, **u)
            got = fmu.get(*out_names)
            assert got == _outputs(core), f"step {k}"
            rows.append(got)
            if k == N // 2:
                saved = fmu.fmu.getFMUstate()
                blob = fmu.fmu.serializeFMUstate(saved)
        # restore the state and repeat the second half: identical outputs
        for restore in (saved, fmu.fmu.deSerializeFMUstate(blob)):
            fmu.fmu.setFMUstate(restore)
            for k in range(N // 2 + 1, N):
                fmu.step(k * H, H, **inputs(k))
                assert fmu.get(*out_names) == rows[k], f"restored step {k}"
        # fmi2Reset returns the FMU to its initial state
        fmu.fmu.reset()
        fmu.initialize(params)
        fresh = _core(name, params)
        assert fmu.get(*out_names) == _outputs(fresh)
        u = inputs(0)
        fmu.step(0.0, H, **u)
        fresh.step(0.0, H, *[u[n] for n in in_names])
        assert fmu.get(*out_names) == _outputs(fresh)
    finally:
        fmu.close()


@pytest.mark.parametrize("name", list(CASES))
def test_non_finite_input_is_refused_and_loses_nothing(built, name):
    from fmpy.fmi1 import FMICallException
    _, _, inputs, params = CASES[name]
    fmu = FMUDriver(built["fmus"][name], parameters=params)
    ref = FMUDriver(built["fmus"][name], parameters=params)
    try:
        outs = [s.name for s in _core(name, params).OUTPUTS]
        for k in range(20):
            fmu.step(k * H, H, **inputs(k))
            ref.step(k * H, H, **inputs(k))
        first_input = next(iter(inputs(0)))
        bad = dict(inputs(20), **{first_input: float("nan")})
        with pytest.raises(FMICallException) as exc:
            fmu.step(20 * H, H, **bad)
        assert exc.value.status >= 2
        assert any(first_input in m and "not finite" in m for _, m in fmu.messages), fmu.messages
        assert fmu.get(*outs) == ref.get(*outs)  # nothing changed
        # the host corrects the input and repeats the step: the run continues unharmed
        for k in range(20, 40):
            fmu.step(k * H, H, **inputs(k))
            ref.step(k * H, H, **inputs(k))
        assert fmu.get(*outs) == ref.get(*outs)
    finally:
        fmu.close()
        ref.close()


@pytest.mark.parametrize("name", ["SelfSensingEstimator", "PositionController"])
def test_wrong_step_size_is_refused_with_a_message(built, name):
    from fmpy.fmi1 import FMICallException
    _, _, inputs, params = CASES[name]
    fmu = FMUDriver(built["fmus"][name], parameters=params)
    try:
        with pytest.raises(FMICallException):
            fmu.step(0.0, 2 * H, **inputs(0))
        assert any("T_s" in m for _, m in fmu.messages), fmu.messages
    finally:
        fmu.close()


@pytest.mark.parametrize("name,param,value", [("SelfSensingEstimator", "mu", 1.5),
                                              ("SelfSensingEstimator", "model", 9),
                                              ("Amplifier", "v_max", -5.0),
                                              ("DEAPlant", "drive", 7),
                                              ("PositionController", "ref_mode", 9),
                                              ("PositionController", "v_max", 100.0)])
def test_out_of_range_parameter_is_refused_with_its_name(built, name, param, value):
    from fmpy.fmi1 import FMICallException
    _, _, inputs, _ = CASES[name]
    fmu = FMUDriver(built["fmus"][name], parameters={param: value})
    try:
        assert fmu.init_status == 3  # fmi2Error from fmi2ExitInitializationMode
        assert any(param in m for _, m in fmu.messages), fmu.messages
        with pytest.raises(FMICallException):
            fmu.step(0.0, H, **inputs(0))
    finally:
        fmu.close()


def test_several_instances_in_one_process_are_independent(built):
    """Two estimators and two amplifiers interleaved give the numbers of each one alone."""
    path = built["fmus"]["SelfSensingEstimator"]
    amp = built["fmus"]["Amplifier"]
    a, b = FMUDriver(path, "a"), FMUDriver(path, "b", parameters={"mu": 0.9})
    p, q = FMUDriver(amp, "p", parameters={"seed": 1}), FMUDriver(amp, "q", parameters={"seed": 2})
    ca, cb = _core("SelfSensingEstimator", {}), _core("SelfSensingEstimator", {"mu": 0.9})
    cp, cq = _core("Amplifier", {"seed": 1}), _core("Amplifier", {"seed": 2})
    try:
        for k in range(200):
            u, w = estimator_inputs(k), amplifier_inputs(k)
            for f in (a, b):
                f.step(k * H, H, **u)
            for f in (p, q):
                f.step(k * H, H, **w)
            for c in (ca, cb):
                c.step(k * H, H, u["v"], u["i"])
            for c in (cp, cq):
                c.step(k * H, H, w["v_ref"], w["v_load"], w["i_load"])
        assert a.get("C_hat", "Rs_hat") == [ca.C_hat, ca.Rs_hat]
        assert b.get("C_hat", "Rs_hat") == [cb.C_hat, cb.Rs_hat]
        assert a.get("C_hat") != b.get("C_hat")
        assert p.get("i_meas", "v_meas") == [cp.i_meas, cp.v_meas]
        assert q.get("i_meas", "v_meas") == [cq.i_meas, cq.v_meas]
        assert p.get("i_meas") != q.get("i_meas")
    finally:
        for f in (a, b, p, q):
            f.close()


def test_many_instantiations_and_resets_in_one_process(built):
    """pythonfmu 0.7.0 releases a reference to the entry module's namespace at every
    fmi2Instantiate; without the compensation in the generated entry module this fails
    after a few cycles ("module has no attribute ...") or crashes."""
    path = built["fmus"]["SelfSensingEstimator"]
    seen = []
    for k in range(60):
        fmu = FMUDriver(path, f"cycle{k}")
        try:
            fmu.fmu.reset()
            fmu.initialize({})
            for j in range(3):
                fmu.step(j * H, H, **estimator_inputs(j))
            seen.append((fmu.get("C_hat"), fmu.get("d_hat")))
            assert not [m for s, m in fmu.messages if s > 1], fmu.messages  # nothing above OK/warning
        finally:
            fmu.close()
    # every cycle is a fresh estimator: the same inputs give the same outputs each time
    assert len(set(seen)) == 1 and seen[0][0] > 0.0
