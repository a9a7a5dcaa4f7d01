"""What an FMU adapter does with its core, the same for FMI 2.0 and FMI 3.0.

:class:`CoreBinding` is mixed into both pythonfmu adapters (:mod:`deasense.fmi.base`,
:mod:`deasense.fmi3.base`); it knows nothing of pythonfmu.  It keeps the parameters
and inputs as attributes (pythonfmu's registered variables read and write them),
builds the core from the parameters when initialization ends, steps it, turns the
core's errors into a logged refusal that leaves everything untouched, forwards the
core's messages, and saves/restores the whole state.  The subclass provides
pythonfmu's ``log(text, status)``, the status values in ``STATUS`` and
``instance_name``.

No exception ever leaves these methods: in both pythonfmu versions an escaping
exception becomes a fatal status (and, measured with pythonfmu3, a crash of the
host at fmi3FreeInstance).

Outcomes are also *returned*: ``_exit_initialization`` and ``_restore`` return False
on failure, like ``_step``.  The project's own FMI 2 binary
(``deasense/fmu/native/fmi2_python.c``) turns that into fmi2Error and sets
``_statuses_from_results`` on the instance; pythonfmu's binaries ignore those return
values, so without that flag a refused FMU state also refuses every later step (the
only way left to make the host notice).
"""
from __future__ import annotations

from operator import attrgetter

from ..core.errors import DeasenseError


