"""The common base of every varload FMU (pythonfmu ``Fmi2Slave``).

What it adds to pythonfmu 0.7, once for all units:

* variables declared with unit, description, the values they may take (``Bound``: min / max in
  the modelDescription, checked for every parameter by ``check_parameters``) and -- for outputs
  -- the exact list of inputs they read, so ``to_xml`` writes a complete modelDescription:
  UnitDefinitions, a unit on every physical variable, ModelStructure/Outputs with
  ``dependencies`` and InitialUnknowns;
* feedthrough outputs computed from the current inputs when they are read (no delay);
* the FMU state covers every variable *and* the hidden state named in ``hidden_state``
  (pythonfmu's default saves registered variables only and silently drops the rest);
* errors never raise into pythonfmu (a Python exception there is fmi2Fatal and kills the
  instance): they are logged with status fmi2Error naming the variable, value and time, the
  instance is latched as failed, and ``do_step`` returns False from then on.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status

from varload.plants import ops

from .bounds import FINITE, Bound
from .lifecycle import LATCH_CATEGORY, LOG_CATEGORIES, step_refusal
from .si_units import UNITS

VERSION = "0.1.0"

# errors of the model code that a unit reports as fmi2Error instead of crashing
MODEL_ERRORS = (ArithmeticError, ValueError, np.linalg.LinAlgError)


@dataclass
class Declared:
    """What the modelDescription needs to know about a variable beyond pythonfmu's view."""

    name: str
    causality: str
    unit: str | None
    depends: tuple[str, ...] | None = None  # outputs only: the inputs it reads
    fixed: bool = False  # parameters only: cannot change after initialisation
    attr: str = ""  # the attribute holding the value (fmus/native traces the unit through it)
    index: int | None = None  # the element of that array attribute, None for a scalar
    kind: str = "Real"  # Real, Integer or Boolean
    bound: Bound | None = None  # the values it may take (min / max); None: no bound declared


def _forget_resources_path(resources: str | None) -> None:
    """Remove the entries pythonfmu put on sys.path for this instance.

    pythonfmu inserts the resources folder on every instantiation and never removes it, so a
    batch of thousands of runs grows sys.path without bound (and keeps paths of deleted
    folders). By the time a slave is constructed its module and everything it imports are
    loaded, so the entry is no longer needed when the experiment is set up.
    """
    if resources:
        sys.path[:] = [p for p in sys.path if p != resources]


def feedforward_rows(ref, feedforward):
    """The reference rows a feedback uses: the derivatives (rows 1..) zeroed unless
    ``feedforward`` (the error wiring), element by element when it is a traced symbol."""
    if ops.is_symbol(feedforward) or not feedforward:
        ref[1:] = [[ops.select(feedforward, v, 0.0) for v in row] for row in ref[1:]]
    return ref


def _plain(value):
    """JSON-ready copy of a hidden-state value (arrays become tagged lists)."""
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return value


def _restore(value):
    if isinstance(value, dict) and "__ndarray__" in value:
        return np.array(value["__ndarray__"], dtype=value["dtype"])
    if isinstance(value, list):
        return [_restore(v) for v in value]
    if isinstance(value, dict):
        return {k: _restore(v) for k, v in value.items()}
    return value


