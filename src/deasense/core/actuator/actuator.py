"""SelfSensingActuatorCore: the self-sensing DEA bench as one drop-in actuator.

What a machine model needs from the self-sensing DEA is one block at its own communication
step (1 ms or slower) with a command in, a mechanical port and the self-sensed stroke out.
This core holds the three cores of ``DEASelfSensing.ssd`` (:class:`AmplifierCore`,
:class:`DEAPlantCore`, :class:`SelfSensingEstimatorCore`) and steps them at the inner step
``h_int`` (50 us, the estimator's sampling period) exactly as the cores master
(:func:`deasense.cosim.system.run_system`) steps that SSD: the same connections

    amplifier.v_out -> plant.v,         amplifier.dv_out -> plant.dv,
    plant.v_dea     -> amplifier.v_load, plant.i        -> amplifier.i_load,
    amplifier.v_meas -> estimator.v,    amplifier.i_meas -> estimator.i,

as a Jacobi scheme (every core receives the outputs of the previous inner step, the first
inner step the outputs after initialization), in the SSD's component order, at the time
points ``t0 + k h_int`` of a global inner-step counter k.  So with the parameters of a run
(``ssp/<run>.ssv`` holds the SSD's bindings under these names) every communication point of
the actuator carries that SSP run's numbers, bit for bit
(tests/core/test_actuator.py against run_system, tests/fmu/test_actuator_fmu.py against
run_ssp).  The plant's unconnected ``d_in`` stays at 0, so drive 2 is refused.

The two inputs are held over a communication step (received at t, used by every inner step
up to t + h): ``v_ref`` [V] is the amplifier's actuation command (``amplifier.waveform`` = 0),
``F_ext`` [N] the plant's mechanical port, the external force on the inner frame, positive
out of plane (the direction in which d grows).

Refuse before change: a communication step that is not a whole multiple of ``h_int``, a
non-finite input or a step from another time is refused before anything moves.  A part
that fails in the middle of a step (the plant's breakdown guard, say, at the eighth inner
step) has already seen the earlier inner steps committed, so the core goes back to the
state before the step: it restores the last checkpoint (the three cores' states, taken at
most ``CHECKPOINT_EVERY`` communication steps earlier) and replays the communication steps
since, which are deterministic (the noise generators are part of the state), then raises.
A checkpoint costs about 50 us, four inner steps; taken every step it would cost a fifth
of the run.

Outputs: every output of the three cores under its own name (no two clash), the values of
the last inner step; messages of a part are forwarded with its component name.

Standard library only: this module runs inside the FMU.
"""
from __future__ import annotations

from dataclasses import replace
from operator import attrgetter

from ..amplifier import AmplifierCore
from ..errors import ParameterError, StepError
from ..estimator import SelfSensingEstimatorCore
from ..params import (TIME_TOL_STEP, CoreBase, Param, Signal, check_finite, check_step, resolve,
                      time_tolerance)
from ..plant import DEAPlantCore

_INF = float("inf")

#: The cores inside, under their component names of DEASelfSensing.ssd, in its order
#: (the table of FMUs lists the same components as the actuator's parts; a test checks it).
PARTS: tuple[tuple[str, type], ...] = (
    ("amplifier", AmplifierCore),
    ("plant", DEAPlantCore),
    ("estimator", SelfSensingEstimatorCore),
)

#: The inner step [s]: the estimator's sampling period of the paper's runs.
H_INT = 50e-6

#: Communication steps between two checkpoints of the rollback (see the module docstring):
#: at 1 ms a failed step replays at most 0.1 s, the checkpoint costs ~0.5 us per step.
CHECKPOINT_EVERY = 100

STATE_VERSION = 1


def _part_parameters() -> tuple[Param, ...]:
    """Every parameter of every part under ``component.name``, its declaration unchanged."""
    return tuple(replace(p, name=f"{comp}.{p.name}") for comp, cls in PARTS for p in cls.PARAMETERS)


