"""SpringLoadCore: a preloaded spring and damper pressing on the actuator's inner frame.

The simplest load a machine puts on a DEA (a valve seat spring, a pump membrane's
stiffness, a gripper's contact): the force on the actuator, positive out of plane (the
direction in which the stroke d grows, the sign of the plant's ``F_ext``), is

    F = -( F_pre + k (d - d_0) + c velocity ),     F_pre = preload (+ step_force from step_time),

so a positive preload, stiffness and damping all push the frame back towards the flat
membrane.  A negative stiffness (a second bistable element) is allowed.

Timing: ``step(t, h, d, velocity)`` receives the actuator's stroke and velocity at t and
gives the force at t + h (the contract of every FMU here).  With ``predict`` = 1 (default)
the spring acts on the stroke extrapolated to t + h, d + h velocity, which removes the
communication step's delay from the spring term to first order: a spring force delayed by
tau acts like a negative damping k tau, which at a 1 ms step and k = 300 N/m (0.45 N.s/m)
nearly cancels the membrane's damping (0.61 N.s/m).  At t0 the stroke is not known yet, so
the output is the force at d = d_0 at rest, -F_pre.

Standard library only: this module runs inside the FMU.
"""
from __future__ import annotations

from ..errors import StepError
from ..params import CoreBase, Param, Signal, check_finite, check_step, resolve, time_tolerance

_INF = float("inf")

PARAMETERS: tuple[Param, ...] = (
    Param("preload", 0.0, "N", "force of the load at d = d_0, at rest, pushing the frame back "
          "towards the flat membrane (negative: pulling it out of plane)", -100.0, 100.0),
    Param("stiffness", 0.0, "N/m", "rate of the load's spring (its force against the stroke grows "
          "by this much per metre of d above d_0)", -1e6, 1e6),
    Param("d_0", 0.0, "m", "stroke at which the spring's force is the preload", -0.1, 0.1),
    Param("damping", 0.0, "N.s/m", "viscous damping of the load, against the velocity", 0.0, 1e3),
    Param("step_time", 0.0, "s", "time from which step_force is added to the preload", 0.0, 1e9),
    Param("step_force", 0.0, "N", "load step: added to the preload from step_time on (0: none)",
          -100.0, 100.0),
    Param("predict", 1, "", "stroke the spring acts on for the output at t + h: 1 d + h velocity "
          "(extrapolated from t); 0 d received at t (one communication step of delay)", 0, 1,
          integer=True, choices={0: "the stroke received at t", 1: "extrapolated to t + h"}),
)

INPUTS: tuple[Signal, ...] = (
    Signal("d", "m", "the actuator's stroke (positive out of plane)", 0.0),
    Signal("velocity", "m/s", "the actuator's stroke velocity dd/dt", 0.0),
)

OUTPUTS: tuple[Signal, ...] = (
    Signal("F", "N", "force of the load on the actuator's inner frame, positive out of plane "
           "(connect to the actuator's F_ext)"),
)


class SpringLoadCore(CoreBase):
    """Preload, linear spring and viscous damper on the stroke (see the module docstring)."""

    PARAMETERS = PARAMETERS
    INPUTS = INPUTS
    OUTPUTS = OUTPUTS

    def __init__(self, **params):
        p = resolve(PARAMETERS, params)
        self.params = p
        self._k = (p["preload"], p["stiffness"], p["d_0"], p["damping"], p["step_time"],
                   p["step_force"], p["predict"])
        self.messages = []
        self.initialize(0.0)

    def initialize(self, t0: float = 0.0) -> None:
        """The force at d = d_0 at rest (the stroke is not known before the first step)."""
        if not t0 - t0 == 0.0:
            raise StepError(f"initial time t0 = {t0!r} is not finite")
        pre, _, _, _, t_step, f_step, _ = self._k
        self.t0 = self._t = float(t0)
        self.F = -(pre + (f_step if t0 >= t_step else 0.0))

    def step(self, t: float, h: float, d: float, velocity: float) -> None:
        """The force at t + h from the stroke and velocity received at t."""
        if not (0.0 < h < _INF) or t - t != 0.0:
            check_step(t, h)
        if d - d != 0.0:
            check_finite("d", d, t)
        if velocity - velocity != 0.0:
            check_finite("velocity", velocity, t)
        now = self._t
        if abs(t - now) > time_tolerance(h, now):
            check_step(t, h, now=now, core="load")
        pre, k, d0, c, t_step, f_step, predict = self._k
        t1 = t + h
        if t1 >= t_step:
            pre += f_step
        x = d + h * velocity if predict else d
        self.F = -(pre + k * (x - d0) + c * velocity)
        self._t = t1

    def get_state(self) -> dict:
        """The time reached and the output (JSON-serialisable)."""
        return {"t": self._t, "F": self.F}

    def set_state(self, state: dict) -> None:
        """Exact restore of :meth:`get_state`."""
        try:
            t, f = float(state["t"]), float(state["F"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StepError(f"malformed load state: {exc!r}") from exc
        self._t, self.F = t, f
