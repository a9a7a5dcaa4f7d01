"""The self-sensing actuator core: the three cores of ssp/DEASelfSensing.ssd stepped inside one
core at h_int, at any communication step that is a whole multiple of it.

References: the cores master (run_system) on the same .ssp at 50 us, for the numbers; the
plant's static force balance (static_stroke with a constant external force), for the
mechanical port; the parts' own declarations, for the parameters."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from deasense.core.actuator import SelfSensingActuatorCore
from deasense.core.actuator.actuator import CHECKPOINT_EVERY, H_INT, PARTS
from deasense.core.errors import BreakdownError, ParameterError, StepError
from deasense.core.plant.plant import PARAMETERS as PLANT_PARAMETERS, static_stroke
from deasense.cosim import ssp as sspfile
from deasense.fmu.table import BY_COMPONENT, BY_NAME

ROOT = Path(__file__).resolve().parents[2]
RUN = "Sine0p5Hz"
#: outputs the actuator must have (the drop-in contract)
REQUIRED = ("d", "velocity", "d_hat", "C_hat", "excited", "v_out", "v_meas", "i_meas", "clamped")
#: actuator output -> the SSP signal it must equal
SIGNALS = {"d": "plant.d", "velocity": "plant.velocity", "v_dea": "plant.v_dea", "i": "plant.i",
           "C": "plant.C", "d_hat": "estimator.d_hat", "C_hat": "estimator.C_hat",
           "C_raw": "estimator.C_raw", "Rs_hat": "estimator.Rs_hat", "excited": "estimator.excited",
           "v_out": "amplifier.v_out", "v_meas": "amplifier.v_meas", "i_meas": "amplifier.i_meas",
           "dv_out": "amplifier.dv_out", "clamped": "amplifier.clamped"}


def run_parameters(name=RUN):
    """The flat parameter set of a packed run (ssp/<run>.ssv): the actuator's parameter names."""
    return sspfile.read_ssv(ROOT / "ssp" / f"{name}.ssv")


def actuator(**overrides):
    core = SelfSensingActuatorCore(**dict(run_parameters(), **overrides))
    core.initialize(0.0)
    return core


def drive(core, stop, h, v_ref=0.0, F_ext=0.0, names=tuple(SIGNALS)):
    """Step ``core`` from its time to ``stop`` at h; rows of ``names`` at every point."""
    rows = [[getattr(core, n) for n in names]]
    n = int(round((stop - core.time) / h))
    t0 = core.time
    for k in range(n):
        core.step(t0 + k * h, h, v_ref, F_ext)
        rows.append([getattr(core, n) for n in names])
    return np.array(rows)


def test_parts_are_the_tables_components_and_their_parameters_keep_their_declarations():
    spec = BY_NAME["SelfSensingActuator"]
    assert tuple(comp for comp, _ in PARTS) == spec.parts
    assert set(spec.cores) == {"actuator", "plant", "amplifier", "estimator"}
    params = {p.name: p for p in SelfSensingActuatorCore.PARAMETERS}
    n = 0
    for comp, cls in PARTS:
        assert cls is BY_COMPONENT[comp].load_core()
        for p in cls.PARAMETERS:
            q = params[f"{comp}.{p.name}"]
            assert (q.default, q.unit, q.description, q.minimum, q.maximum, q.integer, q.choices) == \
                   (p.default, p.unit, p.description, p.minimum, p.maximum, p.integer, p.choices)
            n += 1
    assert set(params) == {f"{c}.{p.name}" for c, cls in PARTS for p in cls.PARAMETERS} | {"h_int"}
    assert params["h_int"].default == H_INT == 50e-6 and n > 100
    outputs = [s.name for s in SelfSensingActuatorCore.OUTPUTS]
    assert set(REQUIRED) <= set(outputs) and len(outputs) == len(set(outputs))
    assert [s.name for s in SelfSensingActuatorCore.INPUTS] == ["v_ref", "F_ext"]
    assert [s.unit for s in SelfSensingActuatorCore.INPUTS] == ["V", "N"]


