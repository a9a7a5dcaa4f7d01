"""PositionControllerCore: sensorless closed-loop position control of the DEA.

The paper's future work: "the experimentation of the developed self-sensing methods in
closed loop sensor-free control schemes"; Sec. II: the NBS hysteresis "can be effectively
compensated by means of feedback control laws".  This core closes the loop on the
self-sensed stroke ``estimator.d_hat`` (or on the true ``plant.d`` for comparison) and
commands ``amplifier.v_ref``; the amplifier adds the sensing injection on top.

Signal path at ``step(t, h, d_meas)``, computing the outputs at ``t + h``:

1. reference ``d_ref(t + h)`` (:mod:`.reference`: steps, staircase, sine, point-to-point);
2. feedforward ``v_ff = v_eq(d_ref)``, the static equilibrium voltage of the plant's
   defaults (:mod:`.feedforward`, tables generated from the plant core's force balance);
3. PID force command ``u`` [N] on ``e = d_ref - d_meas`` (:mod:`.pid`), turned into a
   voltage through the square law of the electrostatic force:
   ``v^2 = v_ff^2 + u / b(d_ref)``, ``b = dF_el/d(v^2)``, so the loop gain does not change
   with the operating voltage (the force per volt grows like v: 10x from 180 V to 1.8 kV);
4. limits: ``v`` clipped to ``[v_min, v_max]`` (defaults leave room for the sensing injection:
   the amplifier's command is v_ref + 130 V peak, which must stay within 0 .. 2.5 kV, so the
   amplifier itself never clamps), then rate limited to ``rate_limit`` (default 0.25 V/us, far
   below the amplifier's 35 V/us slew rate: C dv/dt must stay within the +-200 uA range of the
   self-sensing current measurement beside the injection's own current, docs/CONTROL.md); the
   force actually applied goes back to the integrator (anti-windup).

The default gains (Kp 90 N/m, T_i 40 ms, Kd 0.25 N.s/m, T_f 10 ms, gamma 1), also bound by
both closed-loop SSPs, are tuned for the rate-dependent membrane and so that their gain at 500 Hz
leaves the estimator's feedthrough of the command a margin; the former, stiffer ones (Kp 120,
T_i 50 ms, Kd 0.6, T_f 2 ms) limit-cycled there (docs/CONTROL.md,
:mod:`deasense.analysis.control_design`).

Before ``t_engage`` the feedback is off: ``v_ref`` follows the feedforward alone (the RLS
estimate converges from its initial guess in the first ~20-50 ms, Sec. III) and ``d_meas``
is not used; the loop then closes bumplessly (integrator and derivative start at 0 and the
derivative's memory is the measurement at engagement).  At ``t0`` the controller's output
is 0 V (switched on with the amplifier, which starts from 0 V); the rate limit carries it
to the command within a few steps.  Since ``d_meas`` is not read at ``t0`` and ``v_ref(t0)``
is 0, a host that starts every connector at 0.0 (fmpy's stock master) gives the same numbers
as one that starts them at the initial outputs.

Timing: the measurement received at ``t`` and the reference at ``t + h`` make the command
held from ``t + h``: one communication step of computation delay, as a sampled controller.
``h`` must equal ``T_s`` (the gains are discretised at it) and ``t`` must be the point the
controller reached (time discipline as in the plant); refusals change nothing.

Log messages (``core.messages``, drained by the adapter): one warning when a saturation
episode starts (command clipped at v_min or v_max), one info when a rate-limit episode
starts; at most ``MAX_MESSAGES`` pend.

Standard library only: this module runs inside the PositionController FMU.
"""
from __future__ import annotations

from . import feedforward, reference
from .pid import ANTI_WINDUP, PID
from ..errors import ParameterError, StepError
from ..params import CoreBase, Param, Signal, check_finite, check_step, resolve

SAT_LOW, SAT_HIGH, RATE = 1, 2, 4
_EPISODE = {SAT_LOW: ("warning", "command clipped at v_min = {v_min:g} V"),
            SAT_HIGH: ("warning", "command clipped at v_max = {v_max:g} V"),
            RATE: ("info", "command rate limited at {rate_limit:g} V/s")}