class VarloadSlave(Fmi2Slave):
    """Base class of every varload unit: subclasses declare variables in ``__init__`` and
    implement the hooks.

    Hooks: ``configure()`` (build the model from parameter values; raise ParameterError),
    ``compute_outputs()`` (feedthrough and state outputs from the current inputs),
    ``step(t, h)`` (advance the internal state over [t, t + h] with inputs held).
    ``hidden_state`` names attributes that are not FMI variables but belong to the FMU state.

    Parameters
    ----------
    **kwargs
        pythonfmu's instance arguments (instance_name, resources, visible, ...), passed on.

    Examples
    --------
    The units in ``fmus/varload_*.py``, e.g. ``fmus/varload_crane_plant.py``.
    """

    author = "varload developers"
    license = "MIT"
    log_categories = LOG_CATEGORIES
    hidden_state: tuple[str, ...] = ()
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.version = VERSION
        self.declared: dict[str, Declared] = {}
        self._storage: list[str] = []  # attributes backing variables, saved in the FMU state
        self._output_attrs: list[str] = []
        self.time = 0.0
        self.stop_time: float | None = None  # fmi2SetupExperiment's, None when not defined
        self.failed: str | None = None
        self.initialized = False
        self._outputs_stale = True
        self._config_stale = True

    # -- declaration -------------------------------------------------------------------------
    def _register(self, var, decl: Declared):
        self.register_variable(var)
        self.declared[decl.name] = decl

    def parameter(
        self,
        name: str,
        start: float,
        unit: str | None,
        description: str,
        *,
        tunable: bool = False,
        kind: type = Real,
        bound: Bound | None = FINITE,
    ) -> None:
        """A scalar parameter stored as attribute ``name``.

        Parameters
        ----------
        name : str
            FMI variable name and attribute.
        start : float, int or bool
            Start value.
        unit : str or None
            SI unit (declared in UnitDefinitions); None for Integer/Boolean.
        description : str
            The modelDescription's description.
        tunable : bool
            Tunable (may change between steps) rather than fixed.
        kind : type
            pythonfmu's Real, Integer or Boolean.
        bound : Bound or None
            The values it may take (a Real is checked by ``check_parameters``; an Integer's
            bound is only declared: the unit checks it itself); ignored for a Boolean.
        """
        setattr(self, name, start)
        self._storage.append(name)
        var = kind(
            name,
            causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.tunable if tunable else Fmi2Variability.fixed,
            description=description,
            getter=lambda: getattr(self, name),
            setter=lambda v: self._set_parameter(name, v, lambda: setattr(self, name, v)),
        )
        self._register(
            var,
            Declared(
                name,
                "parameter",
                unit if kind is Real else None,
                fixed=not tunable,
                attr=name,
                kind=kind.__name__,
                bound=None if kind is Boolean else bound,
            ),
        )

    def parameter_vector(
        self,
        attr: str,
        start,
        units,
        description: str,
        *,
        tunable: bool = False,
        names=None,
        bound: Bound | list = FINITE,
    ) -> None:
        """Parameters ``attr[1]``..``attr[n]`` backed by the numpy array ``self.<attr>``.

        Parameters
        ----------
        attr : str
            Attribute holding the array (and the default name stem).
        start : array_like
            Start values (their number is the number of parameters).
        units : str, None or list
            One unit for all, or one per element.
        description : str
            Description; each element gets its index appended.
        tunable : bool
            Tunable rather than fixed.
        names : list of str, optional
            FMI names per element (default ``attr[k]``).
        bound : Bound or list of Bound
            The values they may take: one for all, or one per element.
        """
        arr = np.array(start, dtype=float)
        setattr(self, attr, arr)
        self._storage.append(attr)
        units = [units] * arr.size if isinstance(units, str) or units is None else list(units)
        bounds = [bound] * arr.size if isinstance(bound, Bound) else list(bound)
        for k in range(arr.size):
            name = names[k] if names is not None else f"{attr}[{k + 1}]"
            var = Real(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable if tunable else Fmi2Variability.fixed,
                description=f"{description} ({k + 1})",
                getter=self._item_getter(attr, k),
                setter=self._item_setter(attr, k, name, parameter=True),
            )
            self._register(
                var, Declared(name, "parameter", units[k], fixed=not tunable, attr=attr, index=k, bound=bounds[k])
            )

    def input_vector(self, attr: str, names, units, description: str, start=None, bound=FINITE) -> None:
        """Continuous inputs backed by ``self.<attr>`` (one array, names given per element).

        Parameters
        ----------
        attr : str
            Attribute holding the array.
        names : list of str
            FMI names per element.
        units : str, None or list
            One unit for all, or one per element.
        description : str
            Description; each input gets its name appended.
        start : array_like, optional
            Start values (default zeros; give regular ones where zero is singular).
        bound : Bound or list of Bound
            The values they may take (declared as min / max; a value is checked for being
            finite when it is set, the range where the model uses it).
        """
        n = len(names)
        setattr(self, attr, np.zeros(n) if start is None else np.array(start, dtype=float))
        self._storage.append(attr)
        units = [units] * n if isinstance(units, str) or units is None else list(units)
        bounds = [bound] * n if isinstance(bound, Bound) else list(bound)
        for k, name in enumerate(names):
            var = Real(
                name,
                causality=Fmi2Causality.input,
                description=f"{description}: {name}",
                getter=self._item_getter(attr, k),
                setter=self._item_setter(attr, k, name),
            )
            self._register(var, Declared(name, "input", units[k], attr=attr, index=k, bound=bounds[k]))

    def output_vector(self, attr: str, names, units, description: str, depends=()) -> None:
        """Outputs backed by ``self.<attr>``; reading a stale output recomputes it first.

        Parameters
        ----------
        attr : str
            Attribute holding the array.
        names : list of str
            FMI names per element.
        units : str, None or list
            One unit for all, or one per element.
        description : str
            Description; each output gets its name appended.
        depends : tuple or list of tuples
            The inputs the outputs read (modelDescription dependencies): one tuple for all, or
            one per output; empty for state outputs.
        """
        n = len(names)
        setattr(self, attr, np.zeros(n))
        self._storage.append(attr)
        self._output_attrs.append(attr)
        units = [units] * n if isinstance(units, str) or units is None else list(units)
        per_output = depends if depends and isinstance(depends[0], (tuple, list)) else [tuple(depends)] * n
        for k, name in enumerate(names):
            var = Real(
                name,
                causality=Fmi2Causality.output,
                description=f"{description}: {name}",
                getter=self._output_getter(attr, k, names),
            )
            self._register(var, Declared(name, "output", units[k], depends=tuple(per_output[k]), attr=attr, index=k))

    def _item_getter(self, attr, k):
        return lambda: getattr(self, attr)[k]

    def _item_setter(self, attr, k, name, parameter=False):
        def store(v):
            getattr(self, attr)[k] = v

        if parameter:
            return lambda v: self._set_parameter(name, v, lambda: store(v))

        def set_input(v):
            if self.failed is not None:  # the shim refuses first; without it: the same answer
                self.refuse(
                    f"fmi2SetReal is not allowed in state error (only in instantiated, "
                    f"initializationMode, stepComplete): refused after an earlier error: {self.failed}"
                )
                return
            if not math.isfinite(v):
                self.fail(f"input {name} = {v!r} at t = {self.time!r} s is not finite")
            store(v)
            self._outputs_stale = True

        return set_input

    def _output_getter(self, attr, k, names):
        def get():
            if self.failed is not None:  # FMI: in the error state getters are for diagnosis only
                self.refuse(f"fmi2GetReal: output {names[k]} has no value in state error (NaN): {self.failed}")
                return math.nan
            if self._outputs_stale:
                self.refresh_outputs()
            return getattr(self, attr)[k]

        return get

    def _set_parameter(self, name, value, store):
        if self.initialized and self.declared[name].fixed:  # misuse: refused, nothing latched
            self.refuse(
                f"fmi2SetReal: parameter {name} is fixed: cannot set it to {value!r} after "
                f"initialisation (state stepComplete)"
            )
            return
        store()
        self._config_stale = True
        self._outputs_stale = True

    # -- errors ------------------------------------------------------------------------------
    def fail(self, message: str) -> None:
        """Log an fmi2Error message and latch the instance as failed (the FMI error state).

        Parameters
        ----------
        message : str
            What went wrong, with the variable, its value and the time.
        """
        if self.failed is None:
            self.failed = message
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)
        self.log(self.failed, Fmi2Status.ok, category=LATCH_CATEGORY)

    def refuse(self, message: str) -> None:
        """Log an fmi2Error message for this call only: a misuse, the instance stays usable.

        Parameters
        ----------
        message : str
            The text after the instance name (name the FMI function first).
        """
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)

    def check_parameters(self) -> None:
        """Raise ParameterError naming the first Real parameter (in value-reference order) that
        is not finite or outside its ``Bound``. Every unit's ``configure`` calls it first, so the
        native build traces it into C with the same messages."""
        for d in self.declared.values():
            if d.causality == "parameter" and d.kind == "Real":
                value = getattr(self, d.attr)
                d.bound.check(d.name, value if d.index is None else value[d.index])

    # -- hooks -------------------------------------------------------------------------------
    def configure(self) -> None:
        """Build the model from the parameter values (raise ParameterError on bad ones)."""

    def compute_outputs(self) -> None:
        """Fill the output arrays from the current state and inputs."""

    def step(self, t: float, h: float) -> None:
        """Advance the internal state from t to t + h with the inputs held."""

    def start(self) -> None:
        """Set the internal state from the initial-value parameters (once, at initialisation)."""

    def derivatives(self):
        """The hidden state's time derivative at the current state, inputs and time, with the
        domain checks the step makes (Model Exchange: the native build traces it; the step
        integrates the same model function). None for a unit without a state."""
        return None

    def event_times(self) -> tuple:
        """Times at which the outputs jump (Model Exchange: time events), e.g. a step's time."""
        return ()

    # -- the FMI life cycle ------------------------------------------------------------------
    def _reconfigure(self) -> bool:
        if not self._config_stale:
            return True
        try:
            self.configure()
        except MODEL_ERRORS as err:
            self.fail(f"bad parameter at t = {self.time!r} s: {err}")
            return False
        self._config_stale = False
        return True

    def refresh_outputs(self) -> None:
        if self.failed is not None or not self._reconfigure():
            self._fill_outputs_nan()
            return
        try:
            self.compute_outputs()
        except MODEL_ERRORS as err:
            self.fail(f"at t = {self.time!r} s: {err}")
            self._fill_outputs_nan()
            return
        for d in self.declared.values():  # value-reference order, as the native runtime looks
            value = float(getattr(self, d.attr)[d.index]) if d.causality == "output" else 0.0
            if not math.isfinite(value):
                self.fail(f"output {d.name} = {value!r} at t = {self.time!r} s is not finite")
                self._fill_outputs_nan()
                return
        self._outputs_stale = False

    def _fill_outputs_nan(self):
        # a failed unit reports NaN rather than a stale, plausible-looking value
        for attr in self._output_attrs:
            getattr(self, attr)[:] = np.nan

    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        # not in __init__: pythonfmu's builder also constructs the slave and removes the entry itself
        _forget_resources_path(self.resources)
        self.time = float(start_time)
        self.stop_time = None if stop_time is None else float(stop_time)

    def exit_initialization_mode(self):
        if self._reconfigure():
            try:
                self.start()
            except MODEL_ERRORS as err:
                self.fail(f"bad initial state: {err}")
        self.initialized = True
        self._outputs_stale = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self.failed is not None:  # the shim refuses first; without it: the same answer
            self.refuse(
                f"fmi2DoStep is not allowed in state error (only in stepComplete): refused after "
                f"an earlier error: {self.failed}"
            )
            return False
        if self._bad_step(current_time, step_size):
            return False
        if not self._reconfigure():
            return False
        try:
            self.step(current_time, step_size)
        except MODEL_ERRORS as err:
            self.fail(f"during the step from t = {current_time!r} s (h = {step_size!r} s): {err}")
            return False
        blown = self._non_finite_state()
        if blown:  # an fmi2OK with NaN/Inf inside would poison every unit downstream silently
            self.fail(f"the step from t = {current_time!r} s (h = {step_size!r} s) left {blown} not finite")
            return False
        self.time = current_time + step_size
        self._outputs_stale = True
        return True

    def _bad_step(self, t: float, h: float) -> bool:
        """Refuse (no latch) a step that is not the next one: vl_do_step's checks, same messages."""
        why = step_refusal(t, h, self.time, self.stop_time)
        if why:
            self.refuse(f"fmi2DoStep: {why}")
        return why is not None

    def _non_finite_state(self) -> str | None:
        """Name of the first hidden state (``hidden_state``) holding a NaN or Inf, if any."""
        for name in self.hidden_state:
            value = getattr(self, name, None)
            if isinstance(value, np.ndarray) and value.dtype.kind == "f" and not np.isfinite(value).all():
                return f"the state {name} = {value.tolist()!r}"
        return None

    # -- FMU state ---------------------------------------------------------------------------
    def _get_fmu_state(self):
        names = list(dict.fromkeys(self._storage + list(self.hidden_state)))
        state = {name: _plain(getattr(self, name)) for name in names}
        state["__base__"] = {"time": self.time, "failed": self.failed, "initialized": self.initialized}
        return state

    def _set_fmu_state(self, state):
        state = dict(state)
        base = state.pop("__base__")
        for name, value in state.items():
            setattr(self, name, _restore(value))
        self.time, self.failed, self.initialized = base["time"], base["failed"], base["initialized"]
        self._config_stale = True
        self._outputs_stale = True

    # -- modelDescription --------------------------------------------------------------------
    def to_xml(self, model_options=None) -> Element:
        root = super().to_xml(model_options or {})
        cs = root.find("CoSimulation")
        cs.set("canGetAndSetFMUstate", "true")
        cs.set("canSerializeFMUstate", "true")
        used = sorted({d.unit for d in self.declared.values() if d.unit})
        units = Element("UnitDefinitions")
        for unit in used:
            u = SubElement(units, "Unit", name=unit)
            if UNITS[unit]:
                SubElement(u, "BaseUnit", {k: str(v) for k, v in UNITS[unit].items()})
        root.insert(list(root).index(cs) + 1, units)

        index = {}
        for node in root.find("ModelVariables"):
            name = node.get("name")
            index[name] = len(index) + 1
            decl = self.declared[name]
            typed = next(iter(node))  # <Real>, <Integer> or <Boolean>
            if decl.unit:
                typed.set("unit", decl.unit)
            if decl.bound is not None:
                for attribute, limit in (("min", decl.bound.low), ("max", decl.bound.high)):
                    if math.isfinite(limit):
                        typed.set(attribute, repr(int(limit) if decl.kind == "Integer" else float(limit)))
        root.remove(root.find("ModelStructure"))
        structure = SubElement(root, "ModelStructure")
        outputs = [d for d in self.declared.values() if d.causality == "output"]
        if outputs:
            out_node = SubElement(structure, "Outputs")
            init_node = SubElement(structure, "InitialUnknowns")
            from .dependencies import initial_dependencies  # build time only: it traces the unit

            initial = initial_dependencies(type(self), self.resources)
            for d in outputs:
                deps = " ".join(str(index[n]) for n in d.depends)
                SubElement(out_node, "Unknown", index=str(index[d.name]), dependencies=deps)
                # at initialisation: the parameters and inputs the traced initial value reads
                init = " ".join(str(i) for i in sorted({index[n] for n in (*d.depends, *initial[d.name])}))
                SubElement(init_node, "Unknown", index=str(index[d.name]), dependencies=init)
        return root


def slave_class(script: str) -> type:
    """The VarloadSlave subclass defined in ``fmus/<script>`` (e.g. ``varload_scara_plant.py``).

    Raises
    ------
    TypeError
        The module defines no such class, or more than one.
    """
    import importlib
    import inspect
    from pathlib import Path

    module = importlib.import_module(f"varload.fmus.{Path(script).stem}")
    found = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if issubclass(c, VarloadSlave) and c.__module__ == module.__name__
    ]
    if len(found) != 1:
        raise TypeError(f"fmus/{script} must define exactly one VarloadSlave class, found {found}")
    return found[0]