@pytest.mark.parametrize("h", [1e-3, 2.5e-4])
def test_a_whole_multiple_step_gives_the_cores_master_at_50_us_bit_for_bit(built, h):
    from deasense.cosim.system import run_system
    stop = 0.3
    ref = run_system(built["ssp"] / f"{RUN}.ssp", stop_time=stop,
                     record=["plant.velocity", "amplifier.clamped", "amplifier.dv_out"])
    stride = int(round(h / ref.meta["step_size"]))
    mine = drive(actuator(), stop, h)
    assert mine.shape[0] == int(round(stop / h)) + 1
    for j, name in enumerate(SIGNALS):
        theirs = ref[SIGNALS[name]][::stride]
        assert np.array_equal(mine[:, j], theirs), name
    assert np.ptp(mine[:, 0]) > 1e-5  # the stroke moves: not a run of constants


def test_a_step_that_is_no_whole_multiple_of_h_int_is_refused_naming_both_and_changes_nothing():
    core = actuator()
    drive(core, 0.01, 1e-3)
    before = json.dumps(core.get_state())
    for bad in (1.01e-3, 0.7 * H_INT, 1.5 * H_INT):
        with pytest.raises(StepError) as exc:
            core.step(0.01, bad, 0.0, 0.0)
        assert f"h = {bad:.9g} s" in str(exc.value) and "h_int = 5e-05 s" in str(exc.value)
        assert json.dumps(core.get_state()) == before
    core.step(0.01, 2e-3, 0.0, 0.0)  # a good step goes on from there
    assert core.time == pytest.approx(0.012, abs=1e-15)