PARAMETERS = (
    Param("T_s", 50e-6, "s", "sampling period; the communication step must equal it", 1e-9, 1.0),
    # --- reference
    Param("ref_mode", 2, "", "reference profile", 0, 4, integer=True, choices=reference.MODES),
    Param("d_start", 2.6e-3, "m", "initial stroke of the reference (and its low end)", 0.0, 0.03),
    Param("d_end", 5.0e-3, "m", "other end of the reference", 0.0, 0.03),
    Param("t_start", 0.1, "s", "the profile starts here; before it the reference is d_start",
          0.0, None),
    Param("dwell", 0.5, "s", "hold time of each step, staircase level or point-to-point move",
          1e-6, None),
    Param("levels", 5, "", "number of levels of the staircase (d_start .. d_end)", 2, 1000,
          integer=True),
    Param("move_time", 0.1, "s", "duration of a minimum-jerk move (point-to-point and staircase; "
          "0: sharp steps); at most dwell", 0.0, None),
    Param("sine_freq", 0.5, "Hz", "frequency of the sine reference", 0.0, 1000.0),
    # --- feedforward and feedback
    Param("feedforward", 1, "", "feedforward of the static voltage-stroke map of the plant's "
          "defaults", 0, 2, integer=True, choices=feedforward.MODES),
    Param("Kp", 90.0, "N/m", "proportional gain: stiffness added by the loop", 0.0, 1e6),
    Param("T_i", 0.04, "s", "integral time (0: no integral action)", 0.0, 1e4),
    Param("Kd", 0.25, "N.s/m", "derivative gain: damping added by the loop", 0.0, 1e4),
    Param("T_f", 10e-3, "s", "time constant of the derivative's low-pass filter", 0.0, 1.0),
    Param("beta", 1.0, "", "setpoint weight of the proportional term (1: on the error)", 0.0, 1.0),
    Param("gamma", 1.0, "", "setpoint weight of the derivative term (0: on the measurement "
          "only; 1: on the error, feeding the reference's speed forward)", 0.0, 1.0),
    Param("anti_windup", 1, "", "anti-windup of the integrator", 0, 2, integer=True,
          choices=ANTI_WINDUP),
    Param("t_track", 5e-3, "s", "tracking time constant of the back-calculation", 1e-6, 1e4),
    Param("t_engage", 0.05, "s", "the feedback acts from this time on (before: feedforward only, "
          "while the self-sensing estimate converges)", 0.0, None),
    # --- actuator limits
    Param("v_min", 150.0, "V", "lowest command (the 130 V injection peak stays above 0 V)",
          0.0, 10000.0),
    Param("v_max", 2300.0, "V", "highest command (v_max + injection below the amplifier's 2.5 kV)",
          0.0, 10000.0),
    Param("rate_limit", 0.25e6, "V/s", "slew-rate limit of the command (0: none); keeps the "
          "charging current within the current measurement's range", 0.0, 1e12),
)

INPUTS = (Signal("d_meas", "m", "the stroke the controller acts on (estimator.d_hat or plant.d)"),)

OUTPUTS = (
    Signal("v_ref", "V", "actuation command to amplifier.v_ref (without the sensing injection)"),
    Signal("d_ref", "m", "reference stroke"),
    Signal("error", "m", "d_ref - d_meas of the last sample (0 before t_engage: d_meas unused)"),
    Signal("v_ff", "V", "feedforward voltage v_eq(d_ref)"),
    Signal("force", "N", "PID force command actually applied (after the limits)"),
    Signal("integrator", "N", "state of the integrator"),
    Signal("saturated", "", "1 when the command is clipped at v_min or v_max, else 0"),
    Signal("rate_limited", "", "1 when the rate limit acts, else 0"),
    Signal("engaged", "", "1 once the feedback acts (t >= t_engage), else 0"),
)

_OUT = tuple(s.name for s in OUTPUTS)


