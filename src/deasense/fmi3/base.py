"""The generic pythonfmu3 adapter: one core, declared once, exposed through FMI 3.0 CS.

The FMI 3.0 twin of :mod:`deasense.fmi.base`.  An FMU class is
``class X(CoreAdapter3): CORE = XCore``; the variables (Float64, Int32 for integer
parameters), units, ranges, descriptions, model structure, parameter validation,
error reporting and FMU state all come from the core's declarations
(:mod:`deasense.params`), so the adapter adds no behaviour of its own.

Measured with pythonfmu3 0.3.4 (see tests/test_fmi3.py):

* ``do_step`` returning False is reported as ``fmi3Discard`` ("not successful, the
  FMU is in the same state as before the call, the computation can continue");
  an object with a ``status`` attribute (``Fmi3StepResult``) is passed through as
  is.  Every other callback can only return ``fmi3OK`` or, when a Python
  exception escapes, ``fmi3Fatal`` -- after which pythonfmu3 has released the
  instance's Python objects and ``fmi3FreeInstance`` releases them once more.
  So no exception ever leaves this adapter: a refused step logs an
  error-category message (naming the input, the value and the time) and returns
  False, leaving the core untouched, so the host may correct the input and
  repeat the step.  Invalid parameters are reported when initialization ends and
  every later step is refused with the same message.
* The start time given to ``fmi3EnterInitializationMode`` is not passed on to
  Python (``setup_experiment`` is never called), so the cores are initialized at
  t0 = 0 (the DefaultExperiment start time).  A core that checks its time (the
  plant) refuses a first step at another time with a message saying so.
* The same holds for the value accessors: pythonfmu3 raises TypeError/KeyError for
  a value reference of another type or an unknown one, so they are guarded here
  (logged as an error; every later step is refused), as is ``_set_fmu_state``
  and the decoding of a serialized state.
* FMI 3.0 requires exactly one independent variable (``fmpy validate``): ``time``,
  value reference 0, the last communication point (t0, then t + h after each
  accepted step), part of the FMU state.  The other variables follow in the order
  of the FMI 2 model description (so their value references are one higher).
* ``fmi3Reset`` constructs a new instance of the class (``__init__`` again).
* FMU state is the Python object returned by ``_get_fmu_state``; serialization is
  ``json.dumps`` of it (the cores' states are JSON-serialisable by contract).
"""
from __future__ import annotations

import ctypes
import math
from operator import attrgetter
from xml.etree.ElementTree import SubElement

from pythonfmu3 import (DefaultExperiment, Float64, Fmi3Causality, Fmi3Initial, Fmi3Slave,
                        Fmi3Status, Fmi3Variability, Int32, Unit)

from .. import __version__
from ..errors import DeasenseError
from ..fmi.units import UNITS

_STATUS = {"info": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}