@pytest.mark.parametrize("name", ["v_ref", "F_ext"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_non_finite_input_is_refused_naming_it_and_changes_nothing(name, value):
    core = actuator()
    drive(core, 0.005, 1e-3)
    before = json.dumps(core.get_state())
    inputs = {"v_ref": 0.0, "F_ext": 0.0, name: value}
    with pytest.raises(StepError, match=f"input {name} = "):
        core.step(0.005, 1e-3, inputs["v_ref"], inputs["F_ext"])
    assert json.dumps(core.get_state()) == before


def test_a_step_from_another_time_is_refused():
    core = actuator()
    drive(core, 0.003, 1e-3)
    with pytest.raises(StepError, match="the actuator is at t = 0.003"):
        core.step(0.004, 1e-3, 0.0, 0.0)


def test_parameters_the_inner_coupling_cannot_honour_are_refused():
    with pytest.raises(ParameterError, match="estimator.T_s = 0.0001 s differs from h_int = 5e-05 s"):
        SelfSensingActuatorCore(**{"estimator.T_s": 1e-4, "estimator.f_e": 500.0})
    with pytest.raises(ParameterError, match="plant.drive = 2"):
        SelfSensingActuatorCore(**{"plant.drive": 2})
    with pytest.raises(ParameterError, match="unknown parameter"):
        SelfSensingActuatorCore(**{"plant.c10": 1.0})
    # a consistent other inner step is accepted (and the estimator samples at it)
    core = SelfSensingActuatorCore(**{"h_int": 1e-4, "estimator.T_s": 1e-4, "estimator.f_e": 500.0})
    core.initialize(0.0)
    core.step(0.0, 1e-3, 0.0, 0.0)
    assert core.time == pytest.approx(1e-3, abs=1e-15)


def test_a_part_failing_mid_step_leaves_the_state_before_the_step():
    """The plant's breakdown guard refuses an inner step after some inner steps of the same
    communication step were committed: the core rolls back (checkpoint + replay of more than
    CHECKPOINT_EVERY steps) to the state before the step, bit for bit, then raises."""
    core = actuator(**{"plant.E_bd": 60e6})
    twin = actuator(**{"plant.E_bd": 60e6})
    h = 1e-3
    k = 0
    while True:
        before = json.dumps(core.get_state())
        try:
            core.step(k * h, h, 0.0, 0.0)
        except BreakdownError as exc:
            assert "exceeds the breakdown strength" in str(exc)
            break
        k += 1
        assert k < 5000, "no breakdown: the test needs a run that reaches E_bd"
    assert k > CHECKPOINT_EVERY  # the replay path, not only the checkpoint
    assert json.dumps(core.get_state()) == before
    drive(twin, k * h, h)
    assert json.dumps(twin.get_state()) == before
    # the refusal is repeatable: the same step fails the same way, from the same state
    with pytest.raises(BreakdownError):
        core.step(k * h, h, 0.0, 0.0)
    assert json.dumps(core.get_state()) == before


def test_the_parts_messages_are_forwarded_with_their_component_name():
    core = actuator(**{"amplifier.waveform": 0})
    core.step(0.0, 1e-3, 3000.0, 0.0)  # above v_max: the output clamps
    texts = [text for _, text in core.drain_messages()]
    assert any(t.startswith("amplifier: output clamped at v_max = 2500 V") for t in texts), texts
    assert core.clamped == 1.0


def test_state_round_trip_through_json_steps_alike():
    core = actuator()
    drive(core, 0.05, 1e-3)
    saved = json.loads(json.dumps(core.get_state()))
    a = drive(core, 0.08, 1e-3)
    other = actuator()
    other.set_state(saved)
    b = drive(other, 0.08, 1e-3)
    assert np.array_equal(a, b)
    with pytest.raises(ParameterError, match="malformed actuator state"):
        other.set_state({"version": 1, "parts": {}})


def test_a_force_step_moves_the_stroke_to_the_static_balance_and_d_hat_follows():
    """At a constant command, F_ext steps from 0 to +15 mN (out of plane): the stroke settles
    where the plant's static force balance with that external force puts it (an independent
    reference: static_stroke, the relaxed membrane under the DC voltage), and the self-sensed
    stroke moves with it within the self-sensing error measured before the step."""
    v = 1200.0
    core = actuator(**{"amplifier.waveform": 0})
    h = 1e-3
    names = ("d", "d_hat")
    before = drive(core, 1.5, h, v_ref=v, names=names)
    after = drive(core, 3.5, h, v_ref=v, F_ext=0.015, names=names)
    p = {q.name: q.default for q in PLANT_PARAMETERS}
    p.update({k.partition(".")[2]: val for k, val in run_parameters().items() if k.startswith("plant.")})
    # the DC voltage the plant sees is the command (the injection adds its mean square, 100 V
    # amplitude: v_eff^2 = v^2 + 100^2 / 2)
    v_eff = math.sqrt(v * v + 100.0 ** 2 / 2.0)
    d0 = static_stroke(p, v_eff, 0.0)
    d1 = static_stroke(p, v_eff, d0, f_ext=0.015)
    settled0 = before[-500:]   # last 0.5 s before the step
    settled1 = after[-500:]    # last 0.5 s after it
    assert np.mean(settled0[:, 0]) == pytest.approx(d0, abs=2e-6)
    assert np.mean(settled1[:, 0]) == pytest.approx(d1, abs=2e-6)
    moved = np.mean(settled1[:, 0]) - np.mean(settled0[:, 0])
    assert moved > 2.5e-4  # a visible stroke change (0.32 mm)
    err0 = settled0[:, 1] - settled0[:, 0]
    err1 = settled1[:, 1] - settled1[:, 0]
    noise = np.std(err0)
    sensed = np.mean(settled1[:, 1]) - np.mean(settled0[:, 1])
    # d_hat moves with d: the change it senses within 5 % of the true one (the calibration's
    # slope error over this stroke), its scatter as before the step
    assert abs(sensed - moved) < 0.05 * moved
    assert np.std(err1) < 3.0 * noise + 5e-6
