"""The generic pythonfmu3 adapter: one core, declared once, exposed through FMI 3.0 CS.

The FMI 3.0 twin of :mod:`deasense.fmu.fmi2.adapter`.  An FMU class is
``class X(CoreAdapter3): CORE = XCore``; the variables (Float64, Int32 for integer
parameters), units, ranges, descriptions, model structure, parameter validation,
error reporting and FMU state all come from the core's declarations
(:mod:`deasense.core.params`), so the adapter adds no behaviour of its own.

No exception ever leaves this adapter: a refused step logs an error-category message
(naming the input, the value and the time) and returns False, leaving the core
untouched, so the host may correct the input and repeat the step.  Invalid parameters
are logged when initialization ends and ``exit_initialization_mode`` returns False; a
refused FMU state returns False from ``_set_fmu_state``.

Statuses: the FMUs' binary is the project's own (``deasense/fmu/native``, its FMI 3
front end), which maps each False to fmi3Error, checks value references, types and
causalities itself, and passes the start time of ``fmi3EnterInitializationMode`` to
:meth:`CoreAdapter3.setup_experiment`.  With pythonfmu3's binary (the fallback without a
C compiler, measured with pythonfmu3 0.3.4):

* a False ``do_step`` is ``fmi3Discard``; every other callback can only return
  ``fmi3OK`` or, when a Python exception escapes, ``fmi3Fatal`` (after which
  pythonfmu3 releases the instance's Python objects twice and crashes the host at
  ``fmi3FreeInstance``), so invalid parameters show at the first step;
* the start time never reaches Python: the cores start at t0 = 0;
* pythonfmu3 raises TypeError/KeyError for a value reference of another type or an
  unknown one, so the accessors are guarded here (logged as an error; every later step
  is refused), as is the decoding of a serialized state.

FMI 3.0 requires exactly one independent variable (``fmpy validate``): ``time``, value
reference 0, the last communication point (t0, then t + h after each accepted step),
part of the FMU state.  The other variables follow in the order of the FMI 2 model
description (so their value references are one higher).  ``fmi3Reset`` constructs a
new instance of the class (``__init__`` again).  FMU state is the Python object returned
by ``_get_fmu_state``; serialization is ``json.dumps`` of it (the cores' states are
JSON-serialisable by contract).
"""
from __future__ import annotations

import ctypes
import math
from operator import attrgetter
from xml.etree.ElementTree import SubElement

from pythonfmu3 import (DefaultExperiment, Float64, Fmi3Causality, Fmi3Initial, Fmi3Slave,
                        Fmi3Status, Fmi3Variability, Int32, Unit)

from ... import __version__
from ..binding import CoreBinding
from ..units import UNITS

_STATUS = {"info": Fmi3Status.ok, "warning": Fmi3Status.warning, "error": Fmi3Status.error}


class CoreAdapter3(CoreBinding, Fmi3Slave):
    """Base of the FMI 3 FMUs; subclasses set CORE, DESCRIPTION and the stop time."""

    STATUS = _STATUS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # Fmi3SlaveBase.__init__ sets these as instance attributes (None), so set them after it.
        self.author, self.license = self.AUTHOR, self.LICENSE
        self.version = __version__
        self.description = self.DESCRIPTION
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self.STOP_TIME,
                                                    step_size=self.STEP_SIZE)
        self._bind_core()
        self._fast_get = {}
        self._out_vr = None
        self._outputs = frozenset(o.name for o in self.CORE.OUTPUTS)
        used = set()
        # FMI 3.0 requires exactly one independent variable: the time of the last
        # communication point (t0, then t + h after each accepted step).
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous,
                                       description="simulation time",
                                       unit=self._unit("time", "s", used),
                                       getter=lambda: self._time))

        def parameter(p, desc):
            if p.integer:
                return Int32(p.name, causality=Fmi3Causality.parameter,
                             variability=Fmi3Variability.fixed, initial=Fmi3Initial.exact,
                             description=desc)
            return Float64(p.name, causality=Fmi3Causality.parameter,
                           variability=Fmi3Variability.fixed, initial=Fmi3Initial.exact,
                           description=desc, unit=self._unit(p.name, p.unit, used))

        self._register_core(
            parameter,
            lambda s: Float64(s.name, causality=Fmi3Causality.input,
                              variability=Fmi3Variability.continuous, description=s.description,
                              unit=self._unit(s.name, s.unit, used)),
            lambda s, getter: Float64(s.name, causality=Fmi3Causality.output,
                                      variability=Fmi3Variability.continuous,
                                      description=s.description,
                                      unit=self._unit(s.name, s.unit, used), getter=getter))
        self.register_units([Unit(u, **UNITS[u]) for u in sorted(used)])

    @staticmethod
    def _unit(name, unit, used):
        if not unit:
            return None
        if unit not in UNITS:
            raise ValueError(f"{name}: unit {unit!r} has no definition in fmu/units.py")
        used.add(unit)
        return unit

    # ---- FMI life cycle: the shared CoreBinding does the work -------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        # called by the project's binary from fmi3EnterInitializationMode (pythonfmu3's
        # binary never calls it: the start time stays 0)
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        return self._exit_initialization()

    def do_step(self, current_time, step_size):
        return self._step(current_time, step_size)

    def _get_fmu_state(self):
        return self._state()

    def _set_fmu_state(self, state):
        return self._restore(state)

    def get_float64(self, vrs):
        # The host reads the same outputs every step; pythonfmu3's get_float64 looks up,
        # type-checks and calls one getter per variable.  A request for outputs only is
        # answered by one attrgetter over the core (cached per request), the rest by the
        # guarded pythonfmu3 accessor.
        key = tuple(vrs)
        get = self._fast_get.get(key)
        if get is None:
            if not key or len(self._fast_get) >= 64:
                return self._guarded_get_float64(vrs)
            names = self._output_names(key)
            if names is None:
                return self._guarded_get_float64(vrs)
            get = self._fast_get[key] = attrgetter(*names)
        values = get(self._core)
        return list(map(float, values)) if len(key) > 1 else [float(values)]

    def _output_names(self, key):
        if self._out_vr is None:
            self._out_vr = {vr: v.name for vr, v in self.vars.items() if v.name in self._outputs}
        names = [self._out_vr.get(vr) for vr in key]
        return None if None in names else names

    # ---- value access: a wrong value reference must not become fmi3Fatal ------------
    # (the project's binary never passes one; this guards pythonfmu3's binary)
    # pythonfmu3 raises TypeError/KeyError for a reference of another type or an unknown
    # one; escaping, that is fmi3Fatal and fmi3FreeInstance then crashes the host
    # (measured).  Instead the call is logged as an error and the instance refuses
    # every later step (a setter or getter cannot return a status from Python).
    def _bad_access(self, what, vrs, exc):
        self._error = (f"{self.instance_name}: {what} of value reference(s) {list(vrs)} failed: "
                       f"{type(exc).__name__}: {exc}")
        self._log_error(self._error)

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


CoreAdapter3._guarded_get_float64 = _guarded_getter("get_float64", math.nan)
for _name, _zero in (("get_int32", 0), ("get_int64", 0), ("get_uint64", ctypes.c_uint64(0)),
                     ("get_boolean", False), ("get_string", "")):
    setattr(CoreAdapter3, _name, _guarded_getter(_name, _zero))
for _name in ("set_float64", "set_int32", "set_int64", "set_uint64", "set_boolean", "set_string"):
    setattr(CoreAdapter3, _name, _guarded_setter(_name))
del _name, _zero
