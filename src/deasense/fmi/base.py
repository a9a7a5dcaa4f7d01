"""The generic pythonfmu adapter: one core, declared once, exposed through FMI 2.0 CS.

An FMU class is ``class X(CoreAdapter): CORE = XCore``.  Everything else, the
variables, units, ranges, descriptions, model structure, parameter validation,
error reporting and FMU state, comes from the core's declarations
(:mod:`deasense.params`), so the adapter adds no behaviour of its own: the
system stepped without FMI (:mod:`deasense.system`) gives identical numbers.

Status mapping (pythonfmu 0.7.0, measured): a ``do_step`` that returns False is
reported to the host as ``fmi2Discard``; a Python exception escaping any callback
becomes ``fmi2Fatal`` and poisons every instance in the process.  So no exception
ever leaves this adapter: a refused step logs an error-category message (naming
the input, the value and the time) and returns False, leaving the core untouched,
so the host may correct the input and repeat the step.  Invalid parameters are
reported when initialization ends and every later step is refused with the same
message.
"""
from __future__ import annotations

import math
from operator import attrgetter
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .. import __version__
from ..errors import DeasenseError
from .units import UNITS

_STATUS = {"info": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}


class CoreAdapter(Fmi2Slave):
    """Base of the three FMUs; subclasses set CORE, DESCRIPTION and the default experiment."""

    CORE = None
    DESCRIPTION = ""
    STOP_TIME = 1.0
    STEP_SIZE = 50e-6

    author = "deasense developers"
    license = "MIT"
    version = __version__

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        core = self.CORE
        self.description = self.DESCRIPTION
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self.STOP_TIME,
                                                    step_size=self.STEP_SIZE)
        self._specs = {}
        for p in core.PARAMETERS:
            setattr(self, p.name, p.default)
            self._specs[p.name] = p
            desc = p.description
            if p.choices:
                desc += " (" + "; ".join(f"{k}: {v}" for k, v in p.choices.items()) + ")"
            if p.integer:
                var = Integer(p.name, causality=Fmi2Causality.parameter,
                              variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                              description=desc)
            else:
                var = Real(p.name, causality=Fmi2Causality.parameter,
                           variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                           description=desc)
            self.register_variable(var)
        for s in core.INPUTS:
            setattr(self, s.name, s.start)
            self._specs[s.name] = s
            self.register_variable(Real(s.name, causality=Fmi2Causality.input,
                                        description=s.description))
        for s in core.OUTPUTS:
            self._specs[s.name] = s
            self.register_variable(Real(s.name, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        description=s.description,
                                        getter=self._output_getter(s.name)))
        self._read_inputs = attrgetter(*[s.name for s in core.INPUTS])
        self._t0 = 0.0
        self._error = None
        self._core_params = {}
        # A core exists from instantiation on, so outputs can be read at any time;
        # it is rebuilt from the parameters when initialization mode ends.
        self._core = core()
        self._core.initialize(0.0)

    def _output_getter(self, name):
        return lambda: getattr(self._core, name)

    # ---- FMI life cycle -------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = float(start_time or 0.0)

    def exit_initialization_mode(self):
        params = {p.name: getattr(self, p.name) for p in self.CORE.PARAMETERS}
        try:
            core = self.CORE(**params)
            core.initialize(self._t0)
        except DeasenseError as exc:
            self._error = f"{self.instance_name}: {exc}"
            self.log(self._error, Fmi2Status.error)
            return
        except Exception as exc:  # never let an exception become fmi2Fatal
            self._error = f"{self.instance_name}: internal error during initialization: {exc!r}"
            self.log(self._error, Fmi2Status.error)
            return
        self._core = core
        self._core_params = params
        self._drain()

    def do_step(self, current_time, step_size):
        if self._error is not None:
            self.log(f"{self._error}; step at t = {current_time:.9g} s refused", Fmi2Status.error)
            return False
        core = self._core
        try:
            inputs = self._read_inputs(self)
            if len(self.CORE.INPUTS) == 1:
                core.step(current_time, step_size, inputs)
            else:
                core.step(current_time, step_size, *inputs)
        except DeasenseError as exc:
            self.log(f"{self.instance_name}: {exc}", Fmi2Status.error)
            self._drain()
            return False
        except Exception as exc:
            self.log(f"{self.instance_name}: internal error at t = {current_time:.9g} s: {exc!r}",
                     Fmi2Status.error)
            return False
        if getattr(core, "messages", None):
            self._drain()
        return True

    def _drain(self):
        messages = getattr(self._core, "messages", None)
        if messages:
            for severity, text in messages:
                self.log(f"{self.instance_name}: {text}", _STATUS.get(severity, Fmi2Status.ok))
            messages.clear()

    # ---- FMU state: parameters, inputs and the whole core state ---------------------
    def _get_fmu_state(self):
        return {
            "parameters": {p.name: getattr(self, p.name) for p in self.CORE.PARAMETERS},
            "inputs": {s.name: getattr(self, s.name) for s in self.CORE.INPUTS},
            "core_parameters": dict(self._core_params),
            "core": self._core.get_state(),
            "t0": self._t0,
            "error": self._error,
        }

    def _set_fmu_state(self, state):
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
        self._error = state["error"]

    # ---- model description ----------------------------------------------------------
    def to_xml(self, model_options=dict()):
        """pythonfmu's description plus units, ranges, UnitDefinitions and a full ModelStructure."""
        root = super().to_xml(model_options)
        used = set()
        variables = root.find("ModelVariables")
        index = {}
        for pos, sv in enumerate(variables, start=1):
            name = sv.get("name")
            index[name] = pos
            spec = self._specs[name]
            typ = sv[0]
            unit = spec.unit
            if typ.tag == "Real" and unit:
                if unit not in UNITS:
                    raise ValueError(f"{name}: unit {unit!r} has no definition in fmi/units.py")
                typ.set("unit", unit)
                used.add(unit)
            for attr, value in (("min", getattr(spec, "minimum", None)),
                                ("max", getattr(spec, "maximum", None))):
                if value is not None and math.isfinite(value):
                    typ.set(attr, str(int(value)) if typ.tag == "Integer" else f"{value:.16g}")
        if used:
            defs = Element("UnitDefinitions")
            for unit in sorted(used):
                u = SubElement(defs, "Unit", name=unit)
                SubElement(u, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
            pos = list(root).index(root.find("CoSimulation")) + 1
            root.insert(pos, defs)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        outputs = [index[s.name] for s in self.CORE.OUTPUTS]
        out_node = SubElement(structure, "Outputs")
        for i in outputs:
            # No direct feedthrough: outputs change only in doStep, never with an input.
            SubElement(out_node, "Unknown", index=str(i), dependencies="")
        init_node = SubElement(structure, "InitialUnknowns")
        for i in sorted(outputs):
            SubElement(init_node, "Unknown", index=str(i))
        return root