class CoreBinding:
    """Mixed into both FMI adapters: the core's life cycle, refusals, messages and state."""

    CORE = None
    #: {"info": ok, "warning": warning, "error": error} in the pythonfmu version's enum
    STATUS: dict = {}
    #: set by the entry module generated from the table of FMUs (deasense.fmu.build)
    DESCRIPTION = ""
    STOP_TIME = 1.0
    STEP_SIZE = 50e-6
    AUTHOR = "deasense developers"
    LICENSE = "MIT"
    #: set True on the instance by a binary that reports returned failures as statuses
    _statuses_from_results = False

    def _bind_core(self):
        core = self.CORE
        for p in core.PARAMETERS:
            setattr(self, p.name, p.default)
        for s in core.INPUTS:
            setattr(self, s.name, s.start)
        self._read_inputs = attrgetter(*[s.name for s in core.INPUTS])
        self._single_input = len(core.INPUTS) == 1
        self._t0 = 0.0
        self._time = 0.0     # last communication point reached
        self._error = None   # once set, every step is refused with it
        self._core_params = {}
        # A core exists from instantiation on, so outputs can be read at any time;
        # it is rebuilt from the parameters when initialization mode ends.
        self._core = core()
        self._core.initialize(0.0)

    def _register_core(self, parameter, input_, output):
        """Register the core's declarations as FMI variables, in declaration order
        (parameters, inputs, outputs), through the FMI version's factories:
        ``parameter(param, description)``, ``input_(signal)``, ``output(signal, getter)``.
        ``_specs`` maps each name to its declaration (units, ranges for the description)."""
        core = self.CORE
        self._specs = {}
        for p in core.PARAMETERS:
            self._specs[p.name] = p
            desc = p.description
            if p.choices:
                desc += " (" + "; ".join(f"{k}: {v}" for k, v in p.choices.items()) + ")"
            var = parameter(p, desc)
            if "." in p.name:
                # a part's parameter (plant.C10): one attribute of that name, not an attribute path
                var.getter = lambda name=p.name: getattr(self, name)
                var.setter = lambda value, name=p.name: setattr(self, name, value)
            self.register_variable(var)
        for s in core.INPUTS:
            self._specs[s.name] = s
            self.register_variable(input_(s))
        for s in core.OUTPUTS:
            self._specs[s.name] = s
            self.register_variable(output(s, self._output_getter(s.name)))

    def _output_getter(self, name):
        return lambda: getattr(self._core, name)

    def _log_error(self, text):
        self.log(text, self.STATUS["error"])

    def _exit_initialization(self) -> bool:
        """Build the core from the parameters; False (and a logged error) if they are invalid."""
        params = {p.name: getattr(self, p.name) for p in self.CORE.PARAMETERS}
        try:
            core = self.CORE(**params)
            core.initialize(self._t0)
        except DeasenseError as exc:
            self._error = f"{self.instance_name}: {exc}"
            self._log_error(self._error)
            return False
        except Exception as exc:
            self._error = f"{self.instance_name}: internal error during initialization: {exc!r}"
            self._log_error(self._error)
            return False
        self._core = core
        self._core_params = params
        self._time = self._t0
        self._error = None  # corrected parameters: a retry of the initialization counts
        self._drain()
        return True

    def _step(self, current_time, step_size) -> bool:
        if self._error is not None:
            self._log_error(f"{self._error}; step at t = {current_time:.9g} s refused")
            return False
        core = self._core
        try:
            inputs = self._read_inputs(self)
            if self._single_input:
                core.step(current_time, step_size, inputs)
            else:
                core.step(current_time, step_size, *inputs)
        except DeasenseError as exc:
            self._log_error(f"{self.instance_name}: {exc}")
            self._drain()
            return False
        except Exception as exc:
            # Not a refusal: the core may have stopped half-way through its update, so this
            # instance is marked failed (every later step refused with this message) until
            # a saved state is restored or the FMU is reset.
            self._error = (f"{self.instance_name}: internal error at t = {current_time:.9g} s: "
                           f"{exc!r}")
            self._log_error(self._error)
            return False
        self._time = current_time + step_size
        if getattr(core, "messages", None):
            self._drain()
        return True

    def _drain(self):
        messages = getattr(self._core, "messages", None)
        if messages:
            for severity, text in messages:
                self.log(f"{self.instance_name}: {text}", self.STATUS.get(severity, self.STATUS["info"]))
            messages.clear()

    # ---- FMU state: parameters, inputs and the whole core state ---------------------
    def _identity(self) -> str:
        """What an FMU state of this FMU says it belongs to (a foreign one is refused)."""
        from .. import __version__
        return f"{self.CORE.__name__} {__version__}"

    def _state(self) -> dict:
        return {
            "fmu": self._identity(),
            "parameters": {p.name: getattr(self, p.name) for p in self.CORE.PARAMETERS},
            "inputs": {s.name: getattr(self, s.name) for s in self.CORE.INPUTS},
            "core_parameters": dict(self._core_params),
            "core": self._core.get_state(),
            "t0": self._t0,
            "time": self._time,
            "error": self._error,
        }

    def _restore(self, state) -> bool:
        """Restore a state of :meth:`_state`; all or nothing.  A foreign or corrupt state
        changes nothing and returns False with a logged error."""
        saved = self._state()
        old_core, old_params = self._core, self._core_params
        try:
            if not isinstance(state, dict):
                raise ValueError(f"not an FMU state ({type(state).__name__})")
            if "invalid" in state:
                raise ValueError(state["invalid"])
            if state.get("fmu") != self._identity():
                raise ValueError(f"it belongs to {state.get('fmu') or 'another FMU'!r}, "
                                 f"not {self._identity()!r}")
            for name, value in state["parameters"].items():
                setattr(self, name, value)
            for name, value in state["inputs"].items():
                setattr(self, name, value)
            if self._core_params != state["core_parameters"]:
                self._core_params = dict(state["core_parameters"])
                self._core = self.CORE(**self._core_params)
                self._core.initialize(state["t0"])
            self._core.set_state(state["core"])
            self._t0 = float(state["t0"])
            self._time = float(state["time"])
            self._error = state["error"]
        except Exception as exc:
            self._core, self._core_params = old_core, old_params
            for group in ("parameters", "inputs"):
                for name, value in saved[group].items():
                    setattr(self, name, value)
            self._core.set_state(saved["core"])
            self._t0, self._time, self._error = saved["t0"], saved["time"], saved["error"]
            message = f"{self.instance_name}: cannot restore the FMU state: {exc}"
            self._log_error(message)
            if not self._statuses_from_results:
                # pythonfmu's binaries report success whatever this returns
                self._error = message
            return False
        return True
