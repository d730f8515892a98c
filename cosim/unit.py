"""One FMU instance driven through fmpy's FMU2Slave: typed model description, log kept.

This is the only place that talks to fmpy's FMI 2.0 API; the master, the tests and the
batch runner use it. Every FMI call that does not return fmi2OK raises ``UnitError`` with the
unit's name, the call, the time and the unit's own log messages.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2ValueReference

from .archive import safe_extract

STATUS = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"]


class UnitError(RuntimeError):
    """An FMU call failed; the message names the unit, the call, the time and the FMU's log."""

    def __init__(self, unit: str, call: str, status: int | None, time: float | None, log: list[str], api: str = "fmi2"):
        self.unit, self.call, self.status, self.time, self.log, self.api = unit, call, status, time, log, api
        what = f"{api}{call}" + (f" returned {api}{STATUS[status]}" if status is not None else " failed")
        when = f" at t = {time!r} s" if time is not None else ""
        detail = ("; FMU log: " + " | ".join(log[-5:])) if log else ""
        super().__init__(f"unit '{unit}': {what}{when}{detail}")


def with_values(err: UnitError, values: dict) -> UnitError:
    """``err`` with the values of the refused set call appended to its log (and so to its message)."""
    given = ", ".join(f"{n} = {v!r}" for n, v in values.items())
    return UnitError(err.unit, err.call, err.status, err.time, [*err.log, f"values set: {given}"], err.api)


