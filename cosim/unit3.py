"""One FMI 3.0 co-simulation instance behind the same interface as ``cosim.unit.Unit``, and
``open_unit``, which opens either by the FMU's FMI version.

The master, the batch and the tests drive an FMI 3.0 unit exactly as an FMI 2.0 one: the
methods below map the FMI 2.0 calls of ``Unit`` onto fmpy's FMU3Slave (fmi3GetFloat64 takes the
value count, fmi3DoStep reports early return and termination, initialisation carries the start
and stop time). ``cosim.kernel``'s C loop has the fmi2 signatures, so a system holding an FMI 3.0
unit runs the Python loop (``kernel_ok`` False).
"""

from __future__ import annotations

import ctypes
import shutil
from pathlib import Path

import numpy as np
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3ValueReference

from .unit import Unit, UnitError, _extract, with_values

# fmi3 type names of the modelDescription -> (setter, Python conversion)
_SETTERS = {
    "Float64": ("SetFloat64", "setFloat64", float),
    "Float32": ("SetFloat32", "setFloat32", float),
    "Int32": ("SetInt32", "setInt32", int),
    "Int64": ("SetInt64", "setInt64", int),
    "UInt32": ("SetUInt32", "setUInt32", int),
    "UInt64": ("SetUInt64", "setUInt64", int),
    "Int16": ("SetInt16", "setInt16", int),
    "UInt16": ("SetUInt16", "setUInt16", int),
    "Int8": ("SetInt8", "setInt8", int),
    "UInt8": ("SetUInt8", "setUInt8", int),
    "Boolean": ("SetBoolean", "setBoolean", bool),
}