class PositionControllerCore(CoreBase):
    """Reference, feedforward and PID with limits; see the module docstring."""

    PARAMETERS = PARAMETERS
    INPUTS = INPUTS
    OUTPUTS = OUTPUTS

    def __init__(self, **params):
        p = resolve(PARAMETERS, params)
        if not p["v_min"] < p["v_max"]:
            raise ParameterError(f"parameter v_max = {p['v_max']:g} V must exceed "
                                 f"v_min = {p['v_min']:g} V")
        if p["move_time"] > p["dwell"]:
            raise ParameterError(f"parameter move_time = {p['move_time']:g} s exceeds "
                                 f"dwell = {p['dwell']:g} s: a move must end within its hold")
        self.params = p
        self._ref = reference.Reference(p["ref_mode"], p["d_start"], p["d_end"], p["t_start"],
                                        p["dwell"], p["levels"], p["move_time"], p["sine_freq"])
        self._ff = p["feedforward"]
        self._h = p["T_s"]
        self._pid = PID(p["Kp"], p["T_i"], p["Kd"], p["T_f"], p["beta"], p["anti_windup"],
                        p["t_track"], self._h, p["gamma"])
        rl = p["rate_limit"]
        self._dv = rl * self._h if rl > 0.0 else float("inf")
        self.messages = []
        self.initialize(0.0)

    def reference(self, t: float) -> float:
        """d_ref(t) [m]."""
        return self._ref(t)

    # ------------------------------------------------------------- contract
    def initialize(self, t0: float = 0.0) -> None:
        """Outputs at ``t0``: the reference, v_ref = 0 V, feedback off, integrator 0."""
        if not (t0 - t0 == 0.0):
            raise StepError(f"initial time t0 = {t0!r} is not finite")
        self._t = float(t0)
        self._pid.reset(INPUTS[0].start)
        self._engaged = False
        self._flags = 0
        d_ref = self._ref(t0)
        self.v_ref = 0.0
        self.d_ref = d_ref
        self.error = 0.0
        self.v_ff = feedforward.feedforward_voltage(self._ff, d_ref)
        self.force = 0.0
        self.integrator = 0.0
        self.saturated = self.rate_limited = self.engaged = 0.0

    def step(self, t: float, h: float, d_meas: float) -> None:
        """Advance to ``t + h`` with the measurement received at ``t``."""
        if not (h > 0.0 and h - h == 0.0 and t - t == 0.0 and d_meas - d_meas == 0.0):
            check_step(t, h)
            check_finite("d_meas", d_meas, t)
        check_step(t, h, self._h)
        tc = self._t
        if abs(t - tc) > 1e-6 * h + 1e-12 * abs(tc):
            raise StepError(f"step from t = {t:.12g} s but the controller is at t = {tc:.12g} s; "
                            f"communication points must follow each other (use set_state to go back)")
        p = self.params
        t1 = t + h
        d_ref = self._ref(t1)
        v_ff = feedforward.feedforward_voltage(self._ff, d_ref)
        pid = self._pid
        engage = t >= p["t_engage"]
        if engage and not self._engaged:
            pid.reset(d_meas, d_ref)
        e = d_ref - d_meas if engage else 0.0
        b = feedforward.actuator_gain(d_ref)
        vff2 = v_ff * v_ff
        if engage:
            u, dterm = pid.output(d_ref, d_meas)
            w = vff2 + u / b
            v = w ** 0.5 if w > 0.0 else 0.0
        else:
            u = dterm = 0.0
            v = v_ff
        flags = 0
        if v < p["v_min"]:
            v = p["v_min"]
            flags |= SAT_LOW
        elif v > p["v_max"]:
            v = p["v_max"]
            flags |= SAT_HIGH
        v0 = self.v_ref
        if v > v0 + self._dv:
            v = v0 + self._dv
            flags |= RATE
        elif v < v0 - self._dv:
            v = v0 - self._dv
            flags |= RATE
        # ---- commit (nothing above changed the state)
        if engage:
            u_applied = b * (v * v - vff2)
            pid.update(e, d_meas, dterm, u, u_applied, d_ref)
        else:
            u_applied = 0.0
        self._engaged = engage
        self._t = t1
        self.v_ref = v
        self.d_ref = d_ref
        self.error = e
        self.v_ff = v_ff
        self.force = u_applied
        self.integrator = pid.integral
        self.engaged = 1.0 if engage else 0.0
        if flags != self._flags:
            self._set_flags(flags, t1)

    def _set_flags(self, flags: int, t: float) -> None:
        started = flags & ~self._flags
        self._flags = flags
        self.saturated = 1.0 if flags & (SAT_LOW | SAT_HIGH) else 0.0
        self.rate_limited = 1.0 if flags & RATE else 0.0
        for bit, (severity, text) in _EPISODE.items():
            if started & bit:
                self._log(severity, f"{text.format(**self.params)} from t = {t:.9g} s "
                                    f"(logged once until it ends)")

    # ------------------------------------------------------------- state
    def get_state(self) -> dict:
        """Time, PID state, engagement and limit flags, outputs (JSON-serialisable)."""
        s = {"t": self._t, "pid": self._pid.get_state(), "engaged_state": self._engaged,
             "flags": self._flags}
        for name in _OUT:
            s[name] = getattr(self, name)
        return s

    def set_state(self, state: dict) -> None:
        missing = [k for k in ("t", "pid", "engaged_state", "flags") + _OUT if k not in state]
        if missing:
            raise StepError(f"state lacks {', '.join(missing)}")
        # convert everything first: a malformed state raises before anything is changed
        pid = [float(x) for x in state["pid"]]
        if len(pid) != 3:
            raise StepError(f"state['pid'] has {len(pid)} entries, expected 3")
        t, engaged, flags = float(state["t"]), bool(state["engaged_state"]), int(state["flags"])
        outputs = {name: float(state[name]) for name in _OUT}
        self._pid.set_state(pid)
        self._t, self._engaged, self._flags = t, engaged, flags
        for name, value in outputs.items():
            setattr(self, name, value)