class Unit:
    """An instantiated co-simulation FMU.

    Parameters
    ----------
    path : str or Path
        The ``.fmu`` (FMI 2.0 co-simulation).
    name : str
        Instance name, used in every message.
    logging_on : bool
        Passed to fmi2Instantiate; pythonfmu drops *every* message, errors included, when it is
        false, so it is on by default and the messages are kept in ``messages``.
    _extracted : tuple, optional
        (folder, model description) of the FMU already unpacked (``open_unit``), else unpacked here.

    Raises
    ------
    FileNotFoundError
        The FMU does not exist.
    UnitError
        fmi2Instantiate failed (the FMU's log is in the message).

    Examples
    --------
    With any FMI 2.0 co-simulation FMU::

        with Unit("Plant.fmu", "plant") as plant:
            plant.initialize({"mass": 2.0})
            plant.step(0.0, 1e-3)
            plant.get(["x[1]", "x[2]"])
    """

    api = "fmi2"  # the prefix of the FMI functions, in every message
    kernel_ok = True  # whether cosim.kernel's C loop (fmi2 signatures) may call this unit

    def __init__(self, path, name: str, *, logging_on: bool = True, _extracted=None):
        self.name = name
        self.path = Path(path)
        self._dir, self.md = _extracted if _extracted is not None else _extract(self.path, name)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        self.time: float | None = None
        try:
            self._instantiate(logging_on)
        except BaseException:
            self.free()
            raise

    def _instantiate(self, logging_on: bool) -> None:
        if self.md.coSimulation is None:
            raise ValueError(f"unit '{self.name}': {self.path.name} is not a co-simulation FMU")
        self._callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(self._on_log)  # kept: ctypes must not collect it
        self._callbacks.logger = self._logger
        self._fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self._dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=self.name,
        )
        self._call("Instantiate", self._fmu.instantiate, callbacks=self._callbacks, loggingOn=logging_on)

    def _on_log(self, env, instance, status, category, message):
        self.messages.append((status, message.decode("utf-8", "replace")))

    def log_text(self, min_status: int = 0) -> list[str]:
        return [f"[{STATUS[s]}] {m}" for s, m in self.messages if s >= min_status]

    def _call(self, what: str, fn, *args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except FMICallException as err:
            raise UnitError(self.name, what, err.status, self.time, self.log_text(1), self.api) from None
        except Exception as err:  # fmpy raises plain Exception when instantiation fails
            raise UnitError(self.name, what, None, self.time, self.log_text(1) + [str(err)], self.api) from None

    def refs(self, names) -> list[int]:
        try:
            return [self.variables[n].valueReference for n in names]
        except KeyError as err:
            raise KeyError(f"unit '{self.name}' ({self.path.name}) has no variable {err.args[0]!r}") from None

    # -- values ------------------------------------------------------------------------------
    def set(self, values: dict) -> None:
        """Set variables by name; Real, Integer and Boolean are told apart from the description.

        Parameters
        ----------
        values : dict
            ``{variable name: value}``.

        Raises
        ------
        KeyError
            The FMU has no variable of that name.
        UnitError
            The FMU refused a value (fmi2Error with its message, e.g. a negative mass).
        """
        by_type: dict[str, tuple[list, list]] = {}
        for name, value in values.items():
            var = self.variables.get(name)
            if var is None:
                raise KeyError(f"unit '{self.name}' ({self.path.name}) has no variable {name!r}")
            vrs, vals = by_type.setdefault(var.type, ([], []))
            vrs.append(var.valueReference)
            vals.append(value)
        try:
            for kind, (vrs, vals) in by_type.items():
                if kind == "Real":
                    self._call("SetReal", self._fmu.setReal, vrs, [float(v) for v in vals])
                elif kind == "Integer":
                    self._call("SetInteger", self._fmu.setInteger, vrs, [int(v) for v in vals])
                elif kind == "Boolean":
                    self._call("SetBoolean", self._fmu.setBoolean, vrs, [bool(v) for v in vals])
                else:
                    raise TypeError(f"unit '{self.name}': cannot set variables of type {kind}")
        except UnitError as err:  # the FMU may not say which value it refused: say it here
            raise with_values(err, values) from None

    def reader(self, vrs):
        """A function returning the Real values of ``vrs`` as a numpy array: one fmi2GetReal
        call into preallocated ctypes buffers (the step loop's hot path)."""
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)
        buf = (fmi2Real * n)()
        view = np.frombuffer(buf, dtype=np.float64)
        raw, component = self._fmu.dll.fmi2GetReal, self._fmu.component  # ctypes, set up by fmpy

        def read() -> np.ndarray:
            status = raw(component, refs, n, buf)
            if status > 1:
                raise UnitError(self.name, "GetReal", status, self.time, self.log_text(1))
            return view.copy()

        return read

    def writer(self, vrs):
        """A function setting the Real values of ``vrs`` from a numpy array (one fmi2SetReal)."""
        n = len(vrs)
        refs = (fmi2ValueReference * n)(*vrs)
        buf = (fmi2Real * n)()
        view = np.frombuffer(buf, dtype=np.float64)
        raw, component = self._fmu.dll.fmi2SetReal, self._fmu.component

        def write(values) -> None:
            view[:] = values
            status = raw(component, refs, n, buf)
            if status > 1:
                raise UnitError(self.name, "SetReal", status, self.time, self.log_text(1))

        return write

    def stepper(self):
        """A function ``step(t, h)`` calling fmi2DoStep directly (no per-call Python wrapper)."""
        raw, component = self._fmu.dll.fmi2DoStep, self._fmu.component

        def step(t: float, h: float) -> None:
            self.time = t
            status = raw(component, t, h, 1)
            if status > 1:
                raise UnitError(self.name, "DoStep", status, t, self.log_text(1))
            self.time = t + h

        return step

    def set_real(self, vrs, values) -> None:
        self._call("SetReal", self._fmu.setReal, vrs, values)

    def c_entry_points(self) -> tuple[int, int, int, int]:
        """(fmi2Component, fmi2SetReal, fmi2GetReal, fmi2DoStep) as addresses, for a loop in C
        (``cosim.kernel``) that calls the FMU without Python in between."""
        import ctypes

        dll = self._fmu.dll
        return (
            self._fmu.component,
            *(ctypes.cast(f, ctypes.c_void_p).value for f in (dll.fmi2SetReal, dll.fmi2GetReal, dll.fmi2DoStep)),
        )

    def get_real(self, vrs) -> list[float]:
        return self._call("GetReal", self._fmu.getReal, vrs)

    def get(self, names) -> np.ndarray:
        """Real variables by name.

        Parameters
        ----------
        names : list of str
            Variable names of the modelDescription.

        Returns
        -------
        numpy.ndarray
            Their values, in the order of ``names``.

        Raises
        ------
        KeyError
            An unknown name.
        UnitError
            fmi2GetReal failed.
        """
        return np.array(self.get_real(self.refs(names)))

    # -- life cycle --------------------------------------------------------------------------
    def initialize(self, parameters: dict | None = None, start_time: float = 0.0, stop_time=None) -> None:
        """setupExperiment, set ``parameters`` in initialisation mode, exitInitializationMode.

        Parameters
        ----------
        parameters : dict, optional
            ``{variable name: value}`` set in initialisation mode.
        start_time : float
            fmi2SetupExperiment's start time.
        stop_time : float, optional
            fmi2SetupExperiment's stop time (none: undefined).

        Raises
        ------
        KeyError
            An unknown variable.
        UnitError
            An FMU call failed (bad parameter value, singular start).
        """
        self.setup_experiment(start_time, stop_time)
        self.enter_initialization()
        if parameters:
            self.set(parameters)
        self.exit_initialization()

    def setup_experiment(self, start_time: float = 0.0, stop_time=None) -> None:
        self.time = start_time
        self._call("SetupExperiment", self._fmu.setupExperiment, startTime=start_time, stopTime=stop_time)

    def enter_initialization(self) -> None:
        self._call("EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization(self) -> None:
        self._call("ExitInitializationMode", self._fmu.exitInitializationMode)

    def step(self, t: float, h: float) -> None:
        """fmi2DoStep from ``t`` over ``h``.

        Parameters
        ----------
        t : float
            Current communication point.
        h : float
            Step size.

        Raises
        ------
        UnitError
            The step returned fmi2Error or worse (message: the unit, the time, the FMU's log).
        """
        t, h = float(t), float(h)
        self.time = t
        self._call("DoStep", self._fmu.doStep, t, h)
        self.time = t + h

    def reset(self) -> None:
        """fmi2Reset: back to the state after instantiation (the log is cleared too)."""
        self._call("Reset", self._fmu.reset)
        self.messages.clear()
        self.time = None

    def get_state(self):
        return self._call("GetFMUstate", self._fmu.getFMUstate)

    def set_state(self, state) -> None:
        self._call("SetFMUstate", self._fmu.setFMUstate, state)

    def serialize(self, state) -> bytes:
        return bytes(self._call("SerializeFMUstate", self._fmu.serializeFMUstate, state))

    def deserialize(self, data: bytes):
        return self._call("DeSerializeFMUstate", self._fmu.deSerializeFMUstate, data)

    def free_state(self, state) -> None:
        self._call("FreeFMUstate", self._fmu.freeFMUstate, state)

    def free(self) -> None:
        """Terminate (when possible), free the instance and remove the extracted folder."""
        fmu, self._fmu = getattr(self, "_fmu", None), None
        try:
            if fmu is not None and getattr(fmu, "component", None) is not None:
                try:
                    fmu.terminate()
                except Exception:
                    pass  # after an error terminate may be refused; freeing is still required
                fmu.freeInstance()
            elif fmu is not None:
                fmu.freeLibrary()  # instantiation failed: only the library is loaded
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.free()
        return False


def _extract(path: Path, name: str):
    """(folder, model description) of the FMU at ``path``, unpacked into a new temporary folder."""
    if not path.is_file():
        raise FileNotFoundError(f"unit '{name}': {path} does not exist")
    folder = tempfile.mkdtemp(prefix="varload_fmu_")
    try:
        safe_extract(path, folder)
        return folder, read_model_description(folder)
    except Exception as err:
        shutil.rmtree(folder, ignore_errors=True)
        if isinstance(err, ValueError):
            raise
        raise ValueError(f"unit '{name}': {path.name} has no valid modelDescription.xml: {err}") from None