class CoreAdapter3(Fmi3Slave):
    """Base of the three FMI 3 FMUs; subclasses set CORE, DESCRIPTION and the stop time."""

    CORE = None
    DESCRIPTION = ""
    STOP_TIME = 1.0
    STEP_SIZE = 50e-6

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        core = self.CORE
        # Fmi3SlaveBase.__init__ sets these as instance attributes (None), so set them after it.
        self.author = "deasense developers"
        self.license = "MIT"
        self.version = __version__
        self.description = self.DESCRIPTION
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self.STOP_TIME,
                                                    step_size=self.STEP_SIZE)
        self._specs = {}
        used = set()
        # FMI 3.0 requires exactly one independent variable: the time of the last
        # communication point (t0, then t + h after each accepted step).
        self._time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time",
                                       unit=self._unit("time", "s", used),
                                       getter=lambda: self._time))
        for p in core.PARAMETERS:
            setattr(self, p.name, p.default)
            self._specs[p.name] = p
            desc = p.description
            if p.choices:
                desc += " (" + "; ".join(f"{k}: {v}" for k, v in p.choices.items()) + ")"
            if p.integer:
                var = Int32(p.name, causality=Fmi3Causality.parameter,
                            variability=Fmi3Variability.fixed, initial=Fmi3Initial.exact,
                            description=desc)
            else:
                var = Float64(p.name, causality=Fmi3Causality.parameter,
                              variability=Fmi3Variability.fixed, initial=Fmi3Initial.exact,
                              description=desc, unit=self._unit(p.name, p.unit, used))
            self.register_variable(var)
        for s in core.INPUTS:
            setattr(self, s.name, s.start)
            self._specs[s.name] = s
            self.register_variable(Float64(s.name, causality=Fmi3Causality.input,
                                           variability=Fmi3Variability.continuous,
                                           description=s.description,
                                           unit=self._unit(s.name, s.unit, used)))
        for s in core.OUTPUTS:
            self._specs[s.name] = s
            self.register_variable(Float64(s.name, causality=Fmi3Causality.output,
                                           variability=Fmi3Variability.continuous,
                                           description=s.description,
                                           unit=self._unit(s.name, s.unit, used),
                                           getter=self._output_getter(s.name)))
        self.register_units([Unit(u, **UNITS[u]) for u in sorted(used)])
        self._read_inputs = attrgetter(*[s.name for s in core.INPUTS])
        self._t0 = 0.0
        self._error = None
        self._core_params = {}
        # A core exists from instantiation on, so outputs can be read at any time;
        # it is rebuilt from the parameters when initialization mode ends.
        self._core = core()
        self._core.initialize(0.0)

    @staticmethod
    def _unit(name, unit, used):
        if not unit:
            return None
        if unit not in UNITS:
            raise ValueError(f"{name}: unit {unit!r} has no definition in fmi/units.py")
        used.add(unit)
        return unit

    def _output_getter(self, name):
        return lambda: getattr(self._core, name)

    # ---- FMI life cycle -------------------------------------------------------------
    def exit_initialization_mode(self):
        params = {p.name: getattr(self, p.name) for p in self.CORE.PARAMETERS}
        try:
            core = self.CORE(**params)
            core.initialize(self._t0)
        except DeasenseError as exc:
            self._error = f"{self.instance_name}: {exc}"
            self.log(self._error, Fmi3Status.error)
            return
        except Exception as exc:  # never let an exception become fmi3Fatal
            self._error = f"{self.instance_name}: internal error during initialization: {exc!r}"
            self.log(self._error, Fmi3Status.error)
            return
        self._core = core
        self._core_params = params
        self._drain()

    def do_step(self, current_time, step_size):
        if self._error is not None:
            self.log(f"{self._error}; step at t = {current_time:.9g} s refused", Fmi3Status.error)
            return False
        core = self._core
        try:
            inputs = self._read_inputs(self)
            if len(self.CORE.INPUTS) == 1:
                core.step(current_time, step_size, inputs)
            else:
                core.step(current_time, step_size, *inputs)
        except DeasenseError as exc:
            self.log(f"{self.instance_name}: {exc}", Fmi3Status.error)
            self._drain()
            return False
        except Exception as exc:
            self.log(f"{self.instance_name}: internal error at t = {current_time:.9g} s: {exc!r}",
                     Fmi3Status.error)
            return False
        self._time = current_time + step_size
        if getattr(core, "messages", None):
            self._drain()
        return True

    def _drain(self):
        messages = getattr(self._core, "messages", None)
        if messages:
            for severity, text in messages:
                self.log(f"{self.instance_name}: {text}", _STATUS.get(severity, Fmi3Status.ok))
            messages.clear()

    # ---- FMU state: parameters, inputs and the whole core state ---------------------
    def _get_fmu_state(self):
        return {
            "parameters": {p.name: getattr(self, p.name) for p in self.CORE.PARAMETERS},
            "inputs": {s.name: getattr(self, s.name) for s in self.CORE.INPUTS},
            "core_parameters": dict(self._core_params),
            "core": self._core.get_state(),
            "t0": self._t0,
            "time": self._time,
            "error": self._error,
        }

    def _set_fmu_state(self, state):
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])
            for name, value in state["parameters"].items():
                setattr(self, name, value)
            for name, value in state["inputs"].items():
                setattr(self, name, value)
            if self._core_params != state["core_parameters"]:
                self._core_params = dict(state["core_parameters"])
                self._core = self.CORE(**self._core_params)
                self._core.initialize(state["t0"])
            self._core.set_state(state["core"])
            self._t0 = state["t0"]
            self._time = state["time"]
            self._error = state["error"]
        except Exception as exc:  # a foreign or corrupt state: refuse every later step
            self._error = f"{self.instance_name}: cannot restore the FMU state: {exc}"
            self.log(self._error, Fmi3Status.error)

    # ---- value access: a wrong value reference must not become fmi3Fatal ------------
    # pythonfmu3 raises TypeError/KeyError for a reference of another type or an unknown
    # one; escaping, that is fmi3Fatal and fmi3FreeInstance then crashes the host
    # (measured).  Instead the call is logged as an error and the instance refuses
    # every later step (a setter or getter cannot return a status from Python).
    def _bad_access(self, what, vrs, exc):
        self._error = f"{self.instance_name}: {what} of value reference(s) {list(vrs)} failed: {type(exc).__name__}: {exc}"
        self.log(self._error, Fmi3Status.error)

    @staticmethod
    def _fmu_state_from_bytes(state):
        try:
            return Fmi3Slave._fmu_state_from_bytes(state)
        except Exception as exc:  # _set_fmu_state reports it
            return {"invalid": f"cannot decode a serialized FMU state: {exc!r}"}

    # ---- model description ----------------------------------------------------------
    def to_xml(self, model_options=dict()):
        """pythonfmu3's description plus ranges and a ModelStructure without feedthrough."""
        root = super().to_xml(model_options)
        for sv in root.find("ModelVariables"):
            spec = self._specs.get(sv.get("name"))  # None for the independent variable
            for attr, value in (("min", getattr(spec, "minimum", None)),
                                ("max", getattr(spec, "maximum", None))):
                if value is not None and math.isfinite(value):
                    sv.set(attr, str(int(value)) if sv.tag == "Int32" else f"{value:.16g}")
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = [self._vr(s.name) for s in self.CORE.OUTPUTS]
        for vr in outputs:
            # No direct feedthrough: outputs change only in doStep, never with an input.
            SubElement(structure, "Output", valueReference=str(vr), dependencies="")
        for vr in sorted(outputs):
            SubElement(structure, "InitialUnknown", valueReference=str(vr))
        return root

    def _vr(self, name):
        for vr, var in self.vars.items():
            if var.name == name:
                return vr
        raise KeyError(name)


def _guarded_getter(name, zero):
    base = getattr(Fmi3Slave, name)

    def getter(self, vrs):
        try:
            return base(self, vrs)
        except Exception as exc:
            self._bad_access(name, vrs, exc)
            return [zero] * len(vrs)
    getter.__name__ = name
    return getter


def _guarded_setter(name):
    base = getattr(Fmi3Slave, name)

    def setter(self, vrs, values):
        try:
            base(self, vrs, values)
        except Exception as exc:
            self._bad_access(name, vrs, exc)
    setter.__name__ = name
    return setter


for _name, _zero in (("get_float64", math.nan), ("get_int32", 0), ("get_int64", 0),
                     ("get_uint64", ctypes.c_uint64(0)), ("get_boolean", False), ("get_string", "")):
    setattr(CoreAdapter3, _name, _guarded_getter(_name, _zero))
for _name in ("set_float64", "set_int32", "set_int64", "set_uint64", "set_boolean", "set_string"):
    setattr(CoreAdapter3, _name, _guarded_setter(_name))
del _name, _zero
