"""The generic pythonfmu adapter: one core, declared once, exposed through FMI 2.0 CS.

An FMU class is ``class X(CoreAdapter): CORE = XCore``.  Everything else, the
variables, units, ranges, descriptions, model structure, parameter validation,
error reporting and FMU state, comes from the core's declarations
(:mod:`deasense.params`), so the adapter adds no behaviour of its own: the
system stepped without FMI (:mod:`deasense.system`) gives identical numbers.

No exception ever leaves this adapter: a refused step logs an error-category
message (naming the input, the value and the time) and returns False, leaving the
core untouched, so the host may correct the input and repeat the step.  Invalid
parameters are logged when initialization ends, ``exit_initialization_mode``
returns False and every later step is refused with the same message; a refused FMU
state returns False from ``_set_fmu_state``.

Statuses: the FMUs' binary is the project's own (``deasense/fmu/native``), which
maps each False to fmi2Error and checks value references, types and causalities
itself.  With pythonfmu 0.7.0's binary (the fallback without a C compiler) a False
``do_step`` is ``fmi2Discard``, the other False results are not seen, and an
exception escaping a callback is ``fmi2Fatal``.
"""
from __future__ import annotations

import math
from operator import attrgetter
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from ... import __version__
from ..binding import CoreBinding
from ..units import UNITS

_STATUS = {"info": Fmi2Status.ok, "warning": Fmi2Status.warning, "error": Fmi2Status.error}


class CoreAdapter(CoreBinding, Fmi2Slave):
    """Base of the three FMUs; subclasses set CORE, DESCRIPTION and the default experiment."""

    STATUS = _STATUS
    version = __version__

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author, self.license = self.AUTHOR, self.LICENSE
        self.description = self.DESCRIPTION
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=self.STOP_TIME,
                                                    step_size=self.STEP_SIZE)
        self._bind_core()
        self._fast_get = {}
        self._out_vr = None
        self._outputs = frozenset(o.name for o in self.CORE.OUTPUTS)
        self._register_core(
            lambda p, desc: (Integer if p.integer else Real)(
                p.name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                initial=Fmi2Initial.exact, description=desc),
            lambda s: Real(s.name, causality=Fmi2Causality.input, description=s.description),
            lambda s, getter: Real(s.name, causality=Fmi2Causality.output,
                                   variability=Fmi2Variability.continuous,
                                   description=s.description, getter=getter))

    # ---- FMI life cycle: the shared CoreBinding does the work -------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = float(start_time or 0.0)

    def exit_initialization_mode(self):
        return self._exit_initialization()

    def do_step(self, current_time, step_size):
        return self._step(current_time, step_size)

    def get_real(self, vrs):
        # The host reads the same outputs every step; pythonfmu's get_real looks up, type-checks
        # and calls one getter per variable.  A request for outputs only is answered by one
        # attrgetter over the core (cached per request), the rest by pythonfmu as before.
        key = tuple(vrs)
        get = self._fast_get.get(key)
        if get is None:
            if not key or len(self._fast_get) >= 64:
                return super().get_real(vrs)
            names = self._output_names(key)
            if names is None:
                return super().get_real(vrs)
            get = self._fast_get[key] = attrgetter(*names)
        values = get(self._core)
        return list(map(float, values)) if len(key) > 1 else [float(values)]

    def _output_names(self, key):
        if self._out_vr is None:
            self._out_vr = {v.value_reference: v.name for v in self.vars.values()
                            if v.name in self._outputs}
        names = [self._out_vr.get(vr) for vr in key]
        return None if None in names else names

    def _get_fmu_state(self):
        return self._state()

    def _set_fmu_state(self, state):
        return self._restore(state)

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
                    raise ValueError(f"{name}: unit {unit!r} has no definition in fmu/units.py")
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