class Unit3(Unit):
    """An instantiated FMI 3.0 co-simulation FMU (open it with ``cosim.unit.open_unit``).

    Examples
    --------
    With any FMI 3.0 co-simulation FMU::

        with open_unit("Plant.fmu", "plant") as plant:  # a Unit3 for FMI 3.0
            plant.initialize({"mass": 2.0})
            plant.step(0.0, 1e-3)
    """

    api = "fmi3"
    kernel_ok = False

    def _instantiate(self, logging_on: bool) -> None:
        if self.md.coSimulation is None:
            raise ValueError(f"unit '{self.name}': {self.path.name} is not a co-simulation FMU")
        self._start, self._stop = 0.0, None
        self._fmu = FMU3Slave(
            guid=self.md.guid,
            unzipDirectory=self._dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=self.name,
        )
        # fmpy wraps and keeps the callback (ctypes must not collect it)
        self._call("InstantiateCoSimulation", self._fmu.instantiate, loggingOn=logging_on, logMessage=self._on_log3)

    def _on_log3(self, env, status, category, message):
        self.messages.append((status, message.decode("utf-8", "replace")))

    # -- values ------------------------------------------------------------------------------
    def set(self, values: dict) -> None:
        """Set variables by name, with the setter of each variable's FMI 3.0 type."""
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
                if kind not in _SETTERS:
                    raise TypeError(f"unit '{self.name}': cannot set variables of type {kind}")
                call, method, convert = _SETTERS[kind]
                self._call(call, getattr(self._fmu, method), vrs, [convert(v) for v in vals])
        except UnitError as err:  # the FMU may not say which value it refused: say it here
            raise with_values(err, values) from None

    def reader(self, vrs):
        """A function returning the Float64 values of ``vrs`` (one fmi3GetFloat64 call)."""
        n = len(vrs)
        refs = (fmi3ValueReference * n)(*vrs)
        buf = (fmi3Float64 * n)()
        view = np.frombuffer(buf, dtype=np.float64)
        raw, instance = self._fmu.dll.fmi3GetFloat64, self._fmu.component

        def read() -> np.ndarray:
            status = raw(instance, refs, n, buf, n)
            if status > 1:
                raise UnitError(self.name, "GetFloat64", status, self.time, self.log_text(1), "fmi3")
            return view.copy()

        return read

    def writer(self, vrs):
        """A function setting the Float64 values of ``vrs`` from a numpy array (one fmi3SetFloat64)."""
        n = len(vrs)
        refs = (fmi3ValueReference * n)(*vrs)
        buf = (fmi3Float64 * n)()
        view = np.frombuffer(buf, dtype=np.float64)
        raw, instance = self._fmu.dll.fmi3SetFloat64, self._fmu.component

        def write(values) -> None:
            view[:] = values
            status = raw(instance, refs, n, buf, n)
            if status > 1:
                raise UnitError(self.name, "SetFloat64", status, self.time, self.log_text(1), "fmi3")

        return write

    def stepper(self):
        """A function ``step(t, h)`` calling fmi3DoStep directly; early return is not allowed
        (instantiated without it) and a unit asking to terminate is an error at that time."""
        raw, instance = self._fmu.dll.fmi3DoStep, self._fmu.component
        event, terminate, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        refs = [ctypes.byref(x) for x in (event, terminate, early, last)]
        no_state_before = fmi3Boolean(True)  # made once: step is the step loop's hot path

        def step(t: float, h: float) -> None:
            self.time = t
            status = raw(instance, t, h, no_state_before, *refs)
            if status > 1:
                raise UnitError(self.name, "DoStep", status, t, self.log_text(1), "fmi3")
            if terminate.value:
                raise UnitError(self.name, "DoStep", None, t, self.log_text(0) + ["the FMU asked to terminate"], "fmi3")
            self.time = t + h

        return step

    def step(self, t: float, h: float) -> None:
        self.stepper()(float(t), float(h))

    def set_real(self, vrs, values) -> None:
        self._call("SetFloat64", self._fmu.setFloat64, vrs, values)

    def get_real(self, vrs) -> list[float]:
        return self._call("GetFloat64", self._fmu.getFloat64, vrs)

    def c_entry_points(self):
        raise TypeError(f"unit '{self.name}': an FMI 3.0 unit has no fmi2 entry points for the C kernel")

    # -- life cycle --------------------------------------------------------------------------
    def setup_experiment(self, start_time: float = 0.0, stop_time=None) -> None:
        """FMI 3.0 has no fmi3SetupExperiment: the times go to fmi3EnterInitializationMode."""
        self.time, self._start, self._stop = start_time, start_time, stop_time

    def enter_initialization(self) -> None:
        self._call(
            "EnterInitializationMode",
            self._fmu.enterInitializationMode,
            startTime=self._start,
            stopTime=self._stop,
        )

    def exit_initialization(self) -> None:
        self._call("ExitInitializationMode", self._fmu.exitInitializationMode)

    def reset(self) -> None:
        """fmi3Reset: back to the state after instantiation (the log is cleared too)."""
        self._call("Reset", self._fmu.reset)
        self.messages.clear()
        self.time = None

    def get_state(self):
        return self._call("GetFMUState", self._fmu.getFMUState)

    def set_state(self, state) -> None:
        self._call("SetFMUState", self._fmu.setFMUState, state)

    def free_state(self, state) -> None:
        self._call("FreeFMUState", self._fmu.freeFMUState, state)

    def serialize(self, state) -> bytes:
        return bytes(self._call("SerializeFMUState", self._fmu.serializeFMUState, state))

    def deserialize(self, data: bytes):
        return self._call("DeserializeFMUState", self._fmu.deserializeFMUState, data)


def open_unit(path, name: str, *, logging_on: bool = True) -> Unit:
    """The unit for the FMU at ``path``: ``cosim.unit.Unit`` for FMI 2.0, ``Unit3`` for FMI 3.0.

    Raises
    ------
    FileNotFoundError
        The FMU does not exist.
    ValueError
        No valid modelDescription.xml, not co-simulation, or an FMI version other than 2.0 / 3.0.
    UnitError
        Instantiation failed (the FMU's log is in the message).
    """
    path = Path(path)
    folder, md = _extract(path, name)
    if md.fmiVersion.startswith("3."):
        cls = Unit3
    elif md.fmiVersion == "2.0":
        cls = Unit
    else:
        shutil.rmtree(folder, ignore_errors=True)
        raise ValueError(f"unit '{name}': {path.name} is FMI {md.fmiVersion}; the master runs FMI 2.0 and 3.0")
    return cls(path, name, logging_on=logging_on, _extracted=(folder, md))