def _part_outputs() -> tuple[Signal, ...]:
    return tuple(s for _, cls in PARTS for s in cls.OUTPUTS)


PARAMETERS: tuple[Param, ...] = (
    Param("h_int", H_INT, "s", "inner step: the amplifier, plant and estimator are stepped at it, "
          "coupled as in ssp/DEASelfSensing.ssp; the communication step must be a whole multiple "
          "of it and estimator.T_s must equal it", 1e-7, 0.1),
) + _part_parameters()

INPUTS: tuple[Signal, ...] = (
    Signal("v_ref", "V", "actuation command to the amplifier, used when amplifier.waveform = 0 "
           "(held over the communication step)", 0.0),
    Signal("F_ext", "N", "external force on the moving inner frame, positive out of plane (the "
           "direction in which d grows; a load pushing the frame back towards the flat membrane "
           "is negative); held over the communication step", 0.0),
)

OUTPUTS: tuple[Signal, ...] = _part_outputs()


class SelfSensingActuatorCore(CoreBase):
    """Amplifier, plant and estimator cores stepped at ``h_int`` inside one core (see the module
    docstring)."""

    PARAMETERS = PARAMETERS
    INPUTS = INPUTS
    OUTPUTS = OUTPUTS

    def __init__(self, **params):
        p = resolve(PARAMETERS, params)
        hi = p["h_int"]
        split = {comp: {} for comp, _ in PARTS}
        for name, value in p.items():
            comp, _, var = name.partition(".")
            if var:
                split[comp][var] = value
        ts = split["estimator"]["T_s"]
        if abs(ts - hi) > TIME_TOL_STEP * hi:  # the estimator's own rule for its step
            raise ParameterError(f"parameter estimator.T_s = {ts:.9g} s differs from h_int = "
                                 f"{hi:.9g} s: the estimator samples at the inner step")
        if split["plant"]["drive"] == 2:
            raise ParameterError("parameter plant.drive = 2 (stroke from the input d_in) has no "
                                 "input here: the actuator's plant is driven by its voltage "
                                 "and F_ext (drive 0) or by the linear stage (drive 1)")
        self.params = p
        self._h_int = hi
        self._parts = [(comp, cls(**split[comp])) for comp, cls in PARTS]
        self._amplifier, self._plant, self._estimator = (core for _, core in self._parts)
        # the parts' message queues (the plant has none), forwarded after each step
        self._queues = tuple((comp, core.messages) for comp, core in self._parts
                             if hasattr(core, "messages"))
        self.messages = []
        self.t0 = 0.0
        self._k = 0
        self._initialized = False

    # -- contract ------------------------------------------------------------------------------
    def initialize(self, t0: float = 0.0) -> None:
        """Every part initialized at ``t0`` (as the cores master does), inputs at their start."""
        if not t0 - t0 == 0.0:
            raise StepError(f"initial time t0 = {t0!r} is not finite")
        for _, core in self._parts:
            core.initialize(t0)
        self.t0 = float(t0)
        self._k = 0
        self._collect()
        self._initialized = True
        self._checkpoint()

    @property
    def time(self) -> float:
        """The time [s] reached by the last step (``t0 + k h_int``)."""
        return self.t0 + self._k * self._h_int

    def step(self, t: float, h: float, v_ref: float, F_ext: float = 0.0) -> None:
        """Advance from t to t + h, a whole number of inner steps, with the inputs held."""
        hi = self._h_int
        if not (0.0 < h < _INF) or t - t != 0.0:
            check_step(t, h)
        if v_ref - v_ref != 0.0:
            check_finite("v_ref", v_ref, t)
        if F_ext - F_ext != 0.0:
            check_finite("F_ext", F_ext, t)
        if not self._initialized:
            raise StepError("step() called before initialize()")
        m = int(h / hi + 0.5)
        if m < 1 or abs(m * hi - h) > TIME_TOL_STEP * hi:
            raise StepError(f"communication step h = {h:.9g} s at t = {t:.9g} s is not a whole "
                            f"multiple of the inner step h_int = {hi:.9g} s; use a multiple "
                            f"(e.g. {max(m, 1) * hi:.9g} s)")
        k0 = self._k
        t0 = self.t0
        now = t0 + k0 * hi
        if abs(t - now) > time_tolerance(h, now):
            check_step(t, h, now=now, core="actuator")
        try:
            self._run(k0, m, v_ref, F_ext)
        except Exception:
            self._rollback(k0)
            raise
        log = self._log_inputs
        if len(log) >= CHECKPOINT_EVERY:
            self._checkpoint()
        else:
            log.append((m, v_ref, F_ext))
        for _, queue in self._queues:
            if queue:
                self._collect()
                break

    def _run(self, k0: int, m: int, v_ref: float, F_ext: float) -> None:
        """m inner steps from step k0: the Jacobi scheme of the cores master, inlined."""
        amp, plant, est = self._amplifier, self._plant, self._estimator
        a_step, p_step, e_step = amp.step, plant.step, est.step
        hi, t0 = self._h_int, self.t0
        k = k0
        for k in range(k0, k0 + m):
            t = t0 + k * hi
            v, dv, vm, im = amp.v_out, amp.dv_out, amp.v_meas, amp.i_meas
            v_dea, i = plant.v_dea, plant.i
            a_step(t, hi, v_ref, v_dea, i)
            p_step(t, hi, v, 0.0, dv, F_ext)
            e_step(t, hi, vm, im)
        self._k = k + 1

    # -- rollback ------------------------------------------------------------------------------
    def _checkpoint(self) -> None:
        self._saved = (self._k, [core.get_state() for _, core in self._parts])
        self._log_inputs = []

    def _rollback(self, k_before: int) -> None:
        """Back to the state before the failed step: the checkpoint, then the logged steps."""
        k, states = self._saved
        for (_, core), state in zip(self._parts, states):
            core.set_state(state)
        self._k = k
        try:
            for m, v_ref, F_ext in self._log_inputs:
                self._run(self._k, m, v_ref, F_ext)
        finally:
            for _, queue in self._queues:
                queue.clear()  # emitted when these steps first ran
        if self._k != k_before:
            raise RuntimeError(f"actuator rollback reached inner step {self._k}, not {k_before}")

    def _collect(self) -> None:
        for comp, queue in self._queues:
            for severity, text in queue:
                self._log(severity, f"{comp}: {text}")
            queue.clear()

    # -- state ---------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """The inner-step counter and the three cores' states (JSON-serialisable)."""
        if not self._initialized:
            raise StepError("get_state() called before initialize()")
        return {"version": STATE_VERSION, "t0": self.t0, "k": self._k,
                "parts": {comp: core.get_state() for comp, core in self._parts}}

    def set_state(self, state: dict) -> None:
        """Exact restore of :meth:`get_state`; all or nothing."""
        try:
            if state["version"] != STATE_VERSION:
                raise ValueError(f"state version {state['version']!r}, expected {STATE_VERSION}")
            parts = [state["parts"][comp] for comp, _ in self._parts]
            k, t0 = int(state["k"]), float(state["t0"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"malformed actuator state: {exc!r}") from exc
        before = [core.get_state() for _, core in self._parts] if self._initialized else None
        try:
            for (_, core), s in zip(self._parts, parts):
                core.set_state(s)
        except Exception:
            if before is not None:
                for (_, core), s in zip(self._parts, before):
                    core.set_state(s)
            raise
        self.t0, self._k = t0, k
        self._initialized = True
        self._checkpoint()


def _output_property(comp: str, name: str):
    get = attrgetter(f"_{comp}.{name}")
    return property(lambda self: get(self), doc=f"the {comp}'s output {name}")


for _comp, _cls in PARTS:
    for _s in _cls.OUTPUTS:
        setattr(SelfSensingActuatorCore, _s.name, _output_property(_comp, _s.name))
del _comp, _cls, _s
